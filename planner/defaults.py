"""Defaults shared by the Python API (:mod:`planner.api`) and the command line, in a module light enough
for the command line to import before it parses its arguments."""

# The planner used when neither the caller nor the scenario names one: a first plan in about 0.2 s, and
# at 1 s and at the default 10 s budget the best J / lower bound we measured (README, "The default planner").
DEFAULT_PLANNER = "geodesic-refined"
