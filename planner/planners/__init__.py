"""Planner implementations; importing this package registers every planner by name."""

from planner.planners import cepp, cerrt, geodesic, informed, lattice, ompl_peer, refined, rrt  # noqa: F401  (they register)
from planner.planners.base import Budget, PlanResult, Tree, make_planner, planner_names, register

__all__ = ["Budget", "PlanResult", "Tree", "make_planner", "planner_names", "register"]
