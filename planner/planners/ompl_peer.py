"""OMPL peers (the ``peers`` extra, ompl==2.0.1): the asymptotically optimal geometric planners the wheel
exposes, on our problem, scored by our objective.

Registered: ``ompl-rrtstar`` (RRT*), ``ompl-informedrrtstar`` (Informed RRT*), ``ompl-sorrtstar`` (SORRT*),
``ompl-bitstar`` (BIT*), ``ompl-aorrtc`` (AORRTC), ``ompl-fmt`` (FMT*) and ``ompl-bfmt`` (BFMT*), each with
OMPL's default settings except where stated here. Not in the 2.0.1 wheel (checked in its ``ompl.geometric``
and ``ompl.control``): AIT*, EIT*, ABIT*, BLIT*, T-RRT, LBT-RRT, RRT#, RRTX, CForest, LazyPRM*; SST is bound
only as ``ompl.control.SST`` without a constructor ("no constructor defined"). PRM* is in the wheel but not
registered: its roadmap is undirected, and a Dubins edge checked from a to b says nothing about b to a.

Problem: geometric planning on OMPL's ``DubinsStateSpace`` with turning radius v / u_max; validity = our
``World.is_free_xy`` (an edge is checked at its states every ``check_resolution_m``, in one vectorised
call); the goal is the goal disk shrunk
to ``goal_shrink`` of its radius, any heading; an ``ob.OptimizationObjective`` subclass whose
``motionCost`` integrates our running cost (alpha + C_map) dt along the Dubins edge (trapezoid; overriding
``motionCost`` itself: a Python ``StateCostIntegralObjective.stateCost`` override is silently ignored).

Heuristic. Informed planners are only as informed as the objective's heuristics. The 2.0.1 bindings
cannot take a Python cost-to-go (``setCostToGoHeuristic`` rejects every Python callable: the binding lacks
nanobind's ``std::function`` caster), so ``costToGo`` stays OMPL's default, zero. Everything else these
planners know comes through ``motionCostHeuristic(a, b)``, which we make the fast-marching bound
(:mod:`planner.reference`, no turning limit, zones masked):

    h(a, b) = max(c_min |a - b| / v,  k |T_goal(a) - T_goal(b)|,  k |T_start(a) - T_start(b)|)

T_goal is the cost-to-go field from the goal disk, T_start the cost-to-come field from the start, c_min
the least running cost, k = 1 - ``heuristic_margin``. Each term is admissible between *arbitrary* states:
the cost-weighted geodesic distance d in the free space is a metric, and T_goal(a) <= d(a, b) + T_goal(b)
(likewise for T_start), so |T(a) - T(b)| <= d(a, b) <= the cost of any collision-free edge or path from a
to b (an edge through a zone may cost less, but it is invalid and never part of a solution; the tests
check h against the cost of random collision-free edges). The margin absorbs the fields'
discretisation error (at 0.2 m, T_goal(start) is 0.4-0.8 % above the Richardson-extrapolated bound on the
built-in scenarios, from the zone mask's staircase) and OMPL's own trapezoid integration of the edge cost.
What each planner calls (OMPL 2.0.1 source, and counted by instrumenting the objective in the tests):

- BIT*: h(start, x) as its cost-to-come estimate, h(x, goal sample) as its cost-to-go estimate
  (= k T_goal(x), the goal samples lie in the disk where T_goal = 0) and h(x, y) for edges: it orders and
  prunes with both fields.
- FMT*, BFMT* (``setHeuristics(True)``): h(x, goal sample), h(x, start) for BFMT*'s reverse tree.
  BFMT* checks and costs its reverse tree's edges from parent to child (``checkMotion(xMin, x)`` in
  either tree, OMPL 2.0.1), while its path runs them the other way: on the asymmetric Dubins space its
  solutions can leave the free space, and a converted plan that clips a zone is a failed solution.
- Informed RRT*, SORRT*: informed (rejection) sampling keeps x when h(start, x) + costToGo(x) < c_best,
  i.e. with the cost-to-come field only, since costToGo is zero; SORRT* orders its batches by the same
  value. Their tree pruning uses ``motionCost(start, x)`` (OMPL's "admissible cost-to-come", a lower
  bound only for path length; for a cost integral it is not one), as OMPL does.
- RRT*: OMPL's defaults use no heuristic.
- AORRTC: optimises path length (its cost bound is ``path->length()``, its trees grow by
  ``si->distance``) whatever the objective; it is a length-optimal peer, scored by our J. It is unstable
  in 2.0.1: it segfaults inside ``AOXRRTConnect::solve`` (also on a bare Dubins problem without
  obstacles, in 3 of 6 seeds of a 3 s run) or loops without checking its termination condition; the
  watchdog turns both into failed runs, and solutions streamed before a crash still count.

``heuristic="goal"`` drops T_start, ``"euclidean"`` both fields (the former c_min x distance / v
heuristic). The fields are computed in the child, inside the budget, like lattice A*'s.

Processes and timing. Each run is a child process with a watchdog: the parent waits for the budget plus
``margin_s``, then kills the child; a hang or a crash is a failed run, not a stopped sweep. Children are
forked from a forkserver that has already imported ompl and our modules (``spawn`` where there is no
forkserver), and receive the scenario pickled with its cost-map and distance caches warm (our own planners
also receive a built scenario), so a run pays about 0.1 s of process start instead of about 2 s;
:meth:`OmplPeer.warm_up` starts the forkserver ahead of a timed run. OMPL's seed can be set only once per
process, another reason for a process per run. The child solves in slices until ``budget - reserve_s``
and records every improved solution (:mod:`planner.planners.ompl_worker`); each is converted and scored by
our objective in the child as it is found, and the answer is the best by our J.

``stats["anytime"]``: the run's best-so-far curve (its plans in ``extras["anytime_controls"]``), ``[t_s, J]``
pairs, t_s the smallest budget (s) with
which a run would have returned a plan of cost J: the time the solution was read (since ``plan`` was
called, process start, fields and OMPL setup included) plus ``reserve_s``. The solution at time t does not
depend on the total budget (the slices and FMT*'s sample schedule do not), so one long run gives every
shorter budget (``budget_use = "anytime"``).

Conversion: the path is interpolated along its Dubins segments every 0.05 m, the heading resampled at
the arc spacing v t_s, giving piecewise-constant turn rates u_k = delta theta / t_s (clipped to the bound;
segment durations are thus rounded to t_s), rolled out with our model, cut at the first state inside the
goal disk, and kept to its feasible prefix (a converted path that clips a zone is a failed solution); the
final plan is re-scored by :func:`~planner.planners.base.result_from_controls`. OMPL's cost is kept only
as a diagnostic.

Registered only when ``ompl`` can be found (``importlib.util.find_spec``), so this module imports cleanly
without it; ompl itself is imported only in the child (and the forkserver).
"""

