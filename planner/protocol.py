"""The deadline protocol of Suh & Oh, Sec. IV-D: repeat independent runs of a planner until a deadline
(or for a fixed number of runs), keep the best successful one, and record every run.

Run k's generator is ``np.random.Generator(np.random.PCG64(np.random.SeedSequence([trial_seed, k])))``,
so run k is the same whatever the budget: a 2 s and a 10 s trial share their first runs, and with
``runs=`` (no deadline) the whole result is bit-for-bit reproducible. A run still going at the deadline
is stopped through its :class:`~planner.planners.base.Budget` and counted as unfinished, never as a
success. "Best" means the lowest J (``key="cost"``, the default: the integral cost every planner
minimises); pass ``key="mean_cost"`` to rank by the mean cost J / T of the paper's objective (8), as the
paper's sweep does for its tables (J / T has no minimiser over free durations: docs/design/j-and-jt.md).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from planner.methods.budget import Budget
from planner.methods.refine import RefineParams, refine_result
from planner.model.result import PlanResult
from planner.planners import make_planner
from planner.planners.base import budget_use

__all__ = ["ProtocolResult", "RunRecord", "run_generator", "run_until"]

REFINE_SAFETY_S = 0.05  # s kept free at the deadline when refining (one L-BFGS iteration is a few ms)


@dataclass(frozen=True)
class RunRecord:
    """One run: index k, seed (trial_seed, k), start and end (s since the trial began), outcome, J
    (cost x s), J / T, and whether it was stopped by the deadline."""

    index: int
    seed: tuple[int, int]
    start_s: float
    end_s: float
    success: bool
    cost: float
    mean_cost: float
    unfinished: bool


@dataclass
class ProtocolResult:
    """best: the best successful run's result (None if none succeeded); runs: every run in order;
    best_so_far: (time s, best key value) each time the best improved; totals: counts."""

    planner: str
    trial_seed: int
    key: str
    best: PlanResult | None
    best_index: int | None
    runs: list[RunRecord] = field(default_factory=list)
    best_so_far: list[tuple[float, float]] = field(default_factory=list)
    deadline_s: float | None = None
    elapsed_s: float = 0.0

    @property
    def totals(self) -> dict[str, int]:
        n_succ = sum(r.success for r in self.runs)
        n_unf = sum(r.unfinished for r in self.runs)
        return {
            "runs": len(self.runs),
            "successes": n_succ,
            "unfinished": n_unf,
            "failures": len(self.runs) - n_succ - n_unf,
        }

    def best_at(self, t: float) -> float:
        """The best key value found by time t (s), NaN before the first success."""
        vals = [c for s, c in self.best_so_far if s <= t]
        return vals[-1] if vals else float("nan")


def run_generator(trial_seed: int, k: int) -> np.random.Generator:
    """The generator of run k of a trial: depends only on (trial_seed, k)."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(trial_seed), int(k)])))


def run_until(
    planner,
    scenario,
    rng_or_seed: int | np.random.Generator,
    deadline_s: float | None = None,
    runs: int | None = None,
    *,
    key: str = "cost",
    clock: Callable[[], float] = time.perf_counter,
    refine: bool | RefineParams = False,
) -> ProtocolResult:
    """Repeat independent runs of ``planner`` (an instance or a registered name) on ``scenario`` until
    ``deadline_s`` (s of wall time) has passed or ``runs`` runs are done, whichever comes first. An anytime
    planner (``budget_use`` "anytime": one call improves its plan until its budget ends) given only a
    deadline runs once, with the whole deadline.

    ``rng_or_seed``: the trial seed (int), or a Generator from which one trial seed is drawn.
    ``refine``: False (default), True or a :class:`~planner.methods.refine.RefineParams`: refine every successful
    run's plan (:func:`planner.methods.refine.refine_result`) with the rest of the deadline (less 0.05 s) before
    recording it.
    """
    if deadline_s is None and runs is None:
        raise ValueError("run_until: give deadline_s (s), runs, or both")
    if key not in ("mean_cost", "cost"):
        raise ValueError(f"run_until: key must be 'mean_cost' or 'cost', got {key!r}")
    if isinstance(planner, str):
        planner = make_planner(planner)
    if isinstance(rng_or_seed, np.random.Generator):
        trial_seed = int(rng_or_seed.integers(0, 2**63 - 1))
    else:
        trial_seed = int(rng_or_seed)
    scenario.prepare()  # build (or load) the map and caches before the clock starts: a cold cache is not planning
    t0 = clock()
    out = ProtocolResult(
        planner=planner.name, trial_seed=trial_seed, key=key, best=None, best_index=None, deadline_s=deadline_s
    )
    best_val = np.inf
    anytime = budget_use(planner) == "anytime"
    k = 0
    while runs is None or k < runs:
        start = clock() - t0
        if deadline_s is not None and start >= deadline_s:
            break
        remaining = None if deadline_s is None else deadline_s - start
        result = planner.plan(scenario, run_generator(trial_seed, k), Budget(remaining, clock=clock))
        if refine is not False and result.success:
            left = None if deadline_s is None else deadline_s - (clock() - t0) - REFINE_SAFETY_S
            if left is None or left > 0:
                result = refine_result(
                    scenario, result, Budget(left, clock=clock), refine if isinstance(refine, RefineParams) else None
                )
        end = clock() - t0
        # a run that overran the deadline did not finish within it, whatever it returned
        overran = deadline_s is not None and end > deadline_s
        unfinished = bool(result.stats.get("unfinished", False)) or overran
        success = bool(result.success) and not overran
        out.runs.append(
            RunRecord(k, (trial_seed, k), start, end, success, float(result.cost), float(result.mean_cost), unfinished)
        )
        if success:
            val = float(getattr(result, key))
            if val < best_val:
                best_val = val
                out.best, out.best_index = result, k
                out.best_so_far.append((end, val))
        k += 1
        if runs is None and anytime:
            break  # an anytime run improved its plan until the deadline: another would start with nothing left
    out.elapsed_s = clock() - t0
    return out
