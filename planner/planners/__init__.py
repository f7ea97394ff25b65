"""The planners; importing this package registers every one of them by name.

from planner.planners import make_planner, planner_names
planner = make_planner("ce-rrt", tau=3.0)      # a ParamError (ValueError) names a bad name or value
result = planner.plan(scenario, np.random.default_rng(0), Budget(5.0))
"""

from typing import Any

from planner.methods.budget import Budget
from planner.model.result import PlanResult, Tree
from planner.planners import cepp, cerrt, geodesic, informed, lattice, refined, rrt  # noqa: F401  (they register)
from planner.planners.base import REGISTRY, build_planner, register
from planner.planners.ompl import peer  # noqa: F401  (registers the OMPL peers)

__all__ = ["Budget", "PlanResult", "Tree", "make_planner", "planner_names", "register"]


def planner_names() -> list[str]:
    """Every registered planner's name, in registration order."""
    return list(REGISTRY)


def make_planner(name: str, **overrides: Any):
    """Build the planner ``name`` with its default parameters overridden by ``overrides`` (see
    :func:`planner.planners.base.build_planner`)."""
    return build_planner(name, **overrides)
