"""Running cost, trajectory cost J, feasibility, goal, the world geometry and the metric D."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scenario_helpers import scenario_dict

from planner.methods.metric import DistanceMetric
from planner.model.dubins import DubinsCar, arc_poses
from planner.model.objective import Objective
from planner.model.scenario import load_scenario, parse_scenario
from planner.model.world import CircleObstacle, RectObstacle, Workspace, World


def test_cost_on_constant_map_is_alpha_plus_c_times_T(constant_map_dict):
    sc = parse_scenario(constant_map_dict)
    obj = sc.objective
    rng = np.random.default_rng(0)
    u = rng.uniform(-0.3, 0.3, (5, 40))
    ev = obj.evaluate(np.array(sc.start), u)
    np.testing.assert_allclose(ev.cost, (sc.alpha + 0.5) * 4.0, rtol=1e-12)
    m = obj.plan_metrics(np.array(sc.start), u[0])
    assert m.duration == pytest.approx(4.0)
    assert m.length == pytest.approx(8.0)
    assert m.mean_cost == pytest.approx(sc.alpha + 0.5)


def test_simpson_rule_matches_a_fine_quadrature():
    """J with 4 Simpson intervals per period is within 1e-4 (relative) of a 64-point trapezoid rule."""
    sc = load_scenario("paper-1")
    obj = sc.objective
    rng = np.random.default_rng(1)
    u = rng.uniform(-1.5, 1.5, (10, 100))
    ev = obj.evaluate(np.array(sc.start), u)
    f = np.linspace(0, 1, 65)
    x, y, _ = arc_poses(ev.states, u, sc.car.speed, sc.car.ts, f)
    c = obj.running_cost_xy(x, y)
    fine = np.trapezoid(c, dx=sc.car.ts / 64, axis=2).sum(axis=1)
    np.testing.assert_allclose(ev.cost, fine, rtol=1e-4)


def test_feasibility_catches_a_zone_clipped_between_control_periods():
    """A straight pass whose period-boundary states are outside the zone but whose arc dips into it."""
    world = World(Workspace(-10, 10, -10, 10), (CircleObstacle(0.0, 0.0, 0.5),), zone_radius=1.5)
    car = DubinsCar()
    sc = load_scenario("paper-1")
    obj = Objective(sc.costmap, world, car, goal=(9.0, 9.0), goal_radius=1.0)
    # pass at closest distance 1.999 m from the centre (zone edge at 2.0 m), symmetric about x = 0
    start = np.array([-0.1 - 2.0, -1.999, 0.0])
    u = np.zeros((1, 21))
    ev = obj.evaluate(start, u)
    states_free = world.is_free(ev.states[0, :, :2])
    assert states_free.all(), "test premise: every period-boundary state is outside the zone"
    assert not ev.feasible[0]
    assert ev.feasible_prefix()[0] == 10  # period 10 (from x = -0.1 to 0.1) is the one that clips


def test_feasibility_workspace_and_prefix():
    sc = load_scenario("paper-1")
    # the paper's workspace (no border margin): periods end at x = 44.2 ... 45.0 (on the border: inside)
    paper = Objective(sc.costmap, World(sc.workspace, border_margin=0.0), sc.car, sc.goal, sc.goal_radius)
    start = np.array([44.0, 0.0, 0.0])
    ev = paper.evaluate(start, np.zeros((1, 10)))
    assert not ev.feasible[0]
    assert ev.feasible_prefix()[0] == 5
    # the scenario's world keeps 0.25 m from the border (the arena's walls): x <= 44.75
    assert sc.world.border_margin == 0.25
    ev = sc.objective.evaluate(np.array([43.97, 0.0, 0.0]), np.zeros((1, 10)))
    assert ev.feasible_prefix()[0] == 3  # periods end at 44.17, 44.37, 44.57, then 44.77 is outside
    ev2 = sc.objective.evaluate(np.array([0.0, 0.0, 0.0]), np.zeros((1, 10)))
    assert ev2.feasible[0]
    free = sc.world.is_free_xy(np.array([-44.76, -44.75, 44.75, 0.0]), np.array([0.0, 0.0, 0.0, 44.8]))
    np.testing.assert_array_equal(free, [False, True, True, False])


def test_terminal_cost_and_goal_region():
    sc = load_scenario("paper-1")
    obj = sc.objective
    gx, gy = sc.goal
    p = np.array([[gx + 0.5, gy], [gx + 1.0, gy], [gx, gy - 2.0]])
    np.testing.assert_allclose(obj.terminal_cost(p), sc.beta * np.array([0.25, 1.0, 4.0]))
    np.testing.assert_array_equal(obj.in_goal(p), [True, False, False])
    assert obj.tau_terminal == pytest.approx(sc.beta * sc.goal_radius**2)


def test_signed_distance_circle_and_rotated_rectangle():
    world = World(
        Workspace(-10, 10, -10, 10), (CircleObstacle(5.0, 5.0, 1.0), RectObstacle(0.0, 0.0, 2.0, 1.0, math.pi / 2)), 1.0
    )
    pts = np.array([[5.0, 7.0], [5.0, 5.0], [0.0, 3.0], [1.5, 0.0], [0.0, 0.0], [3.0, 4.0]])
    d = world.signed_distance(pts)
    # rotated by 90 deg the rectangle spans |x| <= 1, |y| <= 2
    np.testing.assert_allclose(d[:5], [1.0, -1.0, 1.0, 0.5, -1.0], atol=1e-12)
    assert d[5] == pytest.approx(min(math.hypot(2, 1) - 1, math.hypot(2.0, 2.0)))


def test_is_free_grid_screen_equals_exact_check():
    sc = load_scenario("paper-2-obstacles")
    world = sc.world
    rng = np.random.default_rng(3)
    pts = rng.uniform(-46, 46, (200_000, 2))
    exact = world.inside_xy(pts[:, 0], pts[:, 1]) & (world.signed_distance(pts) > world.zone_radius)
    np.testing.assert_array_equal(world.is_free(pts), exact)


def test_phi_soft_obstacle_function():
    world = World(Workspace(-10, 10, -10, 10), (CircleObstacle(0.0, 0.0, 1.0),), zone_radius=2.0, nu=5.0)
    d = np.array([-0.5, 0.0, 0.5, 1.0, 1.5, 2.0, 2.5])
    phi = world.phi(np.column_stack([1.0 + d, np.zeros_like(d)]))
    assert phi[0] == 1.0 and phi[1] == 1.0 and phi[-1] == 0.0
    assert phi[3] == pytest.approx(0.5)  # logistic centred at r / 2
    assert np.all(np.diff(phi[1:-1]) < 0)  # decreasing away from the obstacle


def test_phi_weight_adds_cost():
    data = scenario_dict()
    data["objective"] = {"phi_weight": 2.0}
    sc = parse_scenario(data)
    p = np.array([[0.0, 3.0]])  # 1 m from the obstacle boundary, inside the 1.5 m zone
    base = sc.alpha + sc.costmap(p)
    assert sc.objective.running_cost(p)[0] == pytest.approx(base[0] + 2.0 * sc.world.phi(p)[0])


def test_sample_free_avoids_zones():
    sc = load_scenario("paper-3-obstacles")
    pts = sc.world.sample_free(np.random.default_rng(0), 5000)
    assert pts.shape == (5000, 2)
    assert np.all(sc.world.signed_distance(pts) > sc.world.zone_radius)


def test_distance_metric():
    metric = DistanceMetric(w_p=1.0, w_a=1.0, w_a_near=10.0, eps_b=9.0)
    nodes = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, math.pi], [1.0, 1.0, 3.0]])
    target = np.array([1.0, 0.0, -3.0])
    d = metric(nodes, target)
    # node 0: |dp|^2 = 1 < eps_b, so the near weight applies; |0 - (-3)| = 3 rad
    assert d[0] == pytest.approx(1.0 + 10.0 * 3.0)
    assert d[1] == pytest.approx(81.0 + 1.0 * (2 * math.pi - math.pi - 3.0))  # far: w_a = 1, |pi + 3| wrapped
    assert d[2] == pytest.approx(1.0 + 10.0 * (2 * math.pi - 6.0))
    no_heading = metric(nodes, np.array([1.0, 0.0, np.nan]))
    np.testing.assert_allclose(no_heading, [1.0, 81.0, 1.0])
