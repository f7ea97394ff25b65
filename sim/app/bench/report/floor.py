"""What J / T can reach on a scenario: the floor no feasible trajectory goes below, and the loitering check.

J / T has no minimiser over trajectories of free duration: one that detours to the cheapest reachable spot
and circles there before heading for the goal drives J / T towards alpha + min C_map as it circles longer,
so the J / T of a planner's best is set by where its trajectory spends its time. The lattice reference
minimises J (as any grid A* minimises an additive cost), so ``(J/T) / (J/T)_ref`` compares with the J / T
of the J-optimal path and can fall below 1; ``J / J_ref`` and ``J / lower bound`` measure the distance
from the optimum of the problem the planners solve, min J. A J / T-optimal reference would need a bound
T <= T_max (by Dinkelbach's iteration, J - lambda T is a shortest-path problem whose negative loops where
C < lambda are the circling) and would depend on T_max. The report shows the floor (:func:`jt_floor`)
and the reference with closed loops inserted (:func:`loiter_check`) to make this visible.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from planner.export import scenario_arrays

__all__ = ["LOOPS", "jt_floor", "loiter_check"]


def jt_floor(scenario: Any) -> float:
    """alpha + the least C_map over the free space: no feasible trajectory has a lower J / T (a time average of
    C = alpha + C_map (+ w Phi >= 0)); circling near the minimum comes close where the map is flat there.

    The bilinear map's least value over a cell is at one of its corners, and a cell that holds a free point
    has a free corner (unless two zones almost touch across it), so the minimum is taken over the free
    nodes and their eight neighbours.
    """

    z = scenario_arrays(scenario)
    free = z["free"]
    near = free.copy()
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            shifted = np.zeros_like(free)
            ys = slice(max(dy, 0), free.shape[0] + min(dy, 0))
            yd = slice(max(-dy, 0), free.shape[0] + min(-dy, 0))
            xs = slice(max(dx, 0), free.shape[1] + min(dx, 0))
            xd = slice(max(-dx, 0), free.shape[1] + min(-dx, 0))
            shifted[yd, xd] = free[ys, xs]
            near |= shifted
    if not near.any():
        return float("nan")
    return float(scenario.alpha + z["grid"][near].min())


LOOPS = 10  # loops the loitering check inserts into the reference


def loiter_check(scenario: Any, controls: np.ndarray, loops: int = LOOPS) -> dict[str, float]:
    """J / T of a plan with ``loops`` closed circles inserted at the cheapest feasible place on its route.

    A circle of n control periods at the constant turn rate 2 pi / (n t_s) (n the fewest periods within the
    turn-rate bound) returns to the same pose, so the rest of the plan is unchanged and still ends in the goal
    disk; every loop adds its J_loop and n t_s of time, so J / T falls towards J_loop / (n t_s) the more loops
    there are. The loops stay feasible and outside the goal disk, so the plan still first enters the disk
    at its end; the result is checked with the objective's own evaluation. Returns the plan's J / T, the
    J / T with the loops, and the limit.
    """
    obj, car = scenario.objective, scenario.car
    u = np.asarray(controls, dtype=float)
    start = np.array(scenario.start, dtype=float)
    states = car.rollout(start, u)[0]
    n = math.ceil(2 * math.pi / (car.max_turn_rate * car.ts) - 1e-9)
    w = 2 * math.pi / (n * car.ts)
    best = (math.inf, 0, 1.0)
    for sign in (1.0, -1.0):  # a loop at every state before the goal, left and right
        ev = obj.evaluate(states[:-1], np.full((len(states) - 1, n), sign * w))
        keep = ev.feasible & (ev.goal_distance.min(axis=1) >= scenario.goal_radius)  # and outside the goal disk
        cost = np.where(keep, ev.cost, np.inf)
        i = int(np.argmin(cost))
        best = min(best, (float(cost[i]), i, sign))
    j_loop, i, sign = best
    base = obj.plan_metrics(start, u)
    out = {
        "mean_cost": base.mean_cost,
        "loops": loops,
        "loop_s": n * car.ts,
        "mean_cost_loops": math.nan,
        "mean_cost_limit": j_loop / (n * car.ts) if math.isfinite(j_loop) else math.nan,
    }
    if math.isfinite(j_loop):
        m = obj.plan_metrics(start, np.concatenate([u[:i], np.full(loops * n, sign * w), u[i:]]))
        if m.feasible and m.reached_goal:
            out["mean_cost_loops"] = m.mean_cost
    return out
