"""Exact batched Dubins rollouts (Sec. IV-B)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.model.dubins import PAPER_MAX_TURN_RATE, DubinsCar, wrap_angle

CAR = DubinsCar()


def test_straight_line():
    states = CAR.rollout(np.array([1.0, 2.0, 0.3]), np.zeros(50))[0]
    t = np.arange(51) * 0.1
    np.testing.assert_allclose(states[:, 0], 1.0 + 2.0 * t * math.cos(0.3), atol=1e-12)
    np.testing.assert_allclose(states[:, 1], 2.0 + 2.0 * t * math.sin(0.3), atol=1e-12)
    np.testing.assert_allclose(states[:, 2], 0.3)


@pytest.mark.parametrize("u", [PAPER_MAX_TURN_RATE, -0.7, 0.05])
def test_constant_turn_is_a_circle(u):
    k = 200
    states = CAR.rollout(np.zeros(3), np.full(k, u))[0]
    radius = 2.0 / abs(u)
    centre = np.array([0.0, 2.0 / u])  # left of the start heading for u > 0
    np.testing.assert_allclose(np.hypot(states[:, 0] - centre[0], states[:, 1] - centre[1]), radius, rtol=1e-12)
    np.testing.assert_allclose(states[:, 2], u * 0.1 * np.arange(k + 1), atol=1e-12)
    # closed form x(t) = R sin(u t), y(t) = (1 - cos(u t)) * 2 / u
    t = 0.1 * np.arange(k + 1)
    np.testing.assert_allclose(states[:, 0], 2.0 / u * np.sin(u * t), atol=1e-10)
    np.testing.assert_allclose(states[:, 1], 2.0 / u * (1 - np.cos(u * t)), atol=1e-10)


def test_batched_shapes_and_broadcast():
    rng = np.random.default_rng(0)
    u = rng.uniform(-1, 1, (7, 13))
    starts = rng.uniform(-5, 5, (7, 3))
    batch = CAR.rollout(starts, u)
    assert batch.shape == (7, 14, 3)
    for i in range(7):
        np.testing.assert_allclose(batch[i], CAR.rollout(starts[i], u[i])[0], atol=1e-12)
    assert CAR.rollout(np.zeros(3), u).shape == (7, 14, 3)
    assert CAR.rollout(np.zeros(3), np.zeros((3, 0))).shape == (3, 1, 3)


@pytest.mark.parametrize(
    "start, controls, match",
    [
        (np.zeros(4), np.zeros((2, 3)), "start"),
        (np.zeros((3, 3)), np.zeros((2, 3)), "start"),
        (np.zeros(3), np.zeros((2, 3, 4)), "controls"),
        (np.zeros(3), np.array([0.0, np.nan]), "finite"),
        (np.zeros(3), np.array([0.0, 1.6]), "exceeds"),
    ],
)
def test_rollout_validates(start, controls, match):
    with pytest.raises(ValueError, match=match):
        CAR.rollout(start, controls)


def test_bound_is_the_papers_range():
    assert CAR.max_turn_rate == pytest.approx(math.pi / 2 - 0.01)
    CAR.rollout(np.zeros(3), np.array([CAR.max_turn_rate, -CAR.max_turn_rate]))


def test_pose_at_matches_rollout_and_interpolates_exactly():
    rng = np.random.default_rng(1)
    u = rng.uniform(-1.5, 1.5, 30)
    start = np.array([0.5, -1.0, 2.0])
    states = CAR.rollout(start, u)[0]
    np.testing.assert_allclose(CAR.pose_at(start, u, 0.1 * np.arange(31)), states, atol=1e-12)
    # mid-period pose equals a rollout with a half-length period
    half = DubinsCar(ts=0.05).rollout(start, np.repeat(u, 2))[0]
    np.testing.assert_allclose(CAR.pose_at(start, u, 0.05 * np.arange(61)), half, atol=1e-12)
    beyond = CAR.pose_at(start, u, np.array([3.0 + 0.5]))
    end = states[-1]
    np.testing.assert_allclose(beyond[0], [end[0] + np.cos(end[2]), end[1] + np.sin(end[2]), end[2]], atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-PAPER_MAX_TURN_RATE, PAPER_MAX_TURN_RATE), min_size=2, max_size=40), st.integers(1, 38))
def test_rollout_composes(controls, cut):
    u = np.array(controls)
    cut = min(cut, len(u) - 1)
    full = CAR.rollout(np.zeros(3), u)[0]
    first = CAR.rollout(np.zeros(3), u[:cut])[0]
    second = CAR.rollout(first[-1], u[cut:])[0]
    np.testing.assert_allclose(np.vstack([first, second[1:]]), full, atol=1e-9)
    # constant speed: every chord is at most v t_s long
    steps = np.hypot(*np.diff(full[:, :2], axis=0).T)
    assert np.all(steps <= 0.2 + 1e-12)


def test_wrap_angle():
    np.testing.assert_allclose(
        wrap_angle(np.array([0.0, math.pi, -math.pi, 3 * math.pi / 2, 7.0])),
        [0.0, -math.pi, -math.pi, -math.pi / 2, 7.0 - 2 * math.pi],
    )
