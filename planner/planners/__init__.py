"""The planners; importing this package registers every one of them by name.

from planner.planners import make_planner, planner_names
planner = make_planner("ce-rrt", tau=3.0)      # a ParamError (ValueError) names a bad name or value
result = planner.plan(scenario, np.random.default_rng(0), Budget(5.0))
"""

from typing import Any

from planner.methods.budget import Budget
from planner.model.result import PlanResult, Tree
from planner.planners import cepp, cerrt, geodesic, informed, lattice, refined, rrt  # noqa: F401  (they register)
from planner.planners.base import REGISTRY, build_planner, planner_problem, register
from planner.planners.ompl import peer  # noqa: F401  (registers the OMPL peers)
from planner.util.checks import check_bool

__all__ = ["Budget", "PlanResult", "Tree", "make_planner", "planner_names", "planner_problem", "register"]


def planner_names(available: bool = True) -> list[str]:
    """The registered planners' names, in registration order: those installed here (``available``; the OMPL
    peers need the ``peers`` extra), or every known one. :func:`planner_problem` says why a name cannot be
    used."""
    available = check_bool(available, "planner_names: available")
    return [name for name in REGISTRY if not available or planner_problem(name, quick=True) is None]


def make_planner(name: str, **overrides: Any):
    """Build the planner ``name`` with its default parameters overridden by ``overrides`` (see
    :func:`planner.planners.base.build_planner`)."""
    return build_planner(name, **overrides)
