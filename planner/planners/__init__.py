"""The planners; importing this package registers every built-in one by name. Plug-in planners of other
distributions (``costaware.planners`` entry points, :mod:`planner.planners.plugins`) are loaded when first
asked for by name, or all of them when the planners are listed.

from planner.planners import make_planner, planner_names
planner = make_planner("ce-rrt", tau=3.0)      # a ParamError (ValueError) names a bad name or value
result = planner.plan(scenario, np.random.default_rng(0), Budget(5.0))
"""

from typing import Any

from planner.methods.budget import Budget
from planner.model.result import PlanResult, Tree

# the planner modules register their planners as they are imported
from planner.planners import cepp, cerrt, geodesic, informed, lattice, plugins, refined, rrt  # noqa: F401
from planner.planners.base import REGISTRY, build_planner, planner_problem, register
from planner.planners.ompl import peer  # noqa: F401  (registers the OMPL peers)
from planner.util.checks import check_bool

plugins.BUILTIN = frozenset(REGISTRY)

__all__ = ["Budget", "PlanResult", "Tree", "make_planner", "planner_names", "planner_problem", "register"]


def planner_names(available: bool = True) -> list[str]:
    """The registered planners' names, the built-in ones in registration order, then the plug-ins': those
    installed here (``available``; the OMPL peers need the ``peers`` extra), or every known one.
    :func:`planner_problem` says why a name cannot be used. Loads every plug-in; one that cannot be used is
    left out, with a :class:`~planner.planners.plugins.PluginWarning` (once per process)."""
    available = check_bool(available, "planner_names: available")
    broken = plugins.load_all()
    return [n for n in REGISTRY if n not in broken and (not available or planner_problem(n, quick=True) is None)]


def make_planner(name: str, **overrides: Any):
    """Build the planner ``name`` with its default parameters overridden by ``overrides`` (see
    :func:`planner.planners.base.build_planner`)."""
    return build_planner(name, **overrides)
