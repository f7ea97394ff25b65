"""The child-process side of the OMPL peers (see :mod:`planner.planners.ompl_peer`).

Runs in a fresh (spawned) interpreter: rebuilds the scenario from its TOML text, sets up geometric planning
on ``DubinsStateSpace`` (turning radius v / u_max) with our validity test and our running cost, solves until
an absolute wall-clock deadline, and sends back the solution path densely interpolated as (x, y, yaw) rows.
Nothing OMPL reports is trusted beyond the path itself: the parent re-scores it with our objective.
"""

from __future__ import annotations

import math
import time
import tomllib
from typing import Any

import numpy as np

PLANNERS = {"ompl-rrtstar": "RRTstar", "ompl-informedrrtstar": "InformedRRTstar", "ompl-bitstar": "BITstar"}
DENSE_STEP_M = 0.05  # spacing of the returned path states


def _solve(toml_text: str, planner: str, deadline_wall: float, seed: int, goal_shrink: float,
           check_resolution_m: float, cost_step_m: float, first_solution: bool = False) -> dict[str, Any]:
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    from planner.scenario import parse_scenario

    ou.setLogLevel(ou.LOG_NONE)
    ou.RNG.setSeed(int(seed) % (2**31 - 1) + 1)
    t_setup = time.time()
    sc = parse_scenario(tomllib.loads(toml_text), "<ompl child>")
    obj = sc.objective
    world = sc.world
    v = sc.car.speed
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

    def valid(s) -> bool:
        return bool(world.is_free_xy(np.array([s.getX()]), np.array([s.getY()]))[0])

    ss.setStateValidityChecker(valid)
    si.setStateValidityCheckingResolution(check_resolution_m / space.getMaximumExtent())
    tmp = space.allocState()
    gx_, gy_ = np.meshgrid(np.linspace(ws.xmin, ws.xmax, 200), np.linspace(ws.ymin, ws.ymax, 200))
    c_min = float(np.min(obj.running_cost_xy(gx_, gy_)))

    def c_at(x: float, y: float) -> float:
        return float(obj.running_cost_xy(np.array([x]), np.array([y]))[0])

    class CostIntegral(ob.OptimizationObjective):
        """J = integral of (alpha + C_map) dt along the Dubins edge, trapezoid at <= cost_step_m spacing."""

        def stateCost(self, s):
            return ob.Cost(c_at(s.getX(), s.getY()))

        def motionCost(self, s1, s2):
            d = space.distance(s1, s2)
            n = max(2, int(math.ceil(d / cost_step_m)) + 1)
            xs, ys = np.empty(n), np.empty(n)
            for i, f in enumerate(np.linspace(0.0, 1.0, n)):
                space.interpolate(s1, s2, float(f), tmp)
                xs[i], ys[i] = tmp.getX(), tmp.getY()
            c = obj.running_cost_xy(xs, ys)
            return ob.Cost(float(np.trapezoid(c, dx=d / (n - 1)) / v))

        def motionCostHeuristic(self, s1, s2):
            return ob.Cost(c_min * math.hypot(s1.getX() - s2.getX(), s1.getY() - s2.getY()) / v)

    objective = CostIntegral(si)
    ss.setOptimizationObjective(objective)
    gx, gy, r = sc.goal[0], sc.goal[1], sc.goal_radius * goal_shrink

    class GoalDisk(ob.GoalSampleableRegion):
        """Any heading inside a disk a little smaller than the goal disk (the parent cuts at the real one)."""

        def __init__(self, si_) -> None:
            super().__init__(si_)
            self.setThreshold(1e-3)  # a zero threshold is never satisfied (measured)
            self._rng = np.random.default_rng(seed)

        def distanceGoal(self, s):
            return max(0.0, math.hypot(s.getX() - gx, s.getY() - gy) - r)

        def sampleGoal(self, s):
            a, rr = self._rng.uniform(0, 2 * math.pi), r * math.sqrt(self._rng.uniform())
            s.setX(gx + rr * math.cos(a))
            s.setY(gy + rr * math.sin(a))
            s.setYaw(self._rng.uniform(-math.pi, math.pi))

        def maxSampleCount(self):
            # BIT* draws goal states until none are left; a huge count makes it loop for ever (measured)
            return 64

    start = space.allocState()
    start.setX(sc.start[0])
    start.setY(sc.start[1])
    start.setYaw(sc.start[2])
    ss.setStartState(start)
    goal = GoalDisk(si)
    ss.setGoal(goal)
    ss.setPlanner(getattr(og, PLANNERS[planner])(si))
    ss.setup()
    solve_s = deadline_wall - time.time()
    if solve_s <= 0.05:
        return {"ok": False, "error": "no time left after setup", "setup_s": time.time() - t_setup}
    t0 = time.time()
    if first_solution:  # no budget: stop at the first exact solution (deterministic per seed), time_s at most
        ptc = ob.plannerOrTerminationCondition(ob.timedPlannerTerminationCondition(solve_s),
                                               ob.exactSolnPlannerTerminationCondition(ss.getProblemDefinition()))
        status = ss.solve(ptc)
    else:
        status = ss.solve(solve_s)
    solve_time = time.time() - t0
    exact = bool(ss.haveExactSolutionPath())
    out: dict[str, Any] = {"ok": exact, "status": str(status), "solve_s": solve_time, "setup_s": t0 - t_setup,
                           "requested_s": solve_s}
    if not exact:
        return out
    path = ss.getSolutionPath()
    length = float(path.length())
    out["ompl_cost"] = float(path.cost(objective).value())  # diagnostic only, never used for scoring
    out["ompl_length_m"] = length
    out["waypoints"] = path.getStateCount()
    path.interpolate(max(2, int(length / DENSE_STEP_M) + 2))
    states = [(path.getState(i).getX(), path.getState(i).getY(), path.getState(i).getYaw())
              for i in range(path.getStateCount())]
    out["states"] = states
    return out


def child_main(conn, toml_text: str, planner: str, deadline_wall: float, seed: int, goal_shrink: float = 0.9,
               check_resolution_m: float = 0.25, cost_step_m: float = 1.5, first_solution: bool = False) -> None:
    """Entry point of the child process: solve and send one dict through ``conn``."""
    try:
        out = _solve(toml_text, planner, deadline_wall, seed, goal_shrink, check_resolution_m, cost_step_m,
                     first_solution)
    except BaseException as exc:  # report, never hang
        out = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
    conn.send(out)
    conn.close()
    # skip interpreter teardown: nanobind's leak report at exit is noise, and teardown can hang
    import os

    os._exit(0)
