"""Imported by the OMPL peers' forkserver: loads the compiled edge tests (:mod:`planner.planners.ompl.edges`)
from numba's cache (compiling them the first time on a machine), so that no child pays it in its budget."""

from planner.planners.ompl.edges import warm_up

warm_up()
