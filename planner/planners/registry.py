"""The registry's data, which both the planner interface (:mod:`planner.planners.base`) and the plug-in
loader (:mod:`planner.planners.plugins`) read: the registered planners and the known budget uses."""

from __future__ import annotations

__all__ = ["BUDGET_USES", "REGISTRY"]

# How a planner uses its budget, which decides how a benchmark may run it honestly at several budgets:
# "stops": the budget only stops a run, and a stopped run is never a success; under the deadline protocol
#     run k is the same at any budget, so one trial at the longest budget gives every shorter one
#     (ProtocolResult.best_at);
# "anytime": one run improves its plan until the budget and reports its best-so-far curve in
#     stats["anytime"] ([t_s, J] pairs, t_s the smallest budget with which the run would have returned a plan
#     of cost J); the plan at time t does not depend on the total budget, so one run at the longest budget
#     gives every shorter one;
# "schedules": the run plans its work with the budget (e.g. refinement with the rest of it): one run per
#     budget. The default for a planner that declares nothing.
BUDGET_USES = ("stops", "anytime", "schedules")

# Planner name -> (planner class, parameter class), filled by :func:`register` as planner modules are
# imported (the built-in ones by :mod:`planner.planners`, a plug-in's by :mod:`planner.planners.plugins`).
REGISTRY: dict[str, tuple[type, type]] = {}
