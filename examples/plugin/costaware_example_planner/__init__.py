"""``example-pursuit``: a plug-in planner for costaware, declared by this distribution's entry point.

One run shoots ``n_candidates`` closed-loop paths at once. Each follows a pure-pursuit steering law (turn
rate = ``gain`` x heading error to its target, clipped to the car's bound): the first towards the goal,
the others first towards a random via point (a uniform fraction 0.2-0.8 along the start-goal line,
offset across it by a normal draw of ``via_spread`` x its length, within the workspace), then towards
the goal. A path ends in the goal disk or after ``max_length_factor`` x the start-goal distance. The
cheapest feasible path that reaches the goal (J of the scenario's objective) is the plan.

The budget only stops a run (``budget_use = "stops"``): it is tested before every control period, and a
stopped run returns no plan, so a run is the same at any budget that does not stop it.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass

import numpy as np

from planner.model.dubins import wrap_angle
from planner.model.result import PlanResult, result_from_controls
from planner.planners import Budget, register

__all__ = ["PursuitParams", "PursuitPlanner"]


@dataclass(frozen=True)
class PursuitParams:
    """The planner's parameters; every one is checked > 0 by the registry."""

    n_candidates: int = 64  # paths shot per run (the first aims straight at the goal)
    gain: float = 2.0  # turn rate per radian of heading error (1/s)
    via_spread: float = 0.5  # std of the via points' offset across the start-goal line, x its length
    via_radius_m: float = 1.0  # a via point is passed within this distance (m)
    max_length_factor: float = 4.0  # a path is cut after this many start-goal distances


@register("example-pursuit", PursuitParams)
class PursuitPlanner:
    """Random via-point pursuit (see the module docstring)."""

    budget_use = "stops"

    def __init__(self, params: PursuitParams | None = None) -> None:
        self.params = params or PursuitParams()

    def plan(self, scenario, rng: np.random.Generator, budget: Budget | None = None) -> PlanResult:
        t0 = time.perf_counter()
        p, car, ws = self.params, scenario.car, scenario.workspace
        start = np.array(scenario.start, dtype=float)
        goal = np.array(scenario.goal, dtype=float)
        line = goal - start[:2]
        dist = float(np.hypot(*line))
        along, across = line / dist, np.array([-line[1], line[0]]) / dist
        n = p.n_candidates
        via = start[:2] + np.outer(rng.uniform(0.2, 0.8, n) * dist, along)
        via += np.outer(rng.normal(0.0, p.via_spread * dist, n), across)
        via[:, 0] = np.clip(via[:, 0], ws.xmin, ws.xmax)
        via[:, 1] = np.clip(via[:, 1], ws.ymin, ws.ymax)
        passed = np.zeros(n, dtype=bool)
        passed[0] = True  # the first path aims at the goal from the start
        periods = math.ceil(p.max_length_factor * dist / car.step_length)
        controls = np.zeros((n, periods))
        ends = np.full(n, -1)  # the period count at which each path entered the goal disk
        state = np.tile(start, (n, 1))
        for k in range(periods):
            if budget is not None and budget.expired():
                return self._result(scenario, np.zeros(0), t0, n, unfinished=True)
            target = np.where(passed[:, None], goal, via)
            bearing = np.arctan2(target[:, 1] - state[:, 1], target[:, 0] - state[:, 0])
            u = np.clip(p.gain * wrap_angle(bearing - state[:, 2]), -car.max_turn_rate, car.max_turn_rate)
            u[ends >= 0] = 0.0
            controls[:, k] = u
            state = car.rollout(state, u[:, None])[:, 1, :]
            passed |= np.hypot(*(state[:, :2] - via).T) < p.via_radius_m
            arrived = (ends < 0) & scenario.objective.in_goal(state)
            ends[arrived] = k + 1
            if np.all(ends >= 0):
                break
        reached = np.flatnonzero(ends > 0)
        best = None
        if len(reached):
            ev = scenario.objective.evaluate(start, controls[reached, : int(ends[reached].max())])
            steps = ends[reached]
            ok = ev.feasible_prefix() >= steps
            cost = np.array([ev.step_cost[i, :s].sum() for i, s in enumerate(steps)])
            if ok.any():
                best = int(reached[np.flatnonzero(ok)[np.argmin(cost[ok])]])
        plan = controls[best, : ends[best]] if best is not None else np.zeros(0)
        return self._result(scenario, plan, t0, n, reached=len(reached))

    def _result(self, scenario, controls: np.ndarray, t0: float, n: int, *, reached: int = 0, unfinished=False):
        stats = {"candidates": n, "reached_goal": reached, "unfinished": unfinished}
        stats["wall_time_s"] = time.perf_counter() - t0
        return result_from_controls(self.name, asdict(self.params), scenario, controls, stats=stats)
