"""`costaware scenario export`: every built-in scenario exports, and the exported `free` raster and obstacle
geometry agree with the planners' own feasibility test (World.is_free_xy, used by Objective)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.export import EXPORT_KEYS
from planner.model.scenario import builtin_scenarios, load_scenario
from sim.app.cli import main

SCENARIOS = sorted(builtin_scenarios())


def _free_from_export(z, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The free test a consumer writes from the documented format alone (no costaware code)."""
    xmin, xmax, ymin, ymax = z["extent"]
    m = float(z["border_margin"])
    free = (x >= xmin + m) & (x <= xmax - m) & (y >= ymin + m) & (y <= ymax - m)
    for cx, cy, r in z["obstacles"]:  # zone included
        free &= np.hypot(x - cx, y - cy) > r
    zone = float(z["zone_radius"])
    for cx, cy, hx, hy, a in z["rectangles"]:  # zone not included: distance to the rectangle > zone
        dx, dy = x - cx, y - cy
        qx = np.abs(math.cos(a) * dx + math.sin(a) * dy) - hx
        qy = np.abs(-math.sin(a) * dx + math.cos(a) * dy) - hy
        d = np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0)) + np.minimum(np.maximum(qx, qy), 0.0)
        free &= d > zone
    return free


def _points_near_obstacles(sc, rng: np.random.Generator, n: int) -> np.ndarray:
    """n points in boxes around the obstacles' zones, where the test is decided by the exact distance."""
    out = []
    margin = sc.world.zone_radius + 1.0
    for o in sc.world.obstacles:
        half = getattr(o, "radius", None) or math.hypot(o.half_x, o.half_y)
        lo, hi = np.array([o.cx, o.cy]) - half - margin, np.array([o.cx, o.cy]) + half + margin
        out.append(rng.uniform(lo, hi, size=(n // max(len(sc.world.obstacles), 1), 2)))
    return np.concatenate(out) if out else np.empty((0, 2))


@pytest.mark.parametrize("name", SCENARIOS)
def test_every_builtin_scenario_exports_and_free_matches_the_planners_test(name, tmp_path, capsys):
    out = tmp_path / f"{name}.npz"
    assert main(["scenario", "export", name, "--out", str(out)]) == 0
    assert str(out) in capsys.readouterr().out
    sc = load_scenario(name)
    rng = np.random.default_rng(14)
    with np.load(out) as npz:
        z = {k: npz[k] for k in npz.files}
    assert set(z) == set(EXPORT_KEYS)
    ny, nx = z["grid"].shape
    assert z["free"].shape == (ny, nx) and z["free"].dtype == bool
    np.testing.assert_array_equal(z["grid"], sc.costmap.grid)
    np.testing.assert_allclose(z["extent"], sc.workspace.extent)
    assert str(z["indexing"]) == "xy"
    assert float(z["zone_radius"]) == sc.world.zone_radius
    n_rect = sum(hasattr(o, "half_x") for o in sc.world.obstacles)
    assert z["rectangles"].shape == (n_rect, 5) and z["obstacles"].shape == (len(sc.world.obstacles) - n_rect, 3)
    np.testing.assert_allclose(z["obstacles"][:, 2], sc.world.circles[:, 2] + sc.world.zone_radius)

    # `free` at random nodes, located from `extent` and the shape as a consumer would, against the planners'
    # own exact test; half the nodes drawn near the obstacles, where zone edges pass between nodes
    xmin, xmax, ymin, ymax = z["extent"]
    hx, hy = (xmax - xmin) / (nx - 1), (ymax - ymin) / (ny - 1)
    pts = np.concatenate(
        [rng.uniform([xmin, ymin], [xmax, ymax], size=(3000, 2)), _points_near_obstacles(sc, rng, 3000)]
    )
    ix = np.clip(np.rint((pts[:, 0] - xmin) / hx).astype(int), 0, nx - 1)
    iy = np.clip(np.rint((pts[:, 1] - ymin) / hy).astype(int), 0, ny - 1)
    node_x, node_y = xmin + ix * hx, ymin + iy * hy
    np.testing.assert_array_equal(z["free"][iy, ix], sc.world.is_free_xy(node_x, node_y))
    if sc.has_obstacles:
        blocked = ~z["free"][iy, ix]
        assert 0 < blocked.sum() < len(blocked)  # the sample meets zones and free space
    else:  # only the border margin is blocked
        gx, gy = np.meshgrid(np.linspace(xmin, xmax, nx), np.linspace(ymin, ymax, ny))
        np.testing.assert_array_equal(z["free"], _free_from_export(z, gx, gy))
        assert z["free"][ny // 2, nx // 2] and not z["free"][0, 0]

    # the exported geometry reproduces the planners' test at random (off-node) points
    inside = pts[(pts[:, 0] > xmin) & (pts[:, 0] < xmax) & (pts[:, 1] > ymin) & (pts[:, 1] < ymax)]
    d = sc.world.signed_distance_xy(inside[:, 0], inside[:, 1])
    clear = np.abs(d - sc.world.zone_radius) > 1e-9  # leave out exact ties with the zone's edge
    np.testing.assert_array_equal(
        _free_from_export(z, inside[clear, 0], inside[clear, 1]),
        sc.world.is_free_xy(inside[clear, 0], inside[clear, 1]),
    )
    # and the planners' trajectory test agrees: a one-period trajectory from a free node is judged at its nodes
    obj = sc.objective
    ok = z["free"][iy, ix]
    starts = np.column_stack([node_x, node_y, np.zeros_like(node_x)])[:200]
    ev = obj.evaluate_states(starts[:, None, :].repeat(2, axis=1), np.zeros((200, 1)))
    np.testing.assert_array_equal(ev.start_free, ok[:200])


def test_export_writes_nothing_on_error(tmp_path, capsys):
    assert main(["scenario", "export", "smooth-1", "--out", str(tmp_path / "no" / "dir.npz")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["scenario", "export", "nope", "--out", str(tmp_path / "x.npz")]) == 2
    assert not list(tmp_path.glob("*.npz")) and not list(tmp_path.glob(".*part"))


def test_export_turn_radius_and_rectangles_format():
    from planner.export import scenario_arrays

    sc = load_scenario("paper-2-obstacles")
    z = scenario_arrays(sc)
    assert float(z["turn_radius"]) == pytest.approx(2.0 / (math.pi / 2 - 0.01))
    rects = [o for o in sc.world.obstacles if hasattr(o, "half_x")]
    assert len(rects) > 0
    np.testing.assert_allclose(z["rectangles"], [(o.cx, o.cy, o.half_x, o.half_y, o.angle) for o in rects])
