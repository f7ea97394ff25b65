"""The child-process side of the OMPL peers (see :mod:`planner.planners.ompl.peer`).

Runs in a fresh process (forked from a forkserver that has already imported ompl and this module, or
spawned): receives the scenario (pickled, its map and distance caches warm, or as TOML text), computes the
fast-marching heuristic fields, sets up geometric planning on ``DubinsStateSpace`` (turning radius
v / u_max) with our validity test, our running cost and the fields as heuristic, and solves until an
absolute deadline, recording every improved solution: each is converted to our controls and scored by
our objective here, as it is found (its time counted), and the best by our J is the answer. The parent
re-scores the answer; nothing OMPL reports is trusted beyond the path itself.

Intermediate solutions. The wheel cannot take Python callables for
``ProblemDefinition.setIntermediateSolutionCallback`` (nor for ``OptimizationObjective.setCostToGoHeuristic``
or ``Planner.getPlannerProgressProperties``): those bindings lack nanobind's ``std::function`` caster.
``PlannerTerminationCondition`` does take a Python callable, so:

- BIT* runs with ``setStopOnSolnImprovement(True)``: ``solve`` returns at each better solution and is
  called again, so every improvement is read when it is found. (Slicing BIT* does not work: a termination
  condition that fires inside one of its iterations, which can take thousands of callbacks, discards that
  iteration's work; with slices shorter than an iteration it never progresses, measured.)
- RRT*, Informed RRT*, SORRT* and AORRTC are solved in slices: ``solve`` is called again and again, they
  keep their tree and continue, and the best path is read after each slice, so an improvement is timed at
  the end of its slice: slices last 5 % of the solve time so far, at least 0.02 s and at most 0.25 s.

The test suite checks with the deterministic work clock that a run stopped at N agrees with a longer run
up to N (same solutions, same costs), i.e. the solution at t does not depend on the total budget.

Simplification (``simplify``, the refined peers): after the solve, the best path by our J (a copy of OMPL's
path, kept as it is found) is simplified by OMPL's ``PathSimplifier`` with the same validator and
objective, until the deadline (without a budget: to its end, reproducible as OMPL's RNG is seeded), and
recorded like any other solution; the solve stops ``simplify_s`` early to leave it the time.

FMT* and BFMT* are not anytime: a run takes a fixed number of samples. Budget policy: runs with
``fmt_samples`` x 2^k samples (k = 0, 1, ...), each a fresh planner (OMPL's "extended FMT*", which adds
samples without bound until the goal is reached, is off), until the deadline; the best solution by our J
is kept, and a run still going at the deadline is stopped and lost. A run costs about a thousand
callbacks per sample (k-nearest neighbourhoods, edge costs recomputed; what that takes:
docs/design/ompl-peers.md). The schedule does not depend on the budget, so the solution at time t does
not depend on it either.

Clocks: wall time (``time.time()``, shared with the parent) under a budget; otherwise a work clock that
counts callbacks (state and edge checks, edge costs, heuristics), which makes a run bit-for-bit
reproducible per seed: with no budget the run stops at the end of the first slice (slices end at whole
multiples of ``work_slice`` callbacks) that holds an exact solution, and with ``work_limit`` > 0 it stops
after that many callbacks. OMPL's seed can be set once per process only
(``RNG::setSeed`` refuses once seeds were drawn), one more reason for a process per run.
"""

from __future__ import annotations

import math
import os
import pickle
import time
import tomllib
from typing import Any

import numpy as np

from planner.methods.fields import cost_to_come, cost_to_go
from planner.model import kernel
from planner.model.scenario import parse_scenario
from planner.planners.ompl import edges as compiled
from planner.planners.ompl.convert import PLANNERS, convert_path
from planner.util.children import die_with_parent

DENSE_STEP_M = 0.05  # spacing of the interpolated path states handed to the conversion
EDGE_CACHE = 65536  # edges kept for the validity check and the cost of the same edge (cleared when full)
WALL_SLICE = (0.05, 0.02, 0.25)  # slice = fraction of the solve time so far, clamped to [min, max] s


class _WorkClock:
    """Counts callbacks (state and edge checks, edge costs, heuristics): a clock that advances with the
    search, not with the machine. ``calls`` splits the count by kind (which heuristics a planner uses);
    ``spent`` the wall time (s) inside the validity, cost and heuristic callbacks."""

    def __init__(self) -> None:
        self.count = 0
        self.calls = dict.fromkeys(
            ("state_valid", "motion_valid", "motion_cost", "heuristic", "heuristic_from_start", "heuristic_to_goal"), 0
        )
        self.spent = dict.fromkeys(("validity", "cost", "heuristic"), 0.0)

    def __call__(self) -> float:
        return float(self.count)


