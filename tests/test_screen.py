"""The world's signed-distance screen (planner.model.screen): stored only where the clamped distance varies,
equal to the clamped distance at its nodes, and the feasibility test it screens exact against the distance
itself, on the built-in worlds, on a grown world whose zone is wider than the clamp, and on a 1 km field."""

from __future__ import annotations

import numpy as np
import pytest

from planner.model.scenario import load_scenario
from planner.model.screen import SCREEN_TILE, screen_layout
from planner.model.sizes import screen_estimates
from planner.model.world import CircleObstacle, RectObstacle, Workspace, World


def _exact_free(world: World, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return world.inside_xy(x, y) & (world.signed_distance_xy(x, y) > world.zone_radius)


def _probe_points(world: World, rng: np.random.Generator, n: int = 60_000) -> tuple[np.ndarray, np.ndarray]:
    """Uniform points, and points within 0.3 m of the zones' edges (where the screen hands over)."""
    x0, x1, y0, y1 = world.workspace.extent
    x, y = rng.uniform(x0, x1, n), rng.uniform(y0, y1, n)
    d = world.signed_distance_xy(x, y)
    edge = np.abs(d - world.zone_radius) < 0.3
    return np.concatenate([x, x[edge]]), np.concatenate([y, y[edge]])


def _big_world() -> World:
    rng = np.random.default_rng(5)
    obstacles = [
        CircleObstacle(float(a), float(b), float(r)) for a, b, r in rng.uniform([-450, -450, 5], [450, 450, 25], (8, 3))
    ]
    obstacles.append(RectObstacle(100.0, -200.0, 30.0, 4.0, 0.4))
    return World(Workspace(-500.0, 500.0, -500.0, 500.0), tuple(obstacles))


@pytest.mark.parametrize("name", ["hard-forest-150", "hard-rotated", "smooth-1", "hard-maze"])
def test_the_screened_feasibility_test_is_exact(name):
    world = load_scenario(name).world
    x, y = _probe_points(world, np.random.default_rng(0))
    assert np.array_equal(world.is_free_xy(x, y), _exact_free(world, x, y))
    wide = world.with_clearance(world.screen.clamp)  # a zone wider than the clamp: the clamped part decided exactly
    assert wide.screen is world.screen
    assert np.array_equal(wide.is_free_xy(x, y), _exact_free(wide, x, y))


@pytest.mark.parametrize("name", ["hard-rotated", "smooth-1"])
def test_the_screen_holds_the_clamped_distance_at_its_nodes(name):
    world = load_scenario(name).world
    scr = world.screen
    nx, ny, hx, hy, _, _ = screen_layout(world.workspace.extent)
    gx, gy = np.meshgrid(world.workspace.xmin + hx * np.arange(nx), world.workspace.ymin + hy * np.arange(ny))
    truth = np.clip(world.signed_distance_xy(gx, gy), -scr.clamp, scr.clamp)
    assert scr.values_xy(gx, gy) == pytest.approx(truth, abs=1e-9)


def test_a_kilometre_field_stores_the_tiles_near_its_obstacles_only():
    world = _big_world()
    scr = world.screen
    nx, ny, *_ = screen_layout(world.workspace.extent)
    assert scr.nodes < 0.1 * nx * ny  # a few per cent of the 1e8 nodes
    far = len(scr.tiles) - 2  # then the deep tile
    assert (scr.table == far).sum() > 0.9 * scr.table.size
    (est,) = screen_estimates(world)
    assert est.count == scr.nodes and est.bytes == 8.0 * scr.nodes
    x, y = _probe_points(world, np.random.default_rng(1), 200_000)
    assert np.array_equal(world.is_free_xy(x, y), _exact_free(world, x, y))
    # every node of the tiles left out is beyond the clamp: checked on a sample of each kind's tiles
    rows, cols = np.nonzero(scr.table >= far)
    pick = np.random.default_rng(2).choice(len(rows), 50, replace=False)
    for r, c in zip(rows[pick], cols[pick], strict=True):
        xs = world.workspace.xmin + (c * SCREEN_TILE + np.arange(SCREEN_TILE + 1)) * scr.hx
        ys = world.workspace.ymin + (r * SCREEN_TILE + np.arange(SCREEN_TILE + 1)) * scr.hy
        d = world.signed_distance_xy(*np.meshgrid(xs, ys))
        assert (d >= scr.clamp).all() if scr.table[r, c] == far else (d <= -scr.clamp).all()


def test_a_world_without_obstacles_needs_no_screen():
    world = World(Workspace(-500.0, 500.0, -500.0, 500.0))
    assert screen_estimates(world)[0].count == 0
    assert world.is_free_xy(np.array([0.0, 499.9]), np.array([0.0, 0.0])).tolist() == [True, False]


def test_the_compiled_lookup_agrees_with_its_numpy_reference():
    world = load_scenario("hard-forest-40").world
    rng = np.random.default_rng(3)
    x0, x1, y0, y1 = world.workspace.extent
    x, y = rng.uniform(x0 - 2, x1 + 2, (300, 7)), rng.uniform(y0 - 2, y1 + 2, (300, 7))  # some outside: clamped
    got = world.screen.values_xy(x, y)
    assert got.shape == x.shape
    np.testing.assert_allclose(got, world.screen.values_xy_reference(x, y), rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="one shape"):
        world.screen.values_xy(x, y[:10])