from __future__ import annotations

import importlib.util
import math
import multiprocessing as mp
import pickle
import time
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from planner.planners.base import NON_NEGATIVE, Budget, PlanResult, Range, register, result_from_controls
from planner.planners.ompl_worker import PLANNERS, child_main

__all__ = ["OMPL_AVAILABLE", "OMPL_PLANNERS", "OmplParams", "OmplPeer", "convert_path", "path_to_controls"]

def _ompl_installed() -> bool:
    try:
        return importlib.util.find_spec("ompl") is not None
    except (ImportError, ValueError):  # a broken or blocked install counts as absent
        return False


OMPL_AVAILABLE = _ompl_installed()
OMPL_PLANNERS = tuple(PLANNERS)
HEURISTICS = ("fmm", "goal", "euclidean")
MIN_SOLVE_S = 0.05  # s: a budget with less than this left after reserve_s is not worth a process
# imported once by the forkserver, so that a child starts with them loaded
_PRELOAD = ["numpy", "planner.scenario", "planner.reference", "planner.planners.ompl_peer",
            "planner.planners.ompl_worker", "ompl.base", "ompl.geometric", "ompl.util"]


@dataclass(frozen=True)
class OmplParams:
    """time_s: the wall-time cap of the solve when no budget is given (s; then the first solution ends the
    run); margin_s: watchdog grace after the budget (s); reserve_s: time kept back from the budget for the
    answer to reach the parent (s); goal_shrink: the child's goal disk radius as a fraction of the
    scenario's (its path then enters the real disk, where it is cut); check_resolution_m: spacing (m) of
    the states at which an edge is checked; cost_step_m: spacing (m) of the edge-cost trapezoid (at 1 m
    within 0.07 % of the exact integral in the median, 0.6 % at worst, on 300 random edges of paper-2);
    heuristic: "fmm" (goal and start fields), "goal" (goal field only) or "euclidean" (c_min x distance / v);
    heuristic_resolution_m: the fields' node spacing (m); heuristic_margin: the fields are scaled by
    1 - margin (admissibility despite their discretisation error);
    fmt_samples: FMT*/BFMT*: samples of the first run, doubled each run until the budget;
    goal_samples: goal states the goal region hands out (BIT* and FMT* make each a vertex);
    work_slice: without a budget, slice length in callbacks (the work clock: state and edge checks, edge
    costs, heuristics);
    work_limit: without a budget, stop after this many callbacks instead of at the first solution
    (0: first solution) -- a reproducible anytime run."""

    time_s: float = 5.0
    margin_s: float = 2.0
    reserve_s: float = 0.1
    goal_shrink: float = 0.9
    check_resolution_m: float = 0.25
    cost_step_m: float = 1.0
    heuristic: str = "fmm"
    heuristic_resolution_m: float = 0.2
    heuristic_margin: float = 0.02
    fmt_samples: int = 100
    goal_samples: int = 16
    work_slice: int = 2000
    work_limit: int = 0
    RANGES: ClassVar[dict] = {"heuristic": HEURISTICS, "work_limit": NON_NEGATIVE,
                              "heuristic_margin": Range(0.0, 1.0, hi_open=True)}

    def __post_init__(self) -> None:
        for key in ("time_s", "check_resolution_m", "cost_step_m", "heuristic_resolution_m"):
            if not getattr(self, key) > 0:
                raise ValueError(f"{key}: expected > 0, got {getattr(self, key)}")
        for key in ("margin_s", "reserve_s"):
            if not getattr(self, key) >= 0:
                raise ValueError(f"{key}: expected >= 0 s, got {getattr(self, key)}")
        if not 0 < self.goal_shrink <= 1:
            raise ValueError(f"goal_shrink: expected in (0, 1], got {self.goal_shrink}")
        if self.heuristic not in HEURISTICS:
            raise ValueError(f"heuristic: expected one of {', '.join(HEURISTICS)}, got {self.heuristic!r}")
        if not 0 <= self.heuristic_margin < 1:
            raise ValueError(f"heuristic_margin: expected in [0, 1), got {self.heuristic_margin}")
        if self.goal_samples < 1:
            raise ValueError(f"goal_samples: expected >= 1, got {self.goal_samples}")
        if self.fmt_samples < 10:
            raise ValueError(f"fmt_samples: expected >= 10, got {self.fmt_samples}")
        if self.work_slice < 1:
            raise ValueError(f"work_slice: expected >= 1 callback, got {self.work_slice}")
        if self.work_limit < 0:
            raise ValueError(f"work_limit: expected >= 0 callbacks, got {self.work_limit}")