def _scenario(payload: tuple[str, Any]):
    kind, data = payload
    if kind == "pickle":
        return pickle.loads(data)

    return parse_scenario(tomllib.loads(data), "<ompl child>")


def _fields(sc, p) -> tuple[Any, Any]:
    """The goal's cost-to-go and the start's cost-to-come fields, or None each (see ``OmplParams``)."""
    if p.heuristic == "euclidean":
        return None, None

    to_go = cost_to_go(sc, p.heuristic_resolution_m)
    to_come = cost_to_come(sc, p.heuristic_resolution_m) if p.heuristic == "fmm" else None
    return to_go, to_come


def solve(
    payload: tuple[str, Any], planner: str, deadline_wall: float | None, seed: int, p, send=None
) -> dict[str, Any]:
    """Solve and return the summary; ``send(message)``, when given, receives each improvement as it is found
    (so that a crash of OMPL later in the run loses nothing found before it)."""
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    ou.setLogLevel(ou.LOG_NONE)
    ou.RNG.setSeed(int(seed) % (2**31 - 1) + 1)
    t_setup = time.time()
    sc = _scenario(payload)
    obj = sc.objective
    world = sc.world
    v = sc.car.speed
    start_xyt = np.array(sc.start, dtype=float)
    to_go, to_come = _fields(sc, p)
    t_fields = time.time()

    rho = v / sc.car.max_turn_rate
    space = ob.DubinsStateSpace(rho)
    bounds = ob.RealVectorBounds(2)
    ws = sc.workspace
    bounds.setLow(0, ws.xmin)
    bounds.setHigh(0, ws.xmax)
    bounds.setLow(1, ws.ymin)
    bounds.setHigh(1, ws.ymax)
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    si = ss.getSpaceInformation()
    work = _WorkClock()
    tmp = space.allocState()
    edges: dict[tuple, list] = {}  # recent edges: (x, y, yaw) x 2 -> [length, free, cost] (None: not yet)

    def edge(s1, s2) -> tuple[tuple, list]:
        """The key and the cache entry of an edge: RRT* and BIT* ask for the cost and the validity of the
        same edge."""
        key = (s1.getX(), s1.getY(), s1.getYaw(), s2.getX(), s2.getY(), s2.getYaw())
        hit = edges.get(key)
        if hit is None:
            if len(edges) >= EDGE_CACHE:
                edges.clear()
            hit = edges[key] = [space.distance(s1, s2), None, None]
        return key, hit

    # the edges' validity: in the world grown by half the check spacing when certified (every point of the
    # continuous edge is then free, planner.planners.ompl.edges), else at the checked states only
    check_world = world.with_clearance(p.check_resolution_m / 2) if p.certify_edges else world
    circ, rect = kernel.obstacle_arrays(world)
    zone, extent = check_world.zone_radius, check_world.free_extent
    kp = obj.kernel_problem
    state_zone, state_extent = world.zone_radius, world.free_extent
    fallbacks = [0]  # compiled edges whose length disagreed with OMPL's (a tie of two Dubins words)

    def same_length(length: float, ompl_length: float) -> bool:
        if abs(length - ompl_length) <= 1e-9 * max(1.0, ompl_length):
            return True
        fallbacks[0] += 1
        return False

    def points(s1, s2, length: float, step: float) -> tuple[np.ndarray, np.ndarray, float]:
        """The edge's (x, y) every <= step (m), both ends included, and their spacing (m)."""
        n = max(2, int(math.ceil(length / step)) + 1)
        xs, ys = np.empty(n), np.empty(n)
        for i in range(n):
            space.interpolate(s1, s2, i / (n - 1), tmp)
            xs[i], ys[i] = tmp.getX(), tmp.getY()
        return xs, ys, length / (n - 1)

    def valid(s) -> bool:
        t = time.perf_counter()
        work.count += 1
        work.calls["state_valid"] += 1
        if p.compiled_checks:
            ok = compiled.point_free(s.getX(), s.getY(), circ, rect, state_zone, *state_extent)
        else:
            ok = bool(world.is_free_xy(np.array([s.getX()]), np.array([s.getY()]))[0])
        work.spent["validity"] += time.perf_counter() - t
        return ok

    class EdgeValidator(ob.MotionValidator):
        """OMPL's discrete motion check (every state, both ends, at the same spacing) in one call per
        edge: the compiled :func:`~planner.planners.ompl.edges.edge_free`, or (``compiled_checks`` off, or
        a Dubins tie) OMPL's interpolation and one vectorised ``is_free_xy``."""

        def checkMotion(self, s1, s2):
            t = time.perf_counter()
            work.count += 1
            work.calls["motion_valid"] += 1
            key, e = edge(s1, s2)
            if e[1] is None:
                if p.compiled_checks:
                    free, length, _ = compiled.edge_free(*key, rho, p.check_resolution_m, circ, rect, zone, *extent)
                    if same_length(length, e[0]):
                        e[1] = bool(free)
                if e[1] is None:
                    xs, ys, _ = points(s1, s2, e[0], p.check_resolution_m)
                    e[1] = bool(check_world.is_free_xy(xs, ys).all())
            work.spent["validity"] += time.perf_counter() - t
            return e[1]

    ss.setStateValidityChecker(valid)
    si.setMotionValidator(EdgeValidator(si))
    # the least running cost anywhere: C_map is bilinear on its node grid, so its minimum is a node's
    c_min = float(obj.alpha + sc.costmap.grid.min())
    scale = 1.0 - p.heuristic_margin
    fields = [f for f in (to_go, to_come) if f is not None]
    sx, sy = float(sc.start[0]), float(sc.start[1])
    gx, gy, r = sc.goal[0], sc.goal[1], sc.goal_radius * p.goal_shrink
    memo: dict[tuple[float, float], tuple[float, ...]] = {}  # (x, y) -> field values (BIT* asks again and again)

    def field_values(x: float, y: float) -> tuple[float, ...]:
        vals = memo.get((x, y))
        if vals is None:
            if len(memo) >= EDGE_CACHE * 16:
                memo.clear()
            vals = memo[(x, y)] = tuple(f.at(x, y) for f in fields)
        return vals

    def c_at(x: float, y: float) -> float:
        return float(obj.running_cost_xy(np.array([x]), np.array([y]))[0])

    class CostIntegral(ob.OptimizationObjective):
        """J = integral of (alpha + C_map) dt along the Dubins edge (trapezoid, spacing <= cost_step_m); the
        heuristic is an admissible lower bound on that cost between any two states (module docstring
        of ompl_peer)."""

        def stateCost(self, s):
            return ob.Cost(c_at(s.getX(), s.getY()))

        def motionCost(self, s1, s2):
            t = time.perf_counter()
            work.count += 1
            work.calls["motion_cost"] += 1
            key, e = edge(s1, s2)
            if e[2] is None:
                if p.compiled_checks:
                    cost, length = compiled.edge_cost(*key, rho, p.cost_step_m, *kp.args())
                    if same_length(length, e[0]):
                        e[2] = float(cost)
                if e[2] is None:
                    xs, ys, dx = points(s1, s2, e[0], p.cost_step_m)
                    e[2] = float(np.trapezoid(obj.running_cost_xy(xs, ys), dx=dx) / v)
            work.spent["cost"] += time.perf_counter() - t
            return ob.Cost(e[2])

        def motionCostHeuristic(self, s1, s2):
            t_h = time.perf_counter()
            work.count += 1
            x1, y1, x2, y2 = s1.getX(), s1.getY(), s2.getX(), s2.getY()
            calls = work.calls
            calls["heuristic"] += 1
            if x1 == sx and y1 == sy:
                calls["heuristic_from_start"] += 1
            if (x2 - gx) ** 2 + (y2 - gy) ** 2 <= r * r:
                calls["heuristic_to_goal"] += 1
            h = c_min * math.hypot(x1 - x2, y1 - y2) / v
            if fields:
                for a, b in zip(field_values(x1, y1), field_values(x2, y2), strict=True):
                    d = abs(a - b)
                    if d < math.inf:  # not inf, not nan (a walled-off pocket): keep the Euclidean bound
                        h = max(h, scale * d)
            work.spent["heuristic"] += time.perf_counter() - t_h
            return ob.Cost(h)

    objective = CostIntegral(si)
    ss.setOptimizationObjective(objective)
    goal_rng = np.random.default_rng(seed)

    class GoalDisk(ob.GoalSampleableRegion):
        """Any heading inside a disk a little smaller than the goal disk (the parent cuts at the real one)."""

        def __init__(self, si_) -> None:
            super().__init__(si_)
            self.setThreshold(1e-3)  # a zero threshold is never satisfied (measured)

        def distanceGoal(self, s):
            return max(0.0, math.hypot(s.getX() - gx, s.getY() - gy) - r)

        def sampleGoal(self, s):
            a, rr = goal_rng.uniform(0, 2 * math.pi), r * math.sqrt(goal_rng.uniform())
            s.setX(gx + rr * math.cos(a))
            s.setY(gy + rr * math.sin(a))
            s.setYaw(goal_rng.uniform(-math.pi, math.pi))

        def maxSampleCount(self):
            # BIT* draws goal states until none are left (a huge count makes it loop for ever, measured);
            # FMT* inserts every one as a node; BIT* takes its cost-to-go estimate as a minimum over them
            return p.goal_samples

    start = space.allocState()
    start.setX(sc.start[0])
    start.setY(sc.start[1])
    start.setYaw(sc.start[2])
    ss.setStartState(start)
    ss.setGoal(GoalDisk(si))
    pdef = ss.getProblemDefinition()
    cls_name, kind = PLANNERS[planner]

    def make_planner():
        pl = getattr(og, cls_name)(si)
        if kind == "anytime" and p.range_m > 0:
            pl.setRange(p.range_m)  # the longest edge the tree grows (m); 0 keeps OMPL's default
        if kind == "improves":
            pl.setSamplesPerBatch(p.batch_samples)
        if kind == "batch":
            pl.setHeuristics(True)  # order the wavefront by cost-to-come + heuristic (FMT*'s A* variant)
            # no "extended FMT*" (more samples, unboundedly, until the goal is reached): the doubling
            # schedule below is the extension, and it keeps a run's length predictable
            pl.setExtendedFMT(False)
        if kind == "improves":
            pl.setStopOnSolnImprovement(True)  # solve() returns at each better solution
        return pl

    timed = deadline_wall is not None
    clock = time.time if timed else work
    # time kept at the end for simplifying the best path (at most a quarter of what is left)
    simplify_keep = min(p.simplify_s, 0.25 * max(0.0, deadline_wall - time.time())) if timed and p.simplify else 0.0
    if timed:
        stop_at = deadline_wall - simplify_keep
    elif p.work_limit > 0:
        stop_at = float(p.work_limit)
    else:
        stop_at = math.inf  # the first solution ends the run (or the wall-time cap below)
    wall_cap = deadline_wall if timed else time.time() + p.time_s
    out: dict[str, Any] = {
        "ok": False,
        "setup_s": time.time() - t_setup,
        "field_s": t_fields - t_setup,
        "kind": kind,
        "clock": "wall" if timed else "work",
    }
    if timed and deadline_wall - time.time() <= 0.02:
        out["error"] = "no time left after setup"
        return out

    improvements: list[dict[str, Any]] = []
    last_key: tuple | None = None
    best_path: list = [None, math.inf]  # a copy of the OMPL path whose conversion is best by our J, and that J

    def record(path, simplified: bool = False) -> None:
        """Convert and score a new best path (our objective), with its time and work count."""
        nonlocal last_key
        n = path.getStateCount()
        key = tuple((path.getState(i).getX(), path.getState(i).getY(), path.getState(i).getYaw()) for i in range(n))
        if key == last_key:
            return
        last_key = key
        t_found, work_found = time.time(), work.count
        ompl_cost = float(path.cost(objective).value())  # diagnostic only, never used for scoring
        dense = og.PathGeometric(path)
        dense.interpolate(max(2, int(dense.length() / DENSE_STEP_M) + 2))
        states = np.array(
            [
                (dense.getState(i).getX(), dense.getState(i).getY(), dense.getState(i).getYaw())
                for i in range(dense.getStateCount())
            ]
        )
        u, clipped = convert_path(sc, states)
        m = obj.plan_metrics(start_xyt, u)
        imp = {
            "type": "improvement",
            "t_wall": t_found,
            "work": work_found,
            "controls": u,
            "cost": float(m.cost),
            "success": bool(m.feasible and m.reached_goal and len(u) > 0),
            "clipped": clipped,
            "ompl_cost": ompl_cost,
            "waypoints": n,
            "simplified": simplified,
        }
        if imp["success"] and imp["cost"] < best_path[1]:
            best_path[:] = [og.PathGeometric(path), imp["cost"]]
        if send is not None:
            send(imp)
        improvements.append(imp)

    def done() -> bool:
        return clock() >= stop_at or time.time() >= wall_cap

    t0, w0 = time.time(), work.count
    slices = 0
    if kind == "improves":
        pl = make_planner()
        ss.setPlanner(pl)
        ss.setup()
        while not done():
            ss.solve(ob.PlannerTerminationCondition(done))
            slices += 1
            if ss.haveExactSolutionPath():
                record(ss.getSolutionPath())
                if not timed and p.work_limit <= 0:
                    break  # no budget: the first solution is the answer
    elif kind == "anytime":
        pl = make_planner()
        ss.setPlanner(pl)
        ss.setup()
        while not done():
            if timed:
                now = time.time()
                lo, hi = WALL_SLICE[1], WALL_SLICE[2]
                end = min(stop_at, now + min(hi, max(lo, WALL_SLICE[0] * (now - t0))))
            else:  # slices end at whole multiples of work_slice, whatever the run's length
                end = min(stop_at, (work() // p.work_slice + 1) * p.work_slice)

            def stop(end: float = end) -> bool:
                return clock() >= end or time.time() >= wall_cap

            ss.solve(ob.PlannerTerminationCondition(stop))
            slices += 1
            if ss.haveExactSolutionPath():
                record(ss.getSolutionPath())
                if not timed and p.work_limit <= 0:
                    break  # no budget: the first solution is the answer
    else:
        n_samples = p.fmt_samples
        while not done():
            pl = make_planner()
            pl.setNumSamples(n_samples)
            ss.setPlanner(pl)
            ss.setup()
            ss.solve(ob.PlannerTerminationCondition(done))
            slices += 1
            if done():
                break  # a run stopped by the deadline is lost
            if ss.haveExactSolutionPath():
                record(ss.getSolutionPath())
                if not timed and p.work_limit <= 0:
                    break  # no budget: the first solution is the answer
            pdef.clearSolutionPaths()
            out["last_samples"] = n_samples
            n_samples *= 2
    solve_s = time.time() - t0
    if p.simplify and best_path[0] is not None:
        # OMPL's own shortcutting and smoothing of the best path, checked by the same validator; without a
        # budget it runs to its end (OMPL's RNG is seeded: reproducible), else until the deadline
        t_simp, unsimplified = time.time(), best_path[1]
        simple = og.PathGeometric(best_path[0])
        end = deadline_wall if timed else wall_cap
        og.PathSimplifier(si, pdef.getGoal(), objective).simplify(
            simple, ob.PlannerTerminationCondition(lambda: time.time() >= end)
        )
        record(simple, simplified=True)
        out.update(simplify_s=time.time() - t_simp, unsimplified_cost=unsimplified)
    calls, spent = work.calls, work.spent
    n_valid, n_cost = calls["state_valid"] + calls["motion_valid"], calls["motion_cost"]
    out.update(
        solve_s=solve_s,
        work=work.count - w0,
        slices=slices,
        improvements=improvements,
        callbacks=dict(calls),
        callback_s=dict(spent),
        # callbacks per second of their own time (how fast one is) and per second of solving (how many
        # the planner asks for), validity (state and edge) and edge cost separately
        callback_rates={
            "validity_per_s": n_valid / spent["validity"] if spent["validity"] > 0 else None,
            "cost_per_s": n_cost / spent["cost"] if spent["cost"] > 0 else None,
            "validity_per_solve_s": n_valid / solve_s if solve_s > 0 else None,
            "cost_per_solve_s": n_cost / solve_s if solve_s > 0 else None,
        },
        dubins_fallbacks=fallbacks[0],
    )
    out["ok"] = any(imp["success"] for imp in improvements)
    return out


def child_main(conn, payload: tuple[str, Any], planner: str, deadline_wall: float | None, seed: int, params) -> None:
    """Entry point of the child process: stream each improvement, then one ``{"type": "final", ...}`` summary
    (without the improvements, already sent) through ``conn``. It ends with its parent (the forkserver,
    which ends with the process that plans; :mod:`planner.util.children`)."""
    die_with_parent()
    try:
        out = solve(payload, planner, deadline_wall, seed, params, send=conn.send)
        out.pop("improvements", None)
    except BaseException as exc:  # report, never hang
        out = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
    out["type"] = "final"
    conn.send(out)
    conn.close()
    # skip interpreter teardown: nanobind's leak report at exit is noise, and teardown can hang
    os._exit(0)
