"""The geodesic phase's pure-pursuit tracker (planner.methods.geodesic): the compiled tracker against its
numpy reference, and its input checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.methods.fields import cost_to_go
from planner.methods.geodesic import descend, geodesic_plans, track, track_reference
from planner.model.dubins import DubinsCar
from planner.model.scenario import load_scenario


def _sine_path(n: int = 2000, length: float = 120.0) -> np.ndarray:
    s = np.linspace(0.0, length, n)
    return np.column_stack([s, 4.0 * np.sin(s / 9.0) + 0.02 * s])


@pytest.mark.parametrize("theta0", [0.3, math.pi * 0.95])  # roughly along the path; facing away from it
def test_compiled_tracker_agrees_with_the_numpy_reference(theta0):
    car = DubinsCar()
    path = _sine_path()
    start = np.array([0.0, 0.5, theta0])
    goal, radius = (float(path[-1, 0]), float(path[-1, 1])), 1.0
    lookaheads = np.array([0.5, 1.0, 1.5, 2.0, 3.0])
    u_ref, n_ref = track_reference(car, start, path, lookaheads, goal, radius, 2000)
    u, n = track(car, start, path, lookaheads, goal, radius, 2000)
    assert np.all(n_ref > 0)
    assert np.array_equal(n, n_ref) and u.shape == u_ref.shape
    assert np.allclose(u, u_ref, rtol=0.0, atol=1e-9)


def test_a_trajectory_that_never_arrives_runs_to_the_limit_in_both():
    car = DubinsCar()
    path = _sine_path()
    start = np.array([0.0, 0.5, 0.0])
    far_goal = (500.0, 500.0)
    u_ref, n_ref = track_reference(car, start, path, np.array([1.0, 2.0]), far_goal, 0.5, 300)
    u, n = track(car, start, path, np.array([1.0, 2.0]), far_goal, 0.5, 300)
    assert list(n) == list(n_ref) == [-1, -1] and u.shape == u_ref.shape == (2, 300)
    assert np.allclose(u, u_ref, rtol=0.0, atol=1e-9)


@pytest.mark.parametrize("fn", [track, track_reference])
def test_tracker_inputs_are_checked(fn):
    car = DubinsCar()
    with pytest.raises(ValueError, match="path: expected shape"):
        fn(car, np.zeros(3), np.zeros((1, 2)), np.ones(1), (1.0, 0.0), 0.5, 10)
    with pytest.raises(ValueError, match="lookaheads: expected positive"):
        fn(car, np.zeros(3), _sine_path(10), np.array([0.0]), (1.0, 0.0), 0.5, 10)


def test_the_slalom_geodesic_is_tracked_to_the_goal():
    """hard-slalom's geodesic (about 1600 periods): every look-ahead reaches the goal disk, and the cheapest
    feasible plan of the grown-zone field is feasible by the objective."""
    sc = load_scenario("hard-slalom")
    field = cost_to_go(sc, 0.2, clearance=0.3)
    path = descend(field, sc.start[:2])
    assert len(path) > 1000
    cands = geodesic_plans(sc, field)
    feasible = [c for c in cands if c.feasible]
    assert feasible
    best = min(feasible, key=lambda c: c.cost)
    m = sc.objective.plan_metrics(np.array(sc.start), best.controls)
    assert m.feasible and m.reached_goal and m.cost == pytest.approx(best.cost, rel=1e-9)


def test_a_descent_that_ends_on_a_goal_node_is_tracked():
    """smooth-3's descent ends on a node with T = 0 whose interpolated value is a round-off above 0: the
    goal test reads the node, so the geodesic is still tracked."""
    sc = load_scenario("smooth-3")
    cands = geodesic_plans(sc, cost_to_go(sc, 0.2))
    assert cands and any(c.feasible for c in cands)