def path_to_controls(states: np.ndarray, speed: float, ts: float, u_max: float) -> np.ndarray:
    """Piecewise-constant turn rates (K,) at period ``ts`` that follow a dense (x, y, yaw) path."""
    st = np.asarray(states, float)
    if len(st) < 2:
        return np.zeros(0)
    seg = np.hypot(np.diff(st[:, 0]), np.diff(st[:, 1]))
    s = np.concatenate([[0.0], np.cumsum(seg)])
    yaw = np.unwrap(st[:, 2])
    step = speed * ts
    k = int(np.ceil(s[-1] / step))
    grid = np.minimum(np.arange(k + 1) * step, s[-1])
    theta = np.interp(grid, s, yaw)
    u = np.diff(theta) / ts
    return np.clip(u, -u_max, u_max)


def convert_path(scenario, states: np.ndarray) -> tuple[np.ndarray, bool]:
    """Our controls for a dense (x, y, yaw) path: turn rates at t_s, cut at the first state inside the goal
    disk, kept to their feasible prefix. Returns (controls, clipped): clipped when the converted path
    left the free space (the prefix then does not reach the goal)."""
    car = scenario.car
    u = path_to_controls(states, car.speed, car.ts, car.max_turn_rate)
    start = np.array(scenario.start, dtype=float)
    rolled = car.rollout(start, u)[0]
    inside = scenario.objective.in_goal(rolled[1:, :2])
    if inside.any():
        u = u[: int(np.argmax(inside)) + 1]
    n_ok = int(scenario.objective.evaluate(start, u[None, :]).feasible_prefix()[0])
    return u[:n_ok], n_ok < len(u)


