"""Execution, recording and the application around the planner, in three layers that import downwards only:

    sim.app        the command line and the experiments          -> sim.recording, sim.execution, planner
    sim.recording  Rerun recordings (.rrd), written and read       -> sim.execution, planner
    sim.execution  the MuJoCo arena, control and closed-loop runs  -> planner

The Python API (:mod:`sim.api`) in two names, loaded on first use so that ``import sim.execution`` stays
free of Rerun:

    from sim import record, simulate
    run = simulate(scenario, result)            # a PlanResult / ProtocolResult from planner.plan
    record("logs/run.rrd", scenario, plan=result, sim=run)
"""

from __future__ import annotations

import importlib
from typing import Any

_API = {
    "simulate": "sim.api",
    "record": "sim.api",
    "Perturbation": "sim.api",
    "Sensing": "sim.api",
    "SimResult": "sim.api",
    "validate": "sim.api",
    "ValidationResult": "sim.api",
}

__all__ = sorted(_API)


def __getattr__(name: str) -> Any:
    if name in _API:
        return getattr(importlib.import_module(_API[name]), name)
    raise AttributeError(f"module 'sim' has no attribute {name!r}")
