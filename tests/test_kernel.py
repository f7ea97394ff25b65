"""The compiled trajectory kernel (planner.model.kernel) against its numpy reference (Objective.evaluate & co.)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scenario_helpers import scenario_dict

from planner.methods import ce, openlist
from planner.model import kernel
from planner.model.scenario import load_scenario, parse_scenario

TOL = 1e-9


def _reference_goal_state(ev, goal_radius: float) -> np.ndarray:
    inside = ev.goal_distance[:, 1:] < goal_radius
    return np.where(inside.any(axis=1), inside.argmax(axis=1) + 1, -1)


def _assert_agree(obj, starts: np.ndarray, u: np.ndarray) -> tuple:
    ref = obj.evaluate(starts, u)
    kb = kernel.evaluate(obj, starts, u)
    np.testing.assert_allclose(kb.states, ref.states, rtol=0, atol=TOL)
    np.testing.assert_allclose(kb.step_cost, ref.step_cost, rtol=0, atol=TOL)
    np.testing.assert_array_equal(kb.step_free, ref.step_free)
    np.testing.assert_array_equal(kb.start_free, ref.start_free)
    np.testing.assert_array_equal(kb.n_free, ref.feasible_prefix())
    np.testing.assert_array_equal(kb.goal_state, _reference_goal_state(ref, obj.goal_radius))
    np.testing.assert_allclose(kb.cost, ref.cost, rtol=0, atol=TOL * u.shape[1])
    np.testing.assert_array_equal(kb.evaluated, u.shape[1])
    return ref, kb


def _grazes(world, margin: float, ts: float = 0.1, speed: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """Straight rows passing every obstacle at signed distance zone_radius + margin at the end of their
    10th period (a node): circles at their closest point, rectangles along their long sides."""
    starts = []
    zone = world.zone_radius
    back = 10 * speed * ts
    for ob in world.obstacles:
        if hasattr(ob, "radius"):
            for a in np.linspace(0, 2 * np.pi, 8, endpoint=False):
                n = np.array([math.cos(a), math.sin(a)])
                p = np.array([ob.cx, ob.cy]) + (ob.radius + zone + margin) * n
                d = np.array([-n[1], n[0]])  # tangent
                starts.append([*(p - back * d), math.atan2(d[1], d[0])])
        else:
            c, s = math.cos(ob.angle), math.sin(ob.angle)
            ex, ey = np.array([c, s]), np.array([-s, c])  # the rectangle's axes
            for side in (1.0, -1.0):
                p = np.array([ob.cx, ob.cy]) + side * (ob.half_y + zone + margin) * ey
                starts.append([*(p - back * ex), math.atan2(ex[1], ex[0])])
    return np.array(starts), np.zeros((len(starts), 20))


@pytest.fixture(scope="module")
def obstacles_scenario():
    return load_scenario("paper-2-obstacles")  # circles and rotated rectangles


def test_random_batch_agrees_with_reference(obstacles_scenario) -> None:
    """Random starts and controls (per-period and piecewise constant), plus rows that are known to graze
    zones, leave the workspace and enter the goal disk: every output agrees with the reference."""
    sc = obstacles_scenario
    obj = sc.objective
    rng = np.random.default_rng(0)
    n, k = 300, 120
    u_max = sc.car.max_turn_rate
    starts = np.column_stack([rng.uniform(-45, 45, n), rng.uniform(-45, 45, n), rng.uniform(-4, 4, n)])
    u = rng.uniform(-u_max, u_max, (n, k))
    u[::2] = np.repeat(rng.uniform(-u_max, u_max, (n // 2, 4)), k // 4, axis=1)  # piecewise constant rows
    # rows towards the goal from 5 m away, rows out through the border
    gx, gy = sc.goal
    a = rng.uniform(0, 2 * np.pi, 20)
    to_goal = np.column_stack([gx + 5 * np.cos(a), gy + 5 * np.sin(a), a + np.pi])
    out = np.column_stack([np.full(10, 44.0), rng.uniform(-40, 40, 10), np.zeros(10)])
    g_in, g_out = _grazes(sc.world, -1e-7), _grazes(sc.world, 1e-7)
    all_starts = np.vstack([starts, to_goal, out, g_in[0], g_out[0]])
    all_u = np.vstack([u, np.zeros((30, k)), np.zeros((len(g_in[0]) + len(g_out[0]), k))])
    ref, kb = _assert_agree(obj, all_starts, all_u)
    # the batch exercises what it claims to
    assert (kb.goal_state > 0).sum() >= 20
    border = ~sc.world.inside_xy(ref.states[..., 0], ref.states[..., 1])
    assert border[n + 20 : n + 30].any(axis=1).all()
    graze = slice(n + 30, n + 30 + len(g_in[0]))
    assert not kb.step_free[graze, 9].any()  # the 10th period ends 1e-7 m inside a zone
    assert kb.step_free[n + 30 + len(g_in[0]) :, 9].all()  # and 1e-7 m outside
    assert (kb.n_free < k).sum() > n // 3  # many rows hit a zone or the border


def test_zone_graze_decisions_are_exact(obstacles_scenario) -> None:
    sc = obstacles_scenario
    for margin, free in ((1e-7, True), (-1e-7, False)):
        starts, u = _grazes(sc.world, margin)
        ev = sc.objective.evaluate(starts, u)
        kb = kernel.evaluate(sc.objective, starts, u)
        np.testing.assert_array_equal(kb.step_free[:, 9], ev.step_free[:, 9])
        assert np.all(kb.step_free[:, 9] == free)


def test_border_node_is_inside_and_exit_is_reported() -> None:
    from planner.model.objective import Objective
    from planner.model.world import World

    sc = load_scenario("paper-1")
    # the paper's workspace: period ends at x = 44.2, ..., 45.0 (on the border: inside), then outside
    paper = Objective(sc.costmap, World(sc.workspace, border_margin=0.0), sc.car, sc.goal, sc.goal_radius)
    kb = kernel.evaluate(paper, np.array([44.0, 0.0, 0.0]), np.zeros((1, 10)))
    assert kb.n_free[0] == 5 and kb.bad_node[0] == 5 * paper.substeps + 1
    assert paper.evaluate(np.array([44.0, 0.0, 0.0]), np.zeros((1, 10))).feasible_prefix()[0] == 5
    # the scenario's 0.25 m border margin: x <= 44.75; nodes every 0.05 m from 43.97
    kb = kernel.evaluate(sc.objective, np.array([43.97, 0.0, 0.0]), np.zeros((1, 10)))
    assert kb.n_free[0] == 3 and kb.bad_node[0] == 3 * sc.objective.substeps + 4


def test_phi_weight_and_no_obstacles_agree() -> None:
    data = scenario_dict()
    data["objective"] = {"phi_weight": 2.0}
    rng = np.random.default_rng(1)
    for sc in (parse_scenario(data), load_scenario("paper-1")):
        n = 60
        starts = np.column_stack([rng.uniform(-10, 10, n), rng.uniform(-10, 10, n), rng.uniform(-3, 3, n)])
        _assert_agree(sc.objective, starts, rng.uniform(-1.5, 1.5, (n, 40)))


def test_stop_modes_and_lengths(obstacles_scenario) -> None:
    obj = obstacles_scenario.objective
    rng = np.random.default_rng(2)
    n, k = 200, 80
    starts = np.column_stack([rng.uniform(-45, 45, n), rng.uniform(-45, 45, n), rng.uniform(-4, 4, n)])
    u = rng.uniform(-1.5, 1.5, (n, k))
    full = kernel.evaluate(obj, starts, u)
    stop = kernel.evaluate(obj, starts, u, stop_at_infeasible=True)
    np.testing.assert_array_equal(stop.n_free, full.n_free)
    np.testing.assert_array_equal(stop.bad_node, full.bad_node)
    ok = stop.start_free
    np.testing.assert_array_equal(stop.evaluated[ok], full.n_free[ok])
    for i in range(n):  # the evaluated prefix is the full evaluation's, NaN beyond
        e = stop.evaluated[i]
        np.testing.assert_array_equal(stop.states[i, : e + 1], full.states[i, : e + 1])
        assert np.isnan(stop.step_cost[i, e:]).all()
    np.testing.assert_allclose(stop.cost, full.prefix_cost(stop.evaluated), atol=TOL)
    summary = kernel.evaluate(obj, starts, u, stop_at_infeasible=True, keep_states=False)
    assert summary.states is None
    np.testing.assert_array_equal(summary.end, stop.states[np.arange(n), stop.evaluated])
    np.testing.assert_array_equal(summary.cost, stop.cost)
    # goal: rows from 2.9 m before the goal centre, heading at it (1.9 m in 0.95 s)
    gx, gy = obstacles_scenario.goal
    a = rng.uniform(0, 2 * np.pi, 10)
    g0 = np.column_stack([gx + 2.9 * np.cos(a), gy + 2.9 * np.sin(a), a + np.pi])
    g = kernel.evaluate(obj, g0, np.zeros((10, 30)), stop_at_goal=True)
    assert np.all(g.goal_state == g.evaluated) and np.all(g.goal_state == 10)
    # lengths: only the first lengths[i] periods
    lens = rng.integers(0, k + 1, n)
    part = kernel.evaluate(obj, starts, u, lens)
    for i in range(n):
        ref = obj.evaluate(starts[i], u[i : i + 1, : lens[i]])
        np.testing.assert_allclose(part.step_cost[i, : lens[i]], ref.step_cost[0], atol=TOL)
        assert part.n_free[i] == ref.feasible_prefix()[0]


@pytest.mark.parametrize(
    "start, controls, lengths, match",
    [
        (np.zeros(4), np.zeros((2, 3)), None, r"start: expected shape \(3,\) or \(2, 3\)"),
        (np.zeros((3, 3)), np.zeros((2, 3)), None, "start"),
        (np.zeros(3), np.zeros((2, 3, 4)), None, r"controls: expected shape \(N, K\)"),
        (np.zeros(3), np.array([0.0, np.nan]), None, "finite"),
        (np.zeros(3), np.array([0.0, 1.6]), None, "exceeds"),
        (np.array([0.0, np.inf, 0.0]), np.zeros(3), None, "start: expected finite"),
        (np.zeros(3), np.zeros((2, 3)), np.array([1, 2, 3]), r"lengths: expected \(2,\)"),
        (np.zeros(3), np.zeros((2, 3)), np.array([1, 4]), r"lengths: expected values in \[0, 3\]"),
        (np.zeros(3), np.zeros((2, 3)), np.array([1.0, 2.0]), "integers"),
    ],
)
def test_shapes_validated_up_front(start, controls, lengths, match) -> None:
    obj = load_scenario("paper-1").objective
    with pytest.raises(ValueError, match=match):
        kernel.evaluate(obj, start, controls, lengths)


def _reference_segment_controls(x: np.ndarray, m: int, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """The segment rule in numpy: period k gets the control of the segment containing (k + 1/2) t_s."""
    ends = np.cumsum(x[:, m:], axis=1)
    k = np.maximum(1, np.rint(ends[:, -1] / ts).astype(np.intp))
    t = (np.arange(int(k.max())) + 0.5) * ts
    seg = np.minimum((t[None, :, None] >= ends[:, None, :]).sum(axis=2), m - 1)
    return np.take_along_axis(x[:, :m], seg, axis=1), k


def test_segments_agree_with_reference(obstacles_scenario) -> None:
    obj = obstacles_scenario.objective
    rng = np.random.default_rng(3)
    m, n = 3, 200
    x = np.column_stack([rng.uniform(-1.5, 1.5, (n, m)), rng.uniform(0.1, 4.0, (n, m))])
    x[:5, m:] = 0.05  # sums below one period: K = 1
    u_ref, k_ref = _reference_segment_controls(x, m, 0.1)
    u, k = ce.segment_controls(x, m, 0.1)
    np.testing.assert_array_equal(k, k_ref)
    for i in range(n):
        np.testing.assert_array_equal(u[i, : k[i]], u_ref[i, : k[i]])
    start = np.array([-20.0, 10.0, 0.3])
    target = np.array([-15.0, 12.0])
    b = ce.evaluate_segments(obj, start, x, m, target)
    ev = obj.evaluate(start, u_ref)
    prefix = ev.feasible_prefix()
    for i in range(n):
        kept = min(prefix[i], k[i])
        inside = np.flatnonzero(ev.goal_distance[i, 1 : kept + 1] < obj.goal_radius)
        length = int(inside[0]) + 1 if len(inside) else kept
        assert b.length[i] == length and b.reached[i] == bool(len(inside))
        assert b.collided[i] == (prefix[i] < k[i] and not len(inside))
        assert b.cost[i] == pytest.approx(ev.step_cost[i, :length].sum(), abs=TOL)
        np.testing.assert_allclose(b.end[i], ev.states[i, length], atol=TOL)
        assert b.end_dist[i] == pytest.approx(np.hypot(*(ev.states[i, length, :2] - target)), abs=TOL)
    assert b.collided.any() and (~b.collided).any()


def test_ce_update_and_sample_match_numpy() -> None:
    rng = np.random.default_rng(4)
    x = rng.standard_normal((30, 6))
    rows = np.array([3, 7, 1, 20, 9, 11, 0, 5, 17, 29])
    mu0, cov0 = rng.standard_normal(6), np.eye(6) * 0.5
    for diagonal in (False, True):
        mu, cov = mu0.copy(), cov0.copy()
        ce.ce_update(x, rows, mu, cov, True, 0.7, 1e-6, diagonal)
        e = x[rows]
        c = np.cov(e.T)
        if diagonal:
            c = np.diag(np.diag(c))
        np.testing.assert_allclose(mu, 0.7 * e.mean(axis=0) + 0.3 * mu0, atol=1e-12)
        np.testing.assert_allclose(cov, 0.7 * c + 0.3 * cov0 + 1e-6 * np.eye(6), atol=1e-12)
    z = rng.standard_normal((50, 6))
    lo, hi = np.full(6, -1.0), np.full(6, 1.0)
    out = np.empty((50, 6))
    ce.ce_sample(mu, cov, z, lo, hi, out, np.empty((6, 6)))
    np.testing.assert_allclose(out, np.clip(mu + z @ np.linalg.cholesky(cov).T, lo, hi), atol=1e-12)
    seg = rng.uniform(-1.5, 1.5, (20, 6))
    seg[:, 3:] = rng.uniform(0.5, 4.0, (20, 3))
    lim = seg.copy()
    ce.limit_turns(lim, 3, np.pi)
    turns = (np.abs(lim[:, :3]) * lim[:, 3:]).sum(axis=1)
    before = (np.abs(seg[:, :3]) * seg[:, 3:]).sum(axis=1)
    np.testing.assert_allclose(turns, np.minimum(before, np.pi), rtol=1e-12)
    np.testing.assert_array_equal(np.sign(lim[:, :3]), np.sign(seg[:, :3]))
    np.testing.assert_array_equal(lim[:, 3:], seg[:, 3:])


def test_ce_extension_deterministic(obstacles_scenario) -> None:
    obj = obstacles_scenario.objective
    lo = np.array([-1.5] * 3 + [0.1] * 3)
    hi = np.array([1.5] * 3 + [3.3] * 3)
    args = (obj, np.array([-40.0, 40.0, -0.78]), np.array([-33.0, 33.0]), lo, hi, (0.8, 2.5), 3, 20, 25, 10, 0.7, 0.05)
    a = ce.ce_extension(*args, np.random.default_rng(5), 50)
    b = ce.ce_extension(*args, np.random.default_rng(5), 50)
    for p, q in zip(a, b, strict=True):
        np.testing.assert_array_equal(p, q)
    xs, length, reached, elites, best, iters = a
    assert xs.shape == (50, 6) and len(elites) == 10 and 1 <= iters <= 20 and 0 <= best < 50
    assert np.all((xs >= lo) & (xs <= hi))


def test_distance_and_map_gradients_match_numpy(obstacles_scenario) -> None:
    sc = obstacles_scenario
    pts = np.random.default_rng(6).uniform(-46, 46, (2, 50, 40))
    d, gx, gy = kernel.distance_and_gradient(sc.world, pts[0], pts[1])
    np.testing.assert_allclose(d, sc.world.signed_distance_xy(pts[0], pts[1]), atol=1e-12)
    np.testing.assert_allclose(np.hypot(gx, gy), 1.0)
    c, cx, cy = kernel.map_value_and_gradient(sc.costmap, pts[0], pts[1])
    np.testing.assert_allclose(c, sc.costmap.values_xy(pts[0], pts[1]), atol=1e-12)
    g = sc.costmap.gradient(np.stack([pts[0], pts[1]], axis=-1))
    np.testing.assert_allclose(cx, g[..., 0], atol=1e-9)
    np.testing.assert_allclose(cy, g[..., 1], atol=1e-9)


def test_warm_up_compiles_what_the_planners_call(obstacles_scenario) -> None:
    """After a planner is built (which warms the kernel up), planning compiles nothing new: no compilation
    inside a deadline (except the refinement's gradients, left to their first use: ~0.4 s once per
    machine, so that the default planner's first run stays short)."""
    from planner.planners import make_planner

    lazy = {"_distance_and_gradient", "_map_value_and_gradient"}
    compiled = [
        f
        for module in (kernel, ce, openlist)
        for f in vars(module).values()
        if hasattr(f, "signatures") and hasattr(f, "py_func") and f.__name__ not in lazy
    ]
    for name in ("b-rrt", "ca-rrt", "cepp", "ce-rrt", "lattice-astar-refined"):
        planner = make_planner(name)
        before = {f.__name__: len(f.signatures) for f in compiled}
        planner.plan(obstacles_scenario, np.random.default_rng(0), kernel_budget())
        after = {f.__name__: len(f.signatures) for f in compiled}
        assert after == before, f"{name} compiled inside plan(): {set(after.items()) - set(before.items())}"
    with pytest.raises(ValueError, match="unknown part"):
        kernel.warm_up("nope")


def kernel_budget():
    from planner.methods.budget import Budget

    return Budget(0.5)
