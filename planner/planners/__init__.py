"""Planner implementations; importing this package registers every planner by name."""

from planner.planners.base import Budget, PlanResult, Tree, make_planner, planner_names, register

__all__ = ["Budget", "PlanResult", "Tree", "make_planner", "planner_names", "register"]

# Each planner module registers itself on import. Add new modules here.
for _module in ("rrt", "cepp", "cerrt", "lattice"):
    try:
        __import__(f"planner.planners.{_module}")
    except ModuleNotFoundError as _exc:  # a module not written yet
        if _exc.name != f"planner.planners.{_module}":
            raise
