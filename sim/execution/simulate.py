"""Glue between a scenario, a plan and the MuJoCo executor: run a plan and summarise the run.

The simulator receives a scenario and a plan and never plans.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from planner.model.result import PlanResult
from planner.model.scenario import Scenario
from planner.model.terrain import load_terrain
from planner.protocol import ProtocolResult
from sim.execution.execute import Perturbation, SimResult, execute
from sim.execution.sensing import Sensing

__all__ = ["simulate", "sim_summary"]


def simulate(
    scenario: Scenario,
    plan: PlanResult | ProtocolResult | np.ndarray,
    mode: str = "closed",
    perturbation: Perturbation | None = None,
    *,
    settle_s: float = 2.0,
    control_rate_hz: float = 100.0,
    sensing: Sensing | None = None,
) -> SimResult:
    """Execute a plan from the scenario's start on the MuJoCo robot and return the run, tick by tick.

    plan: a :class:`~planner.planners.base.PlanResult`, a :class:`~planner.protocol.ProtocolResult` (its
        best run) or the controls themselves (rad/s at the scenario's t_s).
    mode: "closed" (Kanayama tracking, default) or "open" (feed-forward wheel speeds only).
    sensing: what the controller knows of the pose; None -> ``Sensing()`` (EKF on encoders, gyro and RTK fixes,
        20 ms latency); ``Sensing(mode="ideal")`` reads the true pose. The errors are always against the truth.

    Cost is accumulated with the scenario's own running cost (alpha + C_map + w_Phi Phi) along the simulated
    chassis position: ``result.cost`` is J_sim and ``result.plan_cost`` the plan's own J (when the plan
    carries it), so ``result.cost / result.plan_cost - 1`` is the relative cost error; the tracking errors are
    ``result.position_error_m`` (per tick) and its ``max_`` / ``rms_`` summaries.
    """
    if isinstance(plan, ProtocolResult):
        if plan.best is None:
            raise ValueError(
                f"plan: {plan.planner} found no successful run in {len(plan.runs)} runs: nothing to simulate"
            )
        plan = plan.best
    plan_cost = float(plan.cost) if isinstance(plan, PlanResult) else None
    controls = plan.controls if isinstance(plan, PlanResult) else np.asarray(plan, dtype=float)
    if controls.ndim != 1 or controls.size == 0:
        raise ValueError(f"plan: expected a non-empty control sequence (K,) in rad/s, got shape {controls.shape}")
    run = execute(
        scenario.world,
        scenario.objective.running_cost,
        scenario.start,
        controls,
        scenario.car.ts,
        scenario.car.speed,
        goal=scenario.goal,
        goal_radius=scenario.goal_radius,
        mode=mode,
        control_rate_hz=control_rate_hz,
        settle_s=settle_s,
        perturbation=perturbation,
        sensing=sensing,
        terrain=load_terrain(scenario.terrain) if scenario.terrain is not None else None,
    )
    return dataclasses.replace(run, plan_cost=plan_cost) if plan_cost is not None else run


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def sim_summary(
    scenario: Scenario, planner: str, seed: int | None, plan_cost: float | None, sim: SimResult
) -> dict[str, Any]:
    """The summary that ``costaware sim --json`` prints and recordings store."""
    rel = (sim.cost - plan_cost) / plan_cost if plan_cost else None
    out: dict[str, Any] = {
        "scenario": scenario.name,
        "planner": planner,
        "seed": seed,
        "mode": sim.mode,
        "reached_goal": sim.reached_goal,
        "collided": sim.collided,
        "stalled": sim.stalled,
        "stall_time_s": sim.stall_time_s,
        "diverged": sim.diverged,
        "diverge_time_s": sim.diverge_time_s,
        "diverge_reason": sim.diverge_reason,
        "energy_j": sim.energy_j,
        "J_plan": plan_cost,
        "J_sim": sim.cost,
        "J_rel_diff": rel,
        "max_position_error_m": sim.max_position_error_m,
        "rms_position_error_m": sim.rms_position_error_m,
        "final_position_error_m": sim.final_position_error_m,
        "max_heading_error_rad": sim.max_heading_error_rad,
        "max_cross_track_error_m": sim.max_cross_track_error_m,
        "sensing": sim.sensing,
        "max_estimation_error_m": sim.max_estimation_error_m,
        "rms_estimation_error_m": sim.rms_estimation_error_m,
        "min_clearance_m": _finite(sim.min_clearance_m),
        "min_wall_clearance_m": _finite(sim.min_wall_clearance_m),
        "saturation_fraction": sim.saturation_fraction,
        "sim_time_s": sim.sim_time_s,
        "plan_duration_s": sim.plan_duration_s,
        "wall_time_s": sim.wall_time_s,
        "real_time_factor": sim.real_time_factor,
        "control_rate_hz": sim.control_rate_hz,
    }
    if sim.stalled:
        k = min(int(round(sim.stall_time_s * sim.control_rate_hz)), len(sim.pose) - 1)
        out["stall_position_m"] = [float(sim.pose[k, 0]), float(sim.pose[k, 1])]
    if sim.collision is not None:
        c = sim.collision
        out["collision"] = {
            "time_s": c.time_s,
            "position_m": list(c.position_m),
            "geom": c.geom_name,
            "robot_geom": c.robot_geom_name,
        }
    return out
