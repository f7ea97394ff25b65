"""The wall-clock budget a planner consults: its only way to read the clock."""

from __future__ import annotations

import time
from collections.abc import Callable

__all__ = ["Budget", "BudgetLess"]


class Budget:
    """A wall-clock deadline (s) that a planner may consult; ``None`` means unlimited.

    The clock is injectable so tests can run planners deterministically without time limits.
    """

    def __init__(self, seconds: float | None = None, clock: Callable[[], float] = time.perf_counter) -> None:
        self.seconds = seconds
        self._clock = clock
        self.started = clock()

    def elapsed(self) -> float:
        return self._clock() - self.started

    def expired(self, ahead_s: float = 0.0) -> bool:
        """True when the deadline has passed, or would have after ``ahead_s`` (s) more: a step that takes
        that long may start only while this is False."""
        return self.seconds is not None and self.elapsed() + ahead_s >= self.seconds


class BudgetLess:
    """A view of a :class:`Budget` that expires ``margin_s`` (s) early, so that work
    stopped at it (plus one last iteration) still ends within the budget."""

    def __init__(self, budget: Budget, margin_s: float) -> None:
        self.budget = budget
        self.margin_s = float(margin_s)

    @property
    def seconds(self) -> float | None:
        return None if self.budget.seconds is None else self.budget.seconds - self.margin_s

    def elapsed(self) -> float:
        return self.budget.elapsed()

    def expired(self, ahead_s: float = 0.0) -> bool:
        """True when the budget less the margin is over, or would be after ``ahead_s`` (s) more."""
        return self.budget.expired(ahead_s=ahead_s + self.margin_s)
