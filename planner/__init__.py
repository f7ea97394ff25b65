"""costaware's planner: cost maps, the Dubins car, the objective, the planners and the deadline protocol.

The Python API in two names (the rest of the package is importable module by module):

    from planner import load_scenario, plan
    scenario = load_scenario("field.toml")
    result = plan(scenario, "ce-rrt", runs=3, seed=0)

Names are loaded on first use, so ``import planner.dubins`` stays light.
"""

from __future__ import annotations

import importlib
from typing import Any

_API = {"load_scenario": "planner.scenario", "Scenario": "planner.scenario", "plan": "planner.api",
        "DEFAULT_PLANNER": "planner.defaults", "ProtocolResult": "planner.protocol",
        "PlanResult": "planner.planners.base", "planner_names": "planner.planners.base",
        "scenario_sets": "planner.scenario"}

__all__ = sorted(_API)


def __getattr__(name: str) -> Any:
    if name in _API:
        return getattr(importlib.import_module(_API[name]), name)
    raise AttributeError(f"module 'planner' has no attribute {name!r}")
