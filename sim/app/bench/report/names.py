"""How the report names and colours the planners: the paper's names in tables and legends, short names in
the ordering claims, one colour per planner in the figures."""

from __future__ import annotations

__all__ = ["COLORS", "PAPER_NAMES", "SHORT_NAMES", "planner_name"]


COLORS = {
    "b-rrt": "black",
    "ca-rrt": "red",
    "cepp": "green",
    "ce-rrt": "blue",
    "lattice-astar": "magenta",
    "ompl-rrtstar": "orange",
    "ompl-informedrrtstar": "purple",
    "ompl-bitstar": "brown",
}
PAPER_NAMES = {
    "b-rrt": "B-RRT",
    "ca-rrt": "CA-RRT",
    "cepp": "CEPP",
    "ce-rrt": "CE-RRT (proposed)",
    "lattice-astar": "reference (lattice A*)",
}
SHORT_NAMES = {"b-rrt": "B", "ca-rrt": "CA", "cepp": "CEPP", "ce-rrt": "CE"}


def planner_name(p: str) -> str:
    return PAPER_NAMES.get(p, p)
