"""The anytime planners (``budget_use = "anytime"``): the contract of :mod:`planner.methods.anytime` (one long run's
curve is what every shorter budget returns), their curves, their plans, and the route signature they use.

The contract is checked under a deterministic clock (every reading advances it by 1 ms), so that the
timing depends only on what the planner does: then it must hold exactly, on any machine. Which plans the
runs find depends on the CPU's last bits, so nothing here asserts a particular cost or route of a planner.
"""

from __future__ import annotations

import numpy as np
import pytest
from scenario_helpers import scenario_dict

from planner.methods.budget import Budget
from planner.model.routes import route_signature
from planner.model.scenario import load_scenario, parse_scenario
from planner.planners import make_planner, planner_names
from planner.planners.base import budget_use

# The OMPL peers are anytime too, but OMPL stamps their curves with its own wall clock, which no injected
# clock reaches: they are checked in tests/test_ompl_peers.py.
ANYTIME = sorted(n for n in planner_names() if not n.startswith("ompl-") and budget_use(make_planner(n)) == "anytime")
ANYTIME_OURS = ("ce-rrt-informed", "geodesic-refined")


class StepClock:
    """Advances ``step`` seconds at every reading: timing that depends only on what the planner does."""

    def __init__(self, step: float = 1e-3) -> None:
        self.step = step
        self.t = 0.0

    def __call__(self) -> float:
        self.t += self.step
        return self.t


@pytest.fixture(scope="module")
def tiny():
    """A 20 m square, one circular obstacle between start and goal (quick for every planner)."""
    sc = parse_scenario(scenario_dict(name="tiny"), "tiny")
    _ = sc.objective  # the cost map, built once
    return sc


@pytest.fixture(scope="module")
def long_runs(tiny):
    """One run of each anytime planner with a budget (under the step clock) that no phase reaches."""
    return {
        name: make_planner(name).plan(tiny, np.random.default_rng(0), Budget(1e6, clock=StepClock()))
        for name in ANYTIME
    }


def test_the_new_planners_are_registered_as_anytime():
    assert set(ANYTIME_OURS) <= set(ANYTIME)


def _plan_at(result, b: float):
    """The curve's plan at budget b (s): the last one stamped below b; None before the first."""
    got = [i for i, (t, _) in enumerate(result.stats["anytime"]) if t < b]
    return None if not got else result.extras["anytime_controls"][got[-1]]


@pytest.mark.parametrize("name", ANYTIME)
def test_a_shorter_budget_returns_the_long_runs_curve(name, tiny, long_runs):
    """The plan of a run with budget b is the long run's curve plan at b: just before and just after each of
    the first stamps (where a wrong stamp shows), and between the last two."""
    long = long_runs[name]
    stamps = [t for t, _ in long.stats["anytime"]]
    assert long.success and len(stamps) >= 2, long.stats.get("anytime")
    budgets = [t + d for t in stamps[:3] for d in (-1e-6, 1e-6)] + [0.5 * (stamps[-2] + stamps[-1])]
    for b in budgets:
        budget = Budget(b, clock=StepClock())
        r = make_planner(name).plan(tiny, np.random.default_rng(0), budget)
        want = _plan_at(long, b)
        if want is None:
            assert not r.success and r.stats["unfinished"], (name, b)
        else:
            assert r.success and np.array_equal(r.controls, want), (name, b, r.cost, stamps)
        assert budget.elapsed() < b, (name, b)  # returned within its budget


@pytest.mark.parametrize("name", ANYTIME)
def test_curve_is_decreasing_and_stamped_within_the_budget(name, tiny, long_runs):
    for result, limit in (
        (long_runs[name], 1e6),
        (make_planner(name).plan(tiny, np.random.default_rng(1), Budget(0.8, clock=StepClock())), 0.8),
    ):
        curve = np.array(result.stats["anytime"], dtype=float).reshape(-1, 2)
        plans = result.extras["anytime_controls"]
        assert len(plans) == len(curve)
        assert np.all(np.diff(curve[:, 1]) < 0), "J strictly decreasing"
        assert np.all(np.diff(curve[:, 0]) >= 0), "stamps in order"
        assert np.all((curve[:, 0] > 0) & (curve[:, 0] < limit))
        for (_, cost), u in zip(curve, plans, strict=True):  # every entry is a feasible plan of that J
            m = tiny.objective.plan_metrics(np.array(tiny.start), u)
            assert m.feasible and m.reached_goal and m.cost == pytest.approx(cost, rel=1e-12)
        if len(curve):  # the run returns its last entry
            assert result.success and result.cost == pytest.approx(curve[-1, 1], rel=1e-12)
            assert np.array_equal(result.controls, plans[-1])


