"""costaware's planner: cost maps, the Dubins car, the objective, the planners and the deadline protocol.

The Python API in two names (the rest of the package is importable module by module):

    from planner import load_scenario, plan
    scenario = load_scenario("field.toml")
    result = plan(scenario, "ce-rrt", runs=3, seed=0)

Names are loaded on first use, so ``import planner.model.dubins`` stays light. The package's floors, each
importing only those below it:

    api, protocol, bounds, planfile, export   the facade, the deadline protocol, the lower bound, files
    planners/                                 the registered planners (ompl/ inside)
    methods/                                  blocks planners share: budget, fields, refinement, CE, ...
    model/                                    the problem: world, Dubins car, objective, kernel, scenario
    maps/                                     Gaussian-process cost maps
    util/                                     size limits, interruptible calls, atomic output
"""

from __future__ import annotations

import importlib
from typing import Any

# The planner used when neither the caller nor the scenario names one: a first plan in a fraction of a
# second, improved until the budget ends (docs/design/default-planner.md). Kept here, not behind the lazy
# names, so the command line can read it before it parses its arguments.
DEFAULT_PLANNER = "geodesic-refined"

_API = {
    "load_scenario": "planner.model.scenario",
    "Scenario": "planner.model.scenario",
    "plan": "planner.api",
    "ProtocolResult": "planner.protocol",
    "PlanResult": "planner.model.result",
    "planner_names": "planner.planners",
    "scenario_sets": "planner.model.scenario",
}

__all__ = sorted([*_API, "DEFAULT_PLANNER"])


def __getattr__(name: str) -> Any:
    if name in _API:
        return getattr(importlib.import_module(_API[name]), name)
    raise AttributeError(f"module 'planner' has no attribute {name!r}")
