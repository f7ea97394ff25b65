"""The simulation half of the Python API: execute a plan on the MuJoCo robot and record it to Rerun.

from planner import load_scenario, plan
from sim import Sensing, record, simulate
scenario = load_scenario("field.toml")
result = plan(scenario, "ce-rrt", runs=3, seed=0)
run = simulate(scenario, result)                  # closed loop; mode="open" for feed-forward only
run = simulate(scenario, result, sensing=Sensing(mode="ideal"))  # the controller reads the true pose
run.max_position_error_m, run.rms_position_error_m, run.cost / run.plan_cost - 1
record("logs/field.rrd", scenario, plan=result, sim=run)
"""

from __future__ import annotations

import os
from pathlib import Path

from planner.api import resolve_scenario
from planner.model.result import PlanResult
from planner.model.scenario import Scenario
from planner.protocol import ProtocolResult
from planner.util.checks import check_int, check_path, check_type
from planner.util.files import check_output
from sim.execution.execute import Perturbation, SimResult
from sim.execution.sensing import Sensing
from sim.execution.simulate import sim_summary, simulate
from sim.recording.record import write_recording
from sim.validation.montecarlo import ValidationResult
from sim.validation.validate import validate

__all__ = ["Perturbation", "Sensing", "SimResult", "ValidationResult", "record", "simulate", "validate"]


def record(
    path: str | os.PathLike,
    scenario: Scenario | str | os.PathLike,
    plan: PlanResult | ProtocolResult | None = None,
    sim: SimResult | None = None,
    *,
    seed: int | None = None,
) -> Path:
    """Write one Rerun recording (.rrd) of a scenario, a plan (a PlanResult, or a ProtocolResult: its best
    run and the protocol's runs) and a simulated run; returns the path written. Any of plan and sim may be
    left out. ``path`` is checked before anything is written (a file name in an existing writable folder,
    :func:`planner.util.files.check_output`); the file appears whole or not at all."""
    check_path(path, "record: path")
    check_type(plan, "record: plan", (PlanResult, ProtocolResult), "a PlanResult or a ProtocolResult", none=True)
    check_type(sim, "record: sim", SimResult, "a SimResult (from simulate)", none=True)
    seed = check_int(seed, "record: seed", low=0, none=True)
    scenario = resolve_scenario(scenario, "record: scenario")
    check_output(path, "record: path")
    protocol = plan if isinstance(plan, ProtocolResult) else None
    best: PlanResult | None = plan.best if isinstance(plan, ProtocolResult) else plan
    summary = None
    if sim is not None:
        planner = best.planner if best is not None else "unknown"
        plan_cost = sim.plan_cost if sim.plan_cost is not None else (best.cost if best is not None else None)
        summary = sim_summary(
            scenario,
            planner,
            seed if seed is not None else (protocol.trial_seed if protocol is not None else None),
            plan_cost,
            sim,
        )
    return write_recording(
        path,
        scenario,
        plan=best,
        protocol=protocol,
        sim=sim,
        summary=summary,
        running_cost=scenario.objective.running_cost,
    )
