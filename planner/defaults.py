"""Defaults shared by the Python API (:mod:`planner.api`) and the command line, in a module light enough
for the command line to import before it parses its arguments."""

# The planner used when neither the caller nor the scenario names one: the one that measured best on our
# benchmark at the default 10 s budget (README, "The default planner").
DEFAULT_PLANNER = "lattice-astar-refined"