_PAYLOAD: list = [None, None]  # (scenario, payload) of the last scenario sent: pickling 26 MB takes ~0.1 s


def _payload(scenario) -> tuple[str, Any]:
    """The scenario as the child receives it: pickled with its caches warm, else as TOML text."""
    if _PAYLOAD[0] is scenario:
        return _PAYLOAD[1]
    scenario.objective.evaluate(np.array(scenario.start), np.zeros((1, 2)))  # build map and distance caches
    try:
        data = ("pickle", pickle.dumps(scenario, protocol=pickle.HIGHEST_PROTOCOL))
    except Exception:  # a scenario holding something unpicklable: the child rebuilds it (slower)
        data = ("toml", scenario.to_toml())
    _PAYLOAD[:] = [scenario, data]
    return data


def _context():
    if "forkserver" in mp.get_all_start_methods():
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(_PRELOAD)  # effective when the forkserver starts (once per process)
        return ctx
    return mp.get_context("spawn")


class OmplPeer:
    """One OMPL planner in a watched child process (see the module docstring)."""

    name = "ompl-peer"  # each registered subclass gets its own name
    # Without a budget a run is timed by the work clock (callbacks), so it is reproducible per seed;
    # under a budget it is wall-clock driven, like every planner stopped by its budget.
    bit_for_bit: ClassVar[bool] = True
    budget_use: ClassVar[str] = "anytime"
    _child_target = staticmethod(child_main)  # the child's entry point (tests substitute a misbehaving one)
    params: OmplParams

    def __init__(self, params: OmplParams | None = None) -> None:
        self.params = params or OmplParams()

    @staticmethod
    def warm_up(scenario=None) -> None:
        """Start the forkserver (importing ompl there) and prepare ``scenario``'s payload, so that a timed
        run pays neither. Not needed for correctness."""
        ctx = _context()
        if ctx.get_start_method() == "forkserver":
            from multiprocessing import forkserver

            forkserver.ensure_running()
        if scenario is not None:
            _payload(scenario)

    def _fail(self, scenario, stats: dict) -> PlanResult:
        return result_from_controls(self.name, self.params, scenario, np.zeros(0), stats=stats)

    def plan(self, scenario, rng: np.random.Generator, budget: Budget | None = None) -> PlanResult:
        if not OMPL_AVAILABLE:
            raise RuntimeError(f"{self.name}: the ompl package is not installed (pip install 'costaware[peers]', "
                               "ompl==2.0.1)")
        p = self.params
        t0, t0_wall = time.perf_counter(), time.time()
        timed = budget is not None and budget.seconds is not None
        total = max(0.0, budget.seconds - budget.elapsed()) if timed else p.time_s
        deadline_wall = t0_wall + total - p.reserve_s if timed else None
        seed = int(rng.integers(0, 2**31 - 1))
        if timed and total - p.reserve_s < MIN_SOLVE_S:  # e.g. the protocol's last sliver of a deadline
            return self._fail(scenario, {"seed": seed, "unfinished": True, "anytime": [], "improvements": 0,
                                         "error": f"budget {total:.3f} s too short to start a run",
                                         "wall_time_s": time.perf_counter() - t0})
        payload = _payload(scenario)
        ctx = _context()
        recv, send = ctx.Pipe(duplex=False)
        proc = ctx.Process(target=self._child_target, args=(send, payload, self.name, deadline_wall, seed, p),
                           daemon=True)
        proc.start()
        send.close()
        # without a budget the child's cap is time_s of solving after its setup (fields, OMPL)
        wait_until = t0 + (total + p.margin_s if timed else total + p.margin_s + 5.0)
        improvements: list[dict[str, Any]] = []
        final, crashed = None, False
        try:
            while final is None:
                left = wait_until - time.perf_counter()
                if left <= 0 or not recv.poll(left):
                    break  # the watchdog's time is up
                msg = recv.recv()
                if msg.get("type") == "improvement":
                    improvements.append(msg)
                else:
                    final = msg
        except (EOFError, OSError):
            crashed = True  # the child died without a final answer (OMPL crashed)
        finally:
            if proc.is_alive():
                proc.join(0.5)
            hung = proc.is_alive()
            if hung:
                proc.kill()
            proc.join(2.0)
            recv.close()
        stats: dict[str, Any] = {"seed": seed, "exitcode": proc.exitcode, "child_pid": proc.pid, "unfinished": False}
        if final is None:
            stats["error"] = "watchdog: killed after budget + margin (hang)" if hung and not crashed else \
                f"child process died (exit code {proc.exitcode})"
            if deadline_wall is not None:  # what it found within its time still counts
                improvements = [imp for imp in improvements if imp["t_wall"] <= deadline_wall]
        else:
            final.pop("type", None)
            stats.update(final)
        shift = p.reserve_s if timed else 0.0
        curve, curve_controls, best, best_j = [], [], None, math.inf
        for i, imp in enumerate(improvements):
            if imp["success"] and imp["cost"] < best_j:
                best, best_j = i, imp["cost"]
                curve.append([imp["t_wall"] - t0_wall + shift, best_j])
                curve_controls.append(np.asarray(imp["controls"]))
        stats["anytime"] = curve
        stats["improvements"] = len(improvements)
        stats["infeasible_after_conversion"] = sum(imp["clipped"] for imp in improvements)
        # every solution read: [t_s, work (callbacks), J, success] (tests compare runs on the work clock)
        stats["improvement_log"] = [[imp["t_wall"] - t0_wall + shift, int(imp["work"]), imp["cost"], imp["success"]]
                                    for imp in improvements]
        stats["wall_time_s"] = time.perf_counter() - t0
        if best is None:
            return self._fail(scenario, stats)
        stats["ompl_cost"] = improvements[best]["ompl_cost"]
        return result_from_controls(self.name, p, scenario, np.asarray(improvements[best]["controls"]),
                                    stats=stats, extras={"anytime_controls": curve_controls})


# AORRTC (OMPL 2.0.1) segfaults or loops without checking its termination condition in a share of runs,
# on some seeds and not others (measured): its runs are not reliably reproducible
_NOT_REPRODUCIBLE = ("ompl-aorrtc",)

if OMPL_AVAILABLE:
    for _name in OMPL_PLANNERS:
        _attrs = {"bit_for_bit": False} if _name in _NOT_REPRODUCIBLE else {}
        register(_name, OmplParams)(type(f"Ompl_{_name.replace('-', '_')}", (OmplPeer,), _attrs))
