"""``import costaware``: the Python API of the costaware distribution in one namespace.

The code lives in two packages, :mod:`planner` (cost maps, the Dubins car, planners, the deadline
protocol) and :mod:`sim` (MuJoCo execution, Rerun recordings, the command line); this module only
re-exports their API, so either spelling works:

    import costaware as ca
    scenario = ca.load_scenario("field.toml")
    result = ca.plan(scenario, "ce-rrt", runs=3, seed=0)
    run = ca.simulate(scenario, result)
    ca.record("logs/field.rrd", scenario, plan=result, sim=run)

``costaware.__version__`` is the installed distribution's version; ``python -m costaware`` is the command.
"""

from __future__ import annotations

import importlib
from typing import Any

_API = {
    "load_scenario": "planner",
    "plan": "planner",
    "planner_names": "planner",
    "scenario_sets": "planner",
    "DEFAULT_PLANNER": "planner",
    "Scenario": "planner",
    "PlanResult": "planner",
    "ProtocolResult": "planner",
    "simulate": "sim",
    "record": "sim",
    "Perturbation": "sim",
    "Sensing": "sim",
    "SimResult": "sim",
    "validate": "sim",
    "ValidationResult": "sim",
}

__all__ = sorted(_API)


def __getattr__(name: str) -> Any:
    if name == "__version__":  # the installed distribution's (importlib.metadata), read on first use
        from planner.util.distribution import version

        return version()
    if name in _API:
        return getattr(importlib.import_module(_API[name]), name)
    raise AttributeError(f"module 'costaware' has no attribute {name!r}")


def __dir__() -> list[str]:
    return __all__
