"""The deadline protocol: reproducibility, deadline handling, run records, and the paper's cost ordering."""

from __future__ import annotations

import numpy as np
import pytest
from scenario_helpers import cut_down

from planner.model.result import PlanResult
from planner.model.scenario import load_scenario
from planner.planners import make_planner
from planner.protocol import run_generator, run_until


@pytest.fixture(scope="module")
def small():
    return cut_down("paper-1", "small-free", {"x": -25.0, "y": -25.0, "radius": 1.0})


class FakeClock:
    """A clock that advances only when told to, so deadline tests do not depend on machine speed."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class StubPlanner:
    """Takes ``step`` fake seconds per run and succeeds on even runs (cost from the generator)."""

    name = "stub"

    def __init__(self, clock: FakeClock, step: float) -> None:
        self.clock, self.step, self.calls = clock, step, 0

    def plan(self, scenario, rng, budget=None) -> PlanResult:
        value = float(rng.random())
        self.clock.t += self.step
        unfinished = budget is not None and budget.expired()
        ok = self.calls % 2 == 0 and not unfinished
        self.calls += 1
        return PlanResult(
            "stub",
            {},
            ok,
            np.zeros(1),
            np.zeros((2, 3)),
            value,
            value,
            0.2,
            0.1,
            True,
            stats={"unfinished": unfinished},
        )


def test_runs_reproducible_bit_for_bit(small) -> None:
    a = run_until("b-rrt", small, 7, runs=3)
    b = run_until("b-rrt", small, 7, runs=3)
    assert [r.seed for r in a.runs] == [(7, 0), (7, 1), (7, 2)]
    assert [(r.success, r.cost) for r in a.runs] == [(r.success, r.cost) for r in b.runs]
    assert a.best is not None and np.array_equal(a.best.controls, b.best.controls)
    assert a.totals["runs"] == 3 and a.totals["successes"] == sum(r.success for r in a.runs)


def test_run_k_same_under_either_budget(small) -> None:
    fixed = run_until("b-rrt", small, 11, runs=2)
    timed = run_until("b-rrt", small, 11, deadline_s=60.0, runs=2)
    assert [r.cost for r in fixed.runs] == [r.cost for r in timed.runs]
    g1, g2 = run_generator(11, 1), run_generator(11, 1)
    assert g1.random() == g2.random()


def test_deadline_stops_and_counts_unfinished(small) -> None:
    clock = FakeClock()
    planner = StubPlanner(clock, step=3.0)
    out = run_until(planner, small, 0, deadline_s=10.0, clock=clock)
    # runs start at 0, 3, 6, 9; the one started at 9 ends at 12 > 10: unfinished, not a success
    assert [r.start_s for r in out.runs] == [0.0, 3.0, 6.0, 9.0]
    assert out.runs[-1].unfinished and not out.runs[-1].success
    assert out.totals == {"runs": 4, "successes": 2, "unfinished": 1, "failures": 1}
    succ = [r for r in out.runs if r.success]
    assert out.best is not None and out.best.mean_cost == min(r.mean_cost for r in succ)
    # the best-so-far curve is non-increasing and timed at run ends
    vals = [c for _, c in out.best_so_far]
    assert vals == sorted(vals, reverse=True)
    assert all(t in [r.end_s for r in succ] for t, _ in out.best_so_far)
    assert np.isnan(out.best_at(1.0)) and out.best_at(100.0) == vals[-1]


def test_seed_from_generator_and_errors(small) -> None:
    clock = FakeClock()
    a = run_until(StubPlanner(clock, 1.0), small, np.random.default_rng(5), runs=2, clock=clock)
    b = run_until(StubPlanner(clock, 1.0), small, np.random.default_rng(5), runs=2, clock=clock)
    assert a.trial_seed == b.trial_seed and [r.cost for r in a.runs] == [r.cost for r in b.runs]
    with pytest.raises(ValueError):
        run_until("b-rrt", small, 0)


# ------------------------------------------------------------------------------------ the paper's ordering
# The paper's ordering of mean best costs (CE-RRT < CA-RRT < B-RRT, 20 trials at 2, 5 and 10 s deadlines)
# is a benchmark (`costaware bench paper`), not a test: it depends on how many runs a machine fits in a
# deadline, and the same seeds give other trees on other CPUs (last-bit differences in numpy's SIMD
# kernels, amplified by the tree search). A test asserts what holds anywhere: that one machine reproduces
# a trial bit for bit, and claims whose margin over many seeds was measured to dwarf the spread.
PAPER_PLANNERS = ["b-rrt", "ca-rrt", "cepp", "ce-rrt"]


@pytest.mark.slow
@pytest.mark.parametrize("name", PAPER_PLANNERS)
def test_paper_planner_trials_reproduce_bit_for_bit(name: str) -> None:
    sc = load_scenario("paper-2-obstacles")
    a = run_until(name, sc, 5, runs=2)
    b = run_until(name, sc, 5, runs=2)
    assert [(r.success, r.cost, r.mean_cost) for r in a.runs] == [(r.success, r.cost, r.mean_cost) for r in b.runs]
    if a.best is not None:
        assert np.array_equal(a.best.controls, b.best.controls)


# Measured on paper-2, single runs, seeds 0-19 (mean J +- std of the successful runs; successes): B-RRT
# 37.28 +- 2.87 (20), CA-RRT 30.31 +- 1.16 (20), CE-RRT 31.26 +- 2.82 (19: one run used its 500 extensions
# without reaching the goal). Over 12 seeds B-RRT's mean exceeds CE-RRT's by 5 standard errors and CA-RRT's
# by 8, so these hold on any machine; CE-RRT against CA-RRT does not (CA-RRT is the cheaper per run here,
# see the benchmark), so it is not asserted.
ORDER_SEEDS = range(12)


@pytest.mark.slow
def test_cost_aware_planners_beat_basic_rrt() -> None:
    sc = load_scenario("paper-2")
    means = {}
    for name in ("b-rrt", "ca-rrt", "ce-rrt"):
        results = [make_planner(name).plan(sc, np.random.default_rng(seed)) for seed in ORDER_SEEDS]
        ok = [r.cost for r in results if r.success]
        assert len(ok) >= 10, f"{name}: {len(ok)} of {len(results)} runs reached the goal on paper-2"
        means[name] = float(np.mean(ok))
    print(f"\npaper-2, mean J of single runs over seeds 0-11: {means}")
    assert means["ce-rrt"] < means["b-rrt"] and means["ca-rrt"] < means["b-rrt"]
