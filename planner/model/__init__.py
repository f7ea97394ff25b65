"""The planning problem: the world and its obstacles, the Dubins car, the objective, the compiled kernel
that evaluates trajectories, the result every planner returns and the scenario that holds them together.

Knows cost maps (:mod:`planner.maps`) and nothing of planners.
"""
