"""Glue between a scenario, a plan and the MuJoCo executor: run a plan and summarise the run.

The simulator receives a scenario and a plan and never plans.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from sim.execution.execute import Perturbation, SimResult, execute

__all__ = ["simulate", "sim_summary"]


def simulate(scenario, controls: np.ndarray, *, mode: str = "closed", perturbation: Perturbation | None = None,
             settle_s: float = 2.0, control_rate_hz: float = 100.0) -> SimResult:
    """Execute ``controls`` (rad/s at the scenario's t_s) from the scenario's start on the MuJoCo robot.

    Cost is accumulated with the scenario's own running cost (alpha + C_map + w_Phi Phi) along the
    simulated chassis position.
    """
    return execute(scenario.world, scenario.objective.running_cost, scenario.start, np.asarray(controls, float),
                   scenario.car.ts, scenario.car.speed, goal=scenario.goal, goal_radius=scenario.goal_radius,
                   mode=mode, control_rate_hz=control_rate_hz, settle_s=settle_s, perturbation=perturbation)


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def sim_summary(scenario, planner: str, seed: int | None, plan_cost: float, sim: SimResult) -> dict[str, Any]:
    """The summary that ``costaware sim --json`` prints and recordings store."""
    rel = (sim.cost - plan_cost) / plan_cost if plan_cost else None
    out: dict[str, Any] = {
        "scenario": scenario.name,
        "planner": planner,
        "seed": seed,
        "mode": sim.mode,
        "reached_goal": sim.reached_goal,
        "collided": sim.collided,
        "J_plan": plan_cost,
        "J_sim": sim.cost,
        "J_rel_diff": rel,
        "max_position_error_m": sim.max_position_error_m,
        "rms_position_error_m": sim.rms_position_error_m,
        "final_position_error_m": sim.final_position_error_m,
        "max_heading_error_rad": sim.max_heading_error_rad,
        "max_cross_track_error_m": sim.max_cross_track_error_m,
        "min_clearance_m": _finite(sim.min_clearance_m),
        "min_wall_clearance_m": _finite(sim.min_wall_clearance_m),
        "saturation_fraction": sim.saturation_fraction,
        "sim_time_s": sim.sim_time_s,
        "plan_duration_s": sim.plan_duration_s,
        "wall_time_s": sim.wall_time_s,
        "real_time_factor": sim.real_time_factor,
        "control_rate_hz": sim.control_rate_hz,
    }
    if sim.collision is not None:
        c = sim.collision
        out["collision"] = {"time_s": c.time_s, "position_m": list(c.position_m), "geom": c.geom_name,
                            "robot_geom": c.robot_geom_name}
    return out
