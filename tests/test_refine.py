"""Whole-plan refinement (planner.methods.refine): exact gradients, never worse or infeasible, plans that track."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scenario_helpers import cut_down, scenario_dict

from planner.maps.costmap import CostMap
from planner.methods.refine import (
    PenalisedObjective,
    RefineParams,
    refine_controls,
    resample_to_grid,
    signed_distance_and_gradient,
)
from planner.model.dubins import DubinsCar
from planner.model.objective import Objective
from planner.model.scenario import load_scenario, parse_scenario
from planner.model.world import CircleObstacle, RectObstacle, Workspace, World
from planner.planners import Budget, make_planner
from planner.protocol import run_until


def _toy(
    grid: np.ndarray,
    obstacles=(),
    half: float = 10.0,
    start=(-8.0, -2.0, 0.3),
    goal=(6.0, 3.0),
    goal_radius: float = 1.0,
) -> SimpleNamespace:
    """A scenario-like object (what refinement reads) on a bilinear grid map, built in memory."""
    ws = Workspace(-half, half, -half, half)
    world = World(ws, tuple(obstacles))
    car = DubinsCar()
    obj = Objective(CostMap(grid, ws.extent), world, car, goal, goal_radius)
    return SimpleNamespace(
        objective=obj,
        world=world,
        car=car,
        workspace=ws,
        start=start,
        goal=goal,
        goal_radius=goal_radius,
        has_obstacles=bool(obstacles),
        name="toy",
    )


def _fd_check(fun: PenalisedObjective, u: np.ndarray, scale: float, rng: np.random.Generator) -> None:
    _, gu, gs = fun.value_and_grad(u, scale)
    theta = fun.theta0 + np.cumsum(u * scale * fun.car.ts)
    _, gth, gts = fun.value_and_grad_headings(theta, scale, bound_weight=10.0, bound=0.3)
    for _ in range(3):
        d = rng.standard_normal(len(u))
        d /= np.linalg.norm(d)
        eps = 1e-6
        fd = (fun.value_and_grad(u + eps * d, scale)[0] - fun.value_and_grad(u - eps * d, scale)[0]) / (2 * eps)
        assert gu @ d == pytest.approx(fd, rel=1e-4, abs=1e-6)

        def fh(th: np.ndarray, s: float) -> float:
            return fun.value_and_grad_headings(th, s, bound_weight=10.0, bound=0.3)[0]

        fd = (fh(theta + eps * d, scale) - fh(theta - eps * d, scale)) / (2 * eps)
        assert gth @ d == pytest.approx(fd, rel=1e-4, abs=1e-6)
    eps = 1e-7
    fd = (fun.value_and_grad(u, scale + eps)[0] - fun.value_and_grad(u, scale - eps)[0]) / (2 * eps)
    assert gs == pytest.approx(fd, rel=1e-4, abs=1e-6)
    fd = (
        fun.value_and_grad_headings(theta, scale + eps, 10.0, 0.3)[0]
        - fun.value_and_grad_headings(theta, scale - eps, 10.0, 0.3)[0]
    ) / (2 * eps)
    assert gts == pytest.approx(fd, rel=1e-4, abs=1e-6)


def test_value_is_the_objectives_j():
    rng = np.random.default_rng(0)
    sc = _toy(rng.uniform(0, 1, (41, 41)))
    u = rng.uniform(-1.0, 1.0, 50)
    value, _, _ = PenalisedObjective(sc, zone_weight=0.0, goal_weight=0.0).value_and_grad(u, 1.0)
    assert value == pytest.approx(sc.objective.plan_metrics(np.array(sc.start), u).cost, rel=1e-12)


def test_gradient_matches_finite_differences_bilinear_map():
    rng = np.random.default_rng(1)
    # a circle and a rotated rectangle close to the path so the zone penalty is active; the path leaves the
    # workspace at its end, so the border and goal penalties are active too
    obstacles = (CircleObstacle(-2.0, 0.8, 1.0), RectObstacle(2.0, -3.0, 1.0, 0.5, 0.4))
    sc = _toy(rng.uniform(0, 1, (81, 81)), obstacles, goal=(9.5, 9.5))
    u = rng.uniform(-1.0, 1.0, 60)
    fun = PenalisedObjective(sc, "grid", zone_weight=50.0, goal_weight=20.0)
    ev = sc.objective.evaluate(np.array(sc.start), u[None, :])
    assert not ev.feasible[0]  # penalties are exercised
    for scale in (1.0, 0.9):
        _fd_check(fun, u, scale, rng)


def test_gradient_matches_finite_differences_gp_mean_map():
    sc = parse_scenario(scenario_dict(), "test")
    assert sc.costmap.model is not None
    rng = np.random.default_rng(2)
    u = rng.uniform(-0.6, 0.6, 60)
    fun = PenalisedObjective(sc, "exact", zone_weight=50.0, goal_weight=20.0)
    _fd_check(fun, u, 1.1, rng)
    # the exact surface's value is the GP mean: within the grid's interpolation error of the grid's J
    j_grid = PenalisedObjective(sc, "grid", 0.0, 0.0).value_and_grad(u)[0]
    j_exact = PenalisedObjective(sc, "exact", 0.0, 0.0).value_and_grad(u)[0]
    assert j_exact == pytest.approx(j_grid, rel=1e-3)


def test_signed_distance_matches_world():
    world = World(Workspace(-10, 10, -10, 10), (CircleObstacle(1.0, 2.0, 1.5), RectObstacle(-3, -2, 2, 1, 0.7)))
    pts = np.random.default_rng(3).uniform(-10, 10, (2, 500))
    d, gx, gy = signed_distance_and_gradient(world, pts[0], pts[1])
    assert np.allclose(d, world.signed_distance_xy(pts[0], pts[1]), atol=1e-12)
    assert np.allclose(np.hypot(gx, gy), 1.0)


def test_resample_keeps_headings_on_the_grid():
    u = np.random.default_rng(4).uniform(-1.5, 1.5, 37)
    g = resample_to_grid(u, 0.8, 0.1)
    assert len(g) == math.ceil(37 * 0.8)
    assert np.max(np.abs(g)) <= np.max(np.abs(u)) + 1e-12
    t = 0.1 * np.arange(len(g) + 1)
    theta_old = np.interp(t, 0.08 * np.arange(38), np.concatenate([[0.0], np.cumsum(u * 0.08)]))
    assert np.allclose(np.concatenate([[0.0], np.cumsum(g * 0.1)]), theta_old)


# ---------------------------------------------------------------------------------------------- property
@st.composite
def _problems(draw):
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    k = draw(st.integers(15, 45))
    # smooth random controls (a few constant pieces), a random start heading
    pieces = rng.uniform(-1.5, 1.5, 1 + k // 8)
    u = np.clip(np.repeat(pieces, 8)[:k], -DubinsCar().max_turn_rate, DubinsCar().max_turn_rate)
    start = (-4.0, 0.0, float(rng.uniform(-0.5, 0.5)))
    car = DubinsCar()
    states = car.rollout(np.array(start), u)[0]
    end = states[-1, :2]
    goal_radius = float(rng.uniform(0.4, 1.0))
    off = rng.uniform(0, 0.9 * goal_radius) * np.array([math.cos(rng.uniform(0, 6.3)), math.sin(rng.uniform(0, 6.3))])
    goal = (float(end[0] + off[0]), float(end[1] + off[1]))
    obstacles = []
    if draw(st.booleans()):  # an obstacle whose zone passes close to the path's middle
        mid = states[k // 2]
        normal = np.array([-math.sin(mid[2]), math.cos(mid[2])]) * rng.choice([-1.0, 1.0])
        r = float(rng.uniform(0.3, 1.0))
        gap = float(rng.uniform(0.02, 0.6))
        c = mid[:2] + normal * (1.5 + r + gap)
        obstacles.append(CircleObstacle(float(c[0]), float(c[1]), r))
    grid = rng.uniform(0.0, 1.0, (31, 31))
    return _toy(grid, obstacles, half=15.0, start=start, goal=goal, goal_radius=goal_radius), u


@settings(max_examples=25, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(_problems())
def test_refinement_never_returns_an_infeasible_or_costlier_plan(problem):
    sc, u = problem
    start = np.array(sc.start)
    m0 = sc.objective.plan_metrics(start, u)
    out = refine_controls(sc, u, params=RefineParams(iterations=30, polish_iterations=20))
    m = sc.objective.plan_metrics(start, out.controls)
    if not (m0.feasible and m0.reached_goal):
        assert not out.improved and np.array_equal(out.controls, u)
        return
    assert m.feasible and m.reached_goal
    assert m.cost <= m0.cost and out.cost == pytest.approx(m.cost, rel=1e-12)
    assert np.all(np.abs(out.controls) <= sc.car.max_turn_rate)
    if out.improved:
        assert m.cost < m0.cost
        # cut at the first state inside the goal disk
        ev = sc.objective.evaluate(start, out.controls[None, :])
        assert not np.any(ev.goal_distance[0, 1:-1] < sc.goal_radius)


def test_refinement_respects_its_budget():
    sc = load_scenario("paper-2-obstacles")
    plan = make_planner("lattice-astar", heading_bins=32, cell_size=0.3).plan(sc, np.random.default_rng(0))
    assert plan.success
    out = refine_controls(sc, plan.controls, Budget(0.3), RefineParams(iterations=10_000))
    assert out.stats["refine_time_s"] < 0.3 + 0.25
    assert out.stats["refine_status"] == "budget expired"
    m = sc.objective.plan_metrics(np.array(sc.start), out.controls)
    assert m.feasible and m.reached_goal and m.cost <= plan.cost


# ---------------------------------------------------------------------------------------------- planners
@pytest.fixture(scope="module")
def small():
    """paper-1-obstacles cut down to a 29 m trip next to an obstacle (as in test_planners)."""
    return cut_down(
        "paper-1-obstacles",
        "small",
        {"x": -15.0, "y": -25.0, "radius": 1.0},
        {"x": -40.0, "y": -40.0, "theta": 0.785398},
    )


def test_refined_planners_improve_their_inner_plan(small):
    for name, inner in (("ce-rrt-refined", "ce-rrt"), ("lattice-astar-refined", "lattice-astar")):
        kw = {"heading_bins": 32, "cell_size": 0.3} if inner == "lattice-astar" else {}
        r0 = make_planner(inner, **kw).plan(small, np.random.default_rng(5))
        r1 = make_planner(name, **kw, **({"fine_pass": False} if inner == "lattice-astar" else {})).plan(
            small, np.random.default_rng(5)
        )
        assert r1.planner == name and r1.success and r1.feasible
        assert r1.cost <= r0.cost
        assert r1.stats["unrefined_cost"] == pytest.approx(r0.cost, rel=1e-12)
        assert r1.params["refine_iterations"] == RefineParams().iterations
    # with the fine pass (default) the lattice planner is never worse than its coarse pass alone
    r2 = make_planner("lattice-astar-refined").plan(small, np.random.default_rng(5))
    r3 = make_planner("lattice-astar-refined", fine_pass=False).plan(small, np.random.default_rng(5))
    assert r2.success and r2.cost <= r3.cost


def test_protocol_refine_option(small):
    plain = run_until("ce-rrt", small, 7, runs=2)
    refined = run_until("ce-rrt", small, 7, runs=2, refine=True)
    assert [r.success for r in refined.runs] == [r.success for r in plain.runs]
    assert refined.best is not None and refined.best.cost <= plain.best.cost
    assert refined.best.stats["unrefined_cost"] >= refined.best.cost
    for a, b in zip(plain.runs, refined.runs, strict=True):
        if a.success:
            assert b.cost <= a.cost


def test_refined_plan_tracks_on_mujoco():
    from sim.execution.simulate import simulate

    sc = load_scenario("paper-1-obstacles")
    proto = run_until(make_planner("ce-rrt-refined"), sc, 0, runs=1)
    plan = proto.best
    assert plan is not None and plan.stats["refined"]
    res = simulate(sc, plan.controls)
    rel = abs(res.cost - plan.cost) / plan.cost
    assert res.reached_goal and not res.collided, res.summary()
    assert res.max_position_error_m <= 0.05
    assert res.rms_position_error_m <= 0.02
    assert rel <= 0.02


def test_refine_fields_mirror_refine_params():
    """The refined planners' ``refine_`` fields are RefineParams' fields, same types and defaults, in order."""
    import dataclasses

    from planner.methods.refine import RefineFields, RefineParams

    mirror = [(f"refine_{f.name}", f.type, f.default) for f in dataclasses.fields(RefineParams)]
    assert [(f.name, f.type, f.default) for f in dataclasses.fields(RefineFields)] == mirror
    assert RefineFields(refine_iterations=7).refinement() == RefineParams(iterations=7)


def test_lbfgs_reports_every_accepted_iterate():
    from planner.methods.lbfgs import lbfgs

    seen: list[tuple[int, float]] = []

    def fg(x):
        return float(np.sum((x - 3.0) ** 2)), 2.0 * (x - 3.0)

    x, f, it, _ = lbfgs(
        fg,
        np.zeros(4),
        np.full(4, -np.inf),
        np.full(4, np.inf),
        50,
        on_iteration=lambda x, k: seen.append((k, fg(x)[0])),
    )
    assert [k for k, _ in seen] == list(range(1, it + 1))
    assert seen[-1][1] == f and all(b <= a for (_, a), (_, b) in zip(seen, seen[1:], strict=False))


def test_checkpoints_offer_a_stages_progress_and_leave_its_iterates_alone(small):
    """Checkpoints add candidates inside the stages; the stages' own iterates are those without them."""
    plan = make_planner("lattice-astar", heading_bins=32, cell_size=0.3).plan(small, np.random.default_rng(0))
    assert plan.success
    start = np.array(small.start)
    runs = {}
    for every in (0, 5):
        offered: list[float] = []
        params = RefineParams(iterations=40, polish_iterations=30, checkpoint_iterations=every)
        out = refine_controls(small, plan.controls, params=params, on_improve=lambda u, c, o=offered: o.append(c))
        runs[every] = (out, offered)
        for c in offered:
            assert c < plan.cost
        assert offered == sorted(offered, reverse=True) and len(set(offered)) == len(offered)
        m = small.objective.plan_metrics(start, out.controls)
        assert m.feasible and m.reached_goal and out.cost == pytest.approx(m.cost, rel=1e-12)
    (plain, plain_offers), (checked, checked_offers) = runs[0], runs[5]
    stages = [(s["block"], s["iterations"], s["scale"]) for s in plain.stats["refine_stages"]]
    assert stages == [(s["block"], s["iterations"], s["scale"]) for s in checked.stats["refine_stages"]]
    assert (
        len(checked_offers) > len(plain_offers)
        and checked.stats["refine_candidates"] > plain.stats["refine_candidates"]
    )
    assert checked.cost <= plain.cost
