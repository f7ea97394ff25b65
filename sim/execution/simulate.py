"""Glue between a scenario, a plan and the MuJoCo executor: run a plan and summarise the run.

The simulator receives a scenario and a plan and never plans.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from planner.api import resolve_scenario
from planner.model.result import PlanResult
from planner.model.scenario import Scenario
from planner.model.terrain import load_terrain
from planner.protocol import ProtocolResult
from planner.util.checks import ArgumentTypeError, check_choice, check_mapping, check_number
from sim.execution.execute import Perturbation, SimResult, execute
from sim.execution.robot import scenario_robot
from sim.execution.sensing import Sensing

__all__ = ["check_plan", "fields_of", "simulate", "sim_summary"]


def check_plan(plan: Any, name: str) -> PlanResult | ProtocolResult | np.ndarray:
    """``plan`` as :func:`simulate` and validation take it: a PlanResult, a ProtocolResult, or the controls
    (K,) in rad/s as a sequence of finite numbers (then as an array); else a one-line error naming ``name``."""
    if isinstance(plan, PlanResult | ProtocolResult):
        return plan
    what = "a PlanResult, a ProtocolResult or the controls (K,) in rad/s"
    if not isinstance(plan, np.ndarray | list | tuple):
        raise ArgumentTypeError(f"{name}: expected {what}, got {type(plan).__name__}")
    try:
        u = np.asarray(plan, dtype=float)
    except (TypeError, ValueError):
        raise ArgumentTypeError(f"{name}: expected {what}, got a sequence that is not numbers") from None
    if u.ndim != 1 or u.size == 0 or not np.isfinite(u).all():
        raise ValueError(f"{name}: expected a non-empty control sequence (K,) of finite rad/s, got shape {u.shape}")
    return u


def fields_of(value: Any, cls: type, name: str) -> Any:
    """``value`` as ``cls`` (Perturbation, Sensing): an instance, or a mapping of its fields; None passes.
    An unknown field or a bad value is a one-line error naming ``name`` and the field."""
    if value is None or isinstance(value, cls):
        return value
    values = check_mapping(value, name, none=False)
    known = [f.name for f in dataclasses.fields(cls)]
    unknown = next((k for k in values if k not in known), None)
    if unknown is not None:
        raise ValueError(f"{name}: unknown field {unknown!r} (known: {', '.join(known)})")
    try:
        return cls(**values)
    except ValueError as exc:
        raise ValueError(f"{name}.{exc}") from None


def simulate(
    scenario: Scenario | str | os.PathLike,
    plan: PlanResult | ProtocolResult | np.ndarray,
    mode: str = "closed",
    perturbation: Perturbation | Mapping[str, Any] | None = None,
    *,
    settle_s: float = 2.0,
    control_rate_hz: float = 100.0,
    sensing: Sensing | Mapping[str, Any] | None = None,
) -> SimResult:
    """Execute a plan from the scenario's start on the scenario's MuJoCo robot (its ``[robot] model``, else
    models/diffdrive.xml) and return the run, tick by tick.

    scenario: a Scenario, a built-in scenario name or a TOML path.
    plan: a :class:`~planner.planners.base.PlanResult`, a :class:`~planner.protocol.ProtocolResult` (its
        best run) or the controls themselves (rad/s at the scenario's t_s).
    mode: "closed" (Kanayama tracking, default) or "open" (feed-forward wheel speeds only).
    perturbation: a :class:`~sim.execution.execute.Perturbation` or a mapping of its fields.
    settle_s: simulated time allowed after the plan's end (s, >= 0); control_rate_hz: the controller's rate.
    sensing: what the controller knows of the pose; None -> ``Sensing()`` (EKF on encoders, gyro and RTK fixes,
        20 ms latency); ``Sensing(mode="ideal")`` reads the true pose; a mapping of Sensing's fields. The
        errors are always against the truth.

    Every argument is checked before the run: a TypeError or ValueError naming it, in one line.

    Cost is accumulated with the scenario's own running cost (alpha + C_map + w_Phi Phi) along the simulated
    chassis position: ``result.cost`` is J_sim and ``result.plan_cost`` the plan's own J (when the plan
    carries it), so ``result.cost / result.plan_cost - 1`` is the relative cost error; the tracking errors are
    ``result.position_error_m`` (per tick) and its ``max_`` / ``rms_`` summaries.
    """
    plan = check_plan(plan, "simulate: plan")
    mode = check_choice(mode, "simulate: mode", ("closed", "open"))
    perturbation = fields_of(perturbation, Perturbation, "simulate: perturbation")
    settle_s = check_number(settle_s, "simulate: settle_s", low=0.0, unit="s")
    control_rate_hz = check_number(control_rate_hz, "simulate: control_rate_hz", low=0.0, low_open=True, unit="Hz")
    sensing = fields_of(sensing, Sensing, "simulate: sensing")
    scenario = resolve_scenario(scenario, "simulate: scenario")
    robot = scenario_robot(scenario)  # the scenario's robot model, checked (a ScenarioError otherwise)
    if isinstance(plan, ProtocolResult):
        if plan.best is None:
            raise ValueError(
                f"simulate: plan: {plan.planner} found no successful run in {len(plan.runs)} runs: nothing to simulate"
            )
        plan = plan.best
    plan_cost = float(plan.cost) if isinstance(plan, PlanResult) else None
    controls = plan.controls if isinstance(plan, PlanResult) else plan
    if controls.ndim != 1 or controls.size == 0:
        raise ValueError(
            f"simulate: plan: expected a non-empty control sequence (K,) in rad/s, got shape {controls.shape}"
        )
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
        robot=robot,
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
