"""OMPL peers: ``ompl-rrtstar``, ``ompl-informedrrtstar``, ``ompl-bitstar`` (the ``peers`` extra, ompl==2.0.1).

Same scenario, same objective, same time budget as our planners: geometric planning on OMPL's
``DubinsStateSpace`` with turning radius v / u_max, validity = our ``World.is_free_xy``, and an
``ob.OptimizationObjective`` subclass whose ``motionCost`` integrates our running cost (alpha + C_map) dt
along the Dubins edge (overriding ``motionCost`` itself: a Python ``StateCostIntegralObjective.stateCost``
override is silently ignored by the bindings). The goal is the goal disk (any heading).

OMPL runs in a spawned child process (:mod:`planner.planners.ompl_worker`) with a watchdog: the parent
waits for the budget plus ``margin_s`` and then kills the child; a hang or a crash is a failed run, not a
stopped sweep. The child solves until an absolute deadline a little before the budget ends so that the
result, converted here, still arrives within it.

Conversion: the solution path is densely interpolated along its Dubins segments; the heading is resampled
at the arc spacing v t_s (t_s = 0.1 s), giving piecewise-constant turn rates u_k = delta theta / t_s
(clipped to the bound; segment durations are thus rounded to t_s). The controls are rolled out with our
model, cut at the first state inside the goal disk, and re-scored and checked for feasibility by our own
objective (:func:`~planner.planners.base.result_from_controls`); OMPL's cost is kept only as a diagnostic.

Registered only when ``ompl`` can be found (``importlib.util.find_spec``), so this module imports cleanly
without it; ompl itself is imported only in the child.
"""

from __future__ import annotations

import importlib.util
import multiprocessing as mp
import time
from dataclasses import dataclass

import numpy as np

from planner.planners.base import Budget, PlanResult, register, result_from_controls

__all__ = ["OMPL_AVAILABLE", "OmplParams", "path_to_controls"]

OMPL_AVAILABLE = importlib.util.find_spec("ompl") is not None
OMPL_PLANNERS = ("ompl-rrtstar", "ompl-informedrrtstar", "ompl-bitstar")


@dataclass(frozen=True)
class OmplParams:
    """time_s: the cap when no budget is given (s; then the first exact solution ends the run, which makes it
    deterministic per seed); margin_s: watchdog grace after the budget (s);
    reserve_s: time kept back from the budget for conversion and scoring (s); goal_shrink: the child's goal
    disk radius as a fraction of the scenario's (its path then enters the real disk, where it is cut);
    check_resolution_m: OMPL's motion validity-check spacing; cost_step_m: cost-integration spacing."""

    time_s: float = 5.0
    margin_s: float = 5.0
    reserve_s: float = 0.5
    goal_shrink: float = 0.9
    check_resolution_m: float = 0.25
    cost_step_m: float = 1.5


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


def _cut_at_goal(scenario, u: np.ndarray) -> np.ndarray:
    states = scenario.car.rollout(np.array(scenario.start), u)[0]
    inside = scenario.objective.in_goal(states[1:, :2])
    if inside.any():
        return u[: int(np.argmax(inside)) + 1]
    return u


class OmplPeer:
    name = "ompl-peer"  # each registered subclass gets its own name
    # OMPL plans in a child process under a wall-clock cap, so a run may stop at a different iteration
    # from one call to the next: same seed, same result holds only when the cap is not reached.
    bit_for_bit = False
    params: OmplParams

    def __init__(self, params: OmplParams | None = None) -> None:
        self.params = params or OmplParams()

    def _fail(self, scenario, stats: dict) -> PlanResult:
        return result_from_controls(self.name, self.params, scenario, np.zeros(0), stats=stats)

    def plan(self, scenario, rng: np.random.Generator, budget: Budget | None = None) -> PlanResult:
        if not OMPL_AVAILABLE:
            raise RuntimeError(f"{self.name}: the ompl package is not installed (pip install 'costaware[peers]', "
                               "ompl==2.0.1)")
        from planner.planners.ompl_worker import child_main

        p = self.params
        t0 = time.perf_counter()
        timed = budget is not None and budget.seconds is not None
        total = max(0.0, budget.seconds - budget.elapsed()) if timed else p.time_s
        deadline_wall = time.time() + total - p.reserve_s
        seed = int(rng.integers(0, 2**31 - 1))
        ctx = mp.get_context("spawn")
        recv, send = ctx.Pipe(duplex=False)
        proc = ctx.Process(target=child_main, args=(send, scenario.to_toml(), self.name, deadline_wall, seed,
                                                    p.goal_shrink, p.check_resolution_m, p.cost_step_m,
                                                    not timed),
                           daemon=True)
        proc.start()
        send.close()
        out = None
        try:
            if recv.poll(total + p.margin_s):
                out = recv.recv()
        except (EOFError, OSError):
            out = None  # the child died without answering (a crash)
        finally:
            if proc.is_alive():
                proc.join(0.5)
            hung = proc.is_alive()
            if hung:
                proc.kill()
            proc.join(2.0)
            recv.close()
        stats = {"wall_time_s": time.perf_counter() - t0, "seed": seed, "exitcode": proc.exitcode,
                 "unfinished": False}
        if out is None:
            stats["error"] = "watchdog: killed after budget + margin (hang)" if hung else \
                f"child process died (exit code {proc.exitcode})"
            return self._fail(scenario, stats)
        stats.update({k: v for k, v in out.items() if k != "states"})
        if not out.get("ok"):
            return self._fail(scenario, stats)
        car = scenario.car
        u = path_to_controls(np.array(out["states"]), car.speed, car.ts, car.max_turn_rate)
        u = _cut_at_goal(scenario, u)
        ev = scenario.objective.evaluate(np.array(scenario.start), u[None, :])
        n_ok = int(ev.feasible_prefix()[0])
        if n_ok < len(u):  # the converted path clips a zone: keep its feasible prefix (a failed run)
            stats["infeasible_after_conversion"] = True
            u = u[:n_ok]
        stats["wall_time_s"] = time.perf_counter() - t0
        return result_from_controls(self.name, p, scenario, u, stats=stats)


if OMPL_AVAILABLE:
    for _name in OMPL_PLANNERS:
        register(_name, OmplParams)(type(f"Ompl_{_name.replace('-', '_')}", (OmplPeer,), {}))

