"""Anytime planning within one call: the budget as an anytime planner sees it, and its best-so-far curve.

An anytime planner (``budget_use = "anytime"``, :data:`planner.planners.base.BUDGET_USES`) keeps
improving its plan until its budget ends and reports every improvement in ``stats["anytime"]`` as
``[t_s, J]`` pairs, t_s being the smallest budget with which the same run would have returned a plan of
cost J (and ``extras["anytime_controls"]`` the plans themselves). The benchmark reads one long run at every
shorter budget, so the claim must hold exactly, not only on average. It does when

1. the run's work never depends on the budget's length, only on whether the budget is over: every step
   starts after a test ``expired(ahead_s)`` ("would the budget be over after ``ahead_s`` more seconds?")
   and a run whose test says yes stops at once and returns its best plan (it never switches to other
   work); ``ahead_s`` is the caller's estimate of its next step (twice the last evaluation in the
   refinement, 1.5 times the last batch in the lattice search, a field's expected time); and
2. every improvement is stamped with the smallest budget that passes every test made before it and
   leaves time to return it: the largest of (elapsed + ahead_s + reserve) over those tests and of
   (elapsed + reserve) when it is found, where the reserve (s) is what returning the plan takes after the
   last test (scoring it, building the result). Taking an improvement is a test too (elapsed + reserve):
   a run with a shorter budget stops before it, or finds it and does not take it.

:class:`AnytimeBudget` does both: it wraps the run's :class:`~planner.planners.base.Budget`, answers the
tests and keeps the stamp; :class:`Incumbent` records the
improvements with it. A test (tests/test_anytime_planners.py) runs each anytime planner under a
deterministic clock (every reading advances it) and checks that the plan of a run with budget t is the
curve's plan at t of a longer run (docs/design/anytime-curves.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["AnytimeBudget", "Incumbent"]


class AnytimeBudget:
    """A :class:`~planner.planners.base.Budget` seen by an anytime planner (module docstring).

    ``reserve_s``: time (s) kept at the end to return the plan (:meth:`reserve` raises it, never lowers
    it). ``reached_s``: the smallest budget (s) with which a run would have got to where this one is now
    (every test so far passed); improvements are stamped with it. Budget-like: ``seconds``, ``elapsed``,
    ``expired(ahead_s)``, so it can be handed to the refinement and the lattice search.
    """

    def __init__(self, budget, reserve_s: float = 0.05) -> None:
        self.budget = budget
        self.reserve_s = float(reserve_s)
        self.reached_s = 0.0
        self.stopped = False

    @property
    def seconds(self) -> float | None:
        return self.budget.seconds

    def elapsed(self) -> float:
        return self.budget.elapsed()

    def reserve(self, seconds: float) -> None:
        """Keep at least ``seconds`` (s) at the end (e.g. twice the time scoring the incumbent took)."""
        self.reserve_s = max(self.reserve_s, float(seconds))

    def expired(self, ahead_s: float = 0.0) -> bool:
        """True when a step of ``ahead_s`` (s) and the reserve would not end within the budget; from then on
        always True."""
        if self.stopped:
            return True
        now = self.budget.elapsed()
        need = now + float(ahead_s) + self.reserve_s
        if self.budget.seconds is not None and need >= self.budget.seconds:
            self.stopped = True
            return True
        self.reached_s = max(self.reached_s, need)
        return False


@dataclass
class Incumbent:
    """The best plan so far of an anytime run and its curve: ``curve`` [[t_s, J], ...] (J strictly
    decreasing, t_s the :class:`AnytimeBudget`'s stamp), ``plans`` the controls (K,) rad/s of each entry,
    ``labels`` where each came from (e.g. "geodesic", "refined")."""

    budget: AnytimeBudget
    cost: float = math.inf
    controls: np.ndarray | None = None
    curve: list[list[float]] = field(default_factory=list)
    plans: list[np.ndarray] = field(default_factory=list)
    labels: list[str] = field(default_factory=list)

    def offer(self, controls: np.ndarray, cost: float, label: str) -> bool:
        """Take ``controls`` (feasible, ending in the goal disk, of cost J = ``cost``) if cheaper than the
        incumbent; returns whether it was taken. Taking it is itself a test (item 2 of the module
        docstring): a plan found when the reserve no longer fits in the budget is not taken (it could not be
        returned in time) and the run stops, so that a run with a budget below the plan's stamp never
        returns it."""
        if not cost < self.cost:
            return False
        clock = self.budget
        if clock.expired():
            return False
        self.cost = float(cost)
        self.controls = np.asarray(controls, dtype=float).copy()
        self.curve.append([clock.reached_s, self.cost])
        self.plans.append(self.controls)
        self.labels.append(label)
        return True
