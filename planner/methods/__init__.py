"""Blocks several planners share, none a planner itself: the budget, anytime bookkeeping, cost-to-go
fields, the geodesic tracker, projected L-BFGS, whole-plan refinement, the cross-entropy extension, the
heuristic state metric and the open list of a best-first search. Built on :mod:`planner.model`; never
imports :mod:`planner.planners`.
"""
