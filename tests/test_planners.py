"""Planner contract tests (every registered planner) and OMPL-style statistical tests on fixed seeds."""

from __future__ import annotations

import numpy as np
import pytest
from scenario_helpers import cut_down

from planner.model.scenario import load_scenario
from planner.planners import make_planner, planner_names
from planner.planners.base import broken_reason
from planner.planners.contract import result_checks

OURS = {"b-rrt", "ca-rrt", "cepp", "ce-rrt"}


def test_the_paper_planners_are_registered() -> None:
    assert OURS <= set(planner_names())


@pytest.fixture(scope="module")
def small():
    """paper-1-obstacles cut down to a 29 m trip next to an obstacle: quick for every planner."""
    return cut_down(
        "paper-1-obstacles",
        "small",
        {"x": -15.0, "y": -25.0, "radius": 1.0},
        {"x": -40.0, "y": -40.0, "theta": 0.785398},
    )


# a broken planner's refined twin adds nothing the broken planner's own run does not show (and it hangs)
CONTRACT = sorted(n for n in planner_names() if not (broken_reason(n) and n.endswith("-refined")))


@pytest.mark.parametrize("name", CONTRACT)
def test_contract(name: str, small) -> None:
    """The contract's checks of a result (planner.planners.contract, which check-planner runs too) on a
    29 m trip next to an obstacle, and two runs of one seed agree bit for bit."""
    planner = make_planner(name)
    r1 = planner.plan(small, np.random.default_rng(3))
    r2 = make_planner(name).plan(small, np.random.default_rng(3))
    failed = [c.line() for c in result_checks(name, small, r1) if not c.passed]
    assert not failed, failed
    # deterministic per seed, bit for bit (external peers under a wall-clock cap declare they are not)
    if getattr(planner, "bit_for_bit", True):
        assert np.array_equal(r1.controls, r2.controls)
        assert r1.cost == r2.cost and r1.success == r2.success
    if name in OURS:  # search-based planners of other modules may count other things
        for key in ("extensions", "rollouts"):
            assert key in r1.stats


@pytest.mark.parametrize("name", sorted(OURS))
def test_budget_expired_gives_unfinished(name: str, small) -> None:
    from planner.methods.budget import Budget

    r = make_planner(name).plan(small, np.random.default_rng(0), Budget(0.0))
    assert not r.success and r.stats["unfinished"] is True


def test_unknown_parameter_is_rejected() -> None:
    with pytest.raises(ValueError, match="tau_typo"):
        make_planner("ce-rrt", tau_typo=1.0)


def test_paper_defaults() -> None:
    p = make_planner("ce-rrt").params
    assert (p.n_samples, p.n_iterations, p.n_samples_goal, p.n_iterations_goal) == (50, 20, 100, 50)
    assert (p.eta_a, p.eta_b, p.max_extensions, p.n_controls) == (25, 10, 500, 99)
    from planner.planners.rrt import fixed_controls

    u = fixed_controls()
    assert len(u) == 99 and u[0] == pytest.approx(-np.pi / 2 + 0.01) and u[-1] == pytest.approx(np.pi / 2 - 0.01)


# ------------------------------------------------------------------------------------ statistical tests
# Success counts over many seeds, with margins measured to hold on any machine (another CPU's last bits give
# other trees: each machine draws, in effect, its own sample of runs). Measured on STAT_SCENARIO, single
# runs, seeds 0-19: ce-rrt 20, b-rrt 18, ca-rrt 9 of 20 (over the five paper scenarios with obstacles:
# 99, 98 and 74 of 100).
SEEDS = range(20)
STAT_SCENARIO = "paper-2-obstacles"


def _success_count(name: str, scenario) -> int:
    return sum(make_planner(name).plan(scenario, np.random.default_rng(s)).success for s in SEEDS)


@pytest.mark.slow
def test_success_rates_with_obstacles() -> None:
    """CE-RRT reaches the goal in at least 17 of 20 runs (P < 1e-4 at its measured rate), B-RRT in at
    least 10 (P < 1e-5), and CE-RRT more often than CA-RRT by at least 2 (the paper's Table IV; measured
    11, its spread under binomial sampling ~2.3)."""
    sc = load_scenario(STAT_SCENARIO)
    n = {name: _success_count(name, sc) for name in ("ce-rrt", "b-rrt", "ca-rrt")}
    print(f"\nsuccesses of 20 on {STAT_SCENARIO}: {n}")
    assert n["ce-rrt"] >= 17 and n["b-rrt"] >= 10
    assert n["ce-rrt"] - n["ca-rrt"] >= 2


def test_cepp_full_covariance_collapses_onto_a_subspace() -> None:
    """Why CEPP's default is the diagonal covariance: 10 elites in 16 dimensions give a full covariance of
    rank 9, so the sampling distribution loses 7 directions after its first update."""
    from planner.planners.cepp import GaussianCE

    elites = np.random.default_rng(0).uniform(0.1, 1.5, (10, 16))
    ranks = {}
    for diagonal in (False, True):
        ce = GaussianCE(8, 1.56, 0.1, 5.0, (0.5, 2.0), 0.7, diagonal=diagonal)
        ce.update(elites)
        ranks[diagonal] = int(np.sum(ce.eigenvalues() > 1e-4))
    assert ranks == {False: 9, True: 16}