@pytest.mark.parametrize("name", ANYTIME_OURS)
def test_zero_budget_starts_nothing(name, tiny):
    r = make_planner(name).plan(tiny, np.random.default_rng(0), Budget(0.0))
    assert not r.success and r.stats["unfinished"] is True and len(r.controls) == 0


@pytest.mark.parametrize(("name", "budget_s"), [("geodesic-refined", 3.0), ("ce-rrt-informed", 5.0)])
def test_feasible_plan_on_an_obstacle_scenario_within_a_modest_budget(name, budget_s):
    """paper-2-obstacles (seven obstacles, two of them rectangles) with a real clock: a feasible plan that
    reaches the goal, not below the fast-marching bound of its own field."""
    sc = load_scenario("paper-2-obstacles")
    _ = sc.objective
    planner = make_planner(name)
    r = planner.plan(sc, np.random.default_rng(0), Budget(budget_s))
    assert r.success and r.feasible
    m = sc.objective.plan_metrics(np.array(sc.start), r.controls)
    assert m.feasible and m.reached_goal and r.cost == pytest.approx(m.cost, rel=1e-12)
    from planner.methods.fields import cost_to_go

    field = cost_to_go(sc, 0.2)  # heading-free and 0.2 m: up to ~1.2 % above the converged bound near zones
    bound = float(field.at_xy(np.array(sc.start[0]), np.array(sc.start[1])))
    assert r.cost >= 0.97 * bound


@pytest.mark.parametrize("name", ANYTIME_OURS)
def test_without_a_budget_two_runs_agree_bit_for_bit(name, tiny):
    r1 = make_planner(name).plan(tiny, np.random.default_rng(5))
    r2 = make_planner(name).plan(tiny, np.random.default_rng(5))
    assert r1.success and r1.feasible
    assert np.array_equal(r1.controls, r2.controls) and r1.cost == r2.cost
    assert [c[1] for c in r1.stats["anytime"]] == [c[1] for c in r2.stats["anytime"]]
    assert not r1.stats["stopped_by_budget"]


# ------------------------------------------------------------------------------------------ routes
def _polyline(*points) -> np.ndarray:
    pts = np.array(points, dtype=float)
    out = [np.linspace(a, b, 50, endpoint=False) for a, b in zip(pts[:-1], pts[1:], strict=True)]
    xy = np.vstack([*out, pts[-1:]])
    return np.column_stack([xy, np.zeros(len(xy))])  # (x, y, theta): the heading is not used


def test_route_signature_tells_left_from_right(tiny):
    """The obstacle at the origin, start (-8, -8), goal (8, 8): passing above-left and below-right are two
    routes; two different paths on one side are one."""
    left = route_signature(tiny, _polyline((-8, -8), (-4, 4), (8, 8)))
    left2 = route_signature(tiny, _polyline((-8, -8), (-7, 0), (-2, 6), (8, 8)))
    right = route_signature(tiny, _polyline((-8, -8), (4, -4), (8, 8)))
    assert len(left) == len(tiny.world.obstacles) == 1
    assert left == left2
    assert left != right
    assert abs(left[0] - right[0]) == 1  # one side and the other differ by one turn around the obstacle
    # a loop around the obstacle is yet another route
    loop = route_signature(tiny, _polyline((-8, -8), (4, -4), (4, 4), (-4, 4), (-4, -4), (4, -4), (8, 8)))
    assert loop not in (left, right)


def test_route_signature_of_the_planners_plans(tiny, long_runs):
    """Each curve plan has a signature with one entry per obstacle, and the signature depends only on the
    path (the same plan twice gives the same route)."""
    for name in ANYTIME_OURS:
        r = long_runs[name]
        sig = route_signature(tiny, r.states)
        assert len(sig) == 1 and sig == route_signature(tiny, r.states.copy())


@pytest.mark.parametrize("name", ANYTIME_OURS)
def test_the_protocol_gives_an_anytime_planner_one_run_with_the_whole_deadline(name, tiny):
    """A deadline alone: one run that improves until the deadline (a second would start with nothing left);
    an explicit number of runs is still honoured."""
    from planner.protocol import run_until

    out = run_until(name, tiny, 0, deadline_s=50.0, clock=StepClock())
    assert len(out.runs) == 1 and out.best_index == 0 and out.best.success
    assert len(run_until(name, tiny, 0, runs=2).runs) == 2
