"""Tiled cost maps (planner.maps.tiled): exact agreement with the full node grid, the pyramid, windows, the
memory cap, the memory-mapped tile cache (reload, damage), size estimates and bad tile settings."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from scenario_helpers import scenario_dict

from planner.maps.cache import CacheWarning, cache_entries, cache_key, clear_cache
from planner.maps.costmap import CostMap
from planner.maps.gp import Hyperparameters, LatticeGaussianProcess
from planner.maps.sizes import tiled_estimates
from planner.maps.source import build_costmap
from planner.maps.spec import CostMapSpec, MapSourceError
from planner.maps.tiled import TiledCostMap, TileSpec, TileStore, build_tiled_costmap, level_shape
from planner.model.scenario import ScenarioError, parse_scenario
from planner.util import sizes as size_limits

EXTENT = (-3.0, 7.0, 1.0, 6.5)  # 101 x 56 nodes at 0.1 m: edge tiles are smaller than the others


class Waves:
    """An analytic field evaluated point by point (no mean_on_grid): sinusoids and a Gaussian bump."""

    def mean(self, points: np.ndarray) -> np.ndarray:
        x, y = points[:, 0], points[:, 1]
        return np.sin(0.7 * x) * np.cos(0.45 * y) + 0.8 * np.exp(-((x - 2.0) ** 2 + (y - 3.0) ** 2) / 2.0) + 0.1 * x


def full_map(model, extent, resolution, offset=0.0, scale=1.0) -> CostMap:
    """The CostMap of the same nodes, evaluated on the whole grid at once."""
    xmin, xmax, ymin, ymax = extent
    nx = size_limits.axis_nodes(xmin, xmax, resolution)
    ny = size_limits.axis_nodes(ymin, ymax, resolution)
    gx, gy = np.meshgrid(np.linspace(xmin, xmax, nx), np.linspace(ymin, ymax, ny))
    raw = model.mean(np.column_stack([gx.ravel(), gy.ravel()])).reshape(gx.shape)
    return CostMap(scale * raw + offset, extent, model, offset, scale)


def border_points(tiled: TiledCostMap) -> np.ndarray:
    """Points on and next to every tile seam (node lines shared by two tiles, and the cells across them)."""
    t = tiled.tiles.tile_size
    xs = [tiled.xs[c] + d for c in range(t, tiled.nx, t) for d in (-tiled.hx / 2, -1e-12, 0.0, 1e-12)]
    xs += [tiled.xs[c - 1] + tiled.hx / 3 for c in range(t, tiled.nx, t)]
    ys = [tiled.ys[r] + d for r in range(t, tiled.ny, t) for d in (-tiled.hy / 2, -1e-12, 0.0, 1e-12)]
    ys += list(np.linspace(*tiled.extent[2:], 23))
    gx, gy = np.meshgrid(np.concatenate([xs, np.linspace(*tiled.extent[:2], 17)]), ys)
    corners = [[e0, e1] for e0 in tiled.extent[:2] for e1 in tiled.extent[2:]]
    return np.vstack([np.column_stack([gx.ravel(), gy.ravel()]), corners])


def test_tiled_equals_full_grid_at_random_points_and_tile_borders():
    model = Waves()
    tiled = TiledCostMap(model, EXTENT, 0.1, TileSpec(tile_size=16, memory_mb=0.01), offset=0.25, scale=0.5)
    full = full_map(model, EXTENT, 0.1, offset=0.25, scale=0.5)
    assert (tiled.ny, tiled.nx) == full.grid.shape == (56, 101)
    assert tiled.extent == full.extent and (tiled.hx, tiled.hy) == (full.hx, full.hy)
    rng = np.random.default_rng(7)
    pts = np.column_stack([rng.uniform(-4, 8, 4000), rng.uniform(0, 7.5, 4000)])  # some outside: clamped
    seams = border_points(tiled)
    for p in (pts, seams):
        np.testing.assert_array_equal(tiled(p), full(p))
        np.testing.assert_array_equal(tiled.gradient(p), full.gradient(p))
        np.testing.assert_array_equal(tiled.values_xy(p[:, 0], p[:, 1]), full.values_xy(p[:, 0], p[:, 1]))
    one_tile = np.column_stack([rng.uniform(-3, -1.6, 50), rng.uniform(1, 2.4, 50)])  # nodes 0-15 both ways
    np.testing.assert_array_equal(tiled(one_tile), full(one_tile))
    grid_shaped = pts[:300].reshape(10, 30, 2)  # any leading shape, like CostMap
    np.testing.assert_array_equal(tiled(grid_shaped), full(grid_shaped))
    assert tiled.value_range == full.value_range
    np.testing.assert_array_equal(tiled.exact(pts), full.exact(pts))
    assert tiled.evaluated >= tiled.tile_rows * tiled.tile_cols  # the 10 kB cap keeps one tile: many re-evaluations


def test_tiled_gaussian_process_matches_grid_and_window_is_the_nodes():
    """A lattice GP is evaluated per tile by its separable mean_on_grid: equal to the full grid to rounding;
    a window holds exactly the tiled map's nodes."""
    rng = np.random.default_rng(3)
    sx, sy = np.linspace(-3, 7, 11), np.linspace(1, 6.5, 6)
    gp = LatticeGaussianProcess(sx, sy, rng.standard_normal((6, 11)), Hyperparameters(1.0, 2.0, 1e-3))
    tiled = TiledCostMap(gp, EXTENT, 0.1, TileSpec(tile_size=32))
    xs, ys = tiled.xs, tiled.ys
    full = CostMap(gp.mean_on_grid(xs, ys), EXTENT, gp)
    pts = np.column_stack([rng.uniform(-3, 7, 2000), rng.uniform(1, 6.5, 2000)])
    np.testing.assert_allclose(tiled(pts), full(pts), rtol=0, atol=1e-12)
    whole = tiled.window(EXTENT)
    np.testing.assert_allclose(whole.grid, full.grid, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(whole(pts), tiled(pts))  # the same nodes, the same formula, the same extent
    box = (0.93, 4.41, 2.05, 2.9)
    w = tiled.window(box)
    r0, r1, c0, c1 = tiled.node_window(box)
    assert (r0, r1, c0, c1) == (10, 19, 39, 75)  # the nodes covering the box: y 2.0..2.9, x 0.9..4.5
    assert w.extent == (xs[c0], xs[c1], ys[r0], ys[r1]) and w.grid.shape == (r1 - r0 + 1, c1 - c0 + 1)
    np.testing.assert_array_equal(w.grid, whole.grid[r0 : r1 + 1, c0 : c1 + 1])
    inside = np.column_stack([rng.uniform(0.93, 4.41, 500), rng.uniform(2.05, 2.9, 500)])
    np.testing.assert_allclose(w(inside), tiled(inside), rtol=0, atol=1e-12)
    edge = tiled.window((6.99, 9.0, 6.45, 8.0))  # clipped to the map, at least one cell each way
    assert edge.grid.shape == (2, 2) and edge.extent == (xs[-2], xs[-1], ys[-2], ys[-1])


def test_pyramid_levels_are_costmaps_of_the_model():
    model = Waves()
    extent = (0.0, 12.8, 0.0, 6.4)  # 129 x 65 nodes: 2**k divides the cell counts up to k = 6
    tiled = TiledCostMap(model, extent, 0.1, TileSpec(tile_size=32), offset=1.0, scale=2.0)
    assert tiled.level_ids == (1, 2, 3)  # down to the first level that fits in one 32 x 32 tile
    assert [level_shape(129, 65, k) for k in (1, 2, 3)] == [(33, 65), (17, 33), (9, 17)]
    for k, level in zip(tiled.level_ids, tiled.pyramid(), strict=True):
        assert isinstance(level, CostMap) and level.extent == extent
        assert level.grid.shape == level_shape(tiled.nx, tiled.ny, k)
        assert level.hx == pytest.approx(0.1 * 2**k) and level.hy == pytest.approx(0.1 * 2**k)
        np.testing.assert_array_equal(level.grid, full_map(model, extent, 0.1 * 2**k, 1.0, 2.0).grid)
        # its nodes are every 2**k-th full-resolution node (to the rounding of their coordinates)
        fine = tiled.window(extent).grid[:: 2**k, :: 2**k]
        np.testing.assert_allclose(level.grid, fine, rtol=0, atol=1e-12)
    assert tiled.level(1) is tiled.level(1)
    with pytest.raises(ValueError, match="pyramid levels"):
        tiled.level(4)
    odd = TiledCostMap(model, EXTENT, 0.1, TileSpec(tile_size=16, levels=(3, 1)))
    assert odd.level_ids == (1, 3) and odd.level(3).grid.shape == level_shape(101, 56, 3) == (8, 14)
    assert odd.coarse_range() == odd.level(1).value_range


def test_memory_cap_holds_and_estimates_equal_allocation(tmp_path):
    extent = (0.0, 12.7, 0.0, 6.3)  # 128 x 64 nodes: eight whole 32 x 32 tiles of 8192 bytes
    spec = TileSpec(tile_size=32, memory_mb=0.03)  # holds three tiles (24 576 bytes)
    store = TileStore(tmp_path / "tiles-test-32", (1e12, 1e12))
    tiled = TiledCostMap(Waves(), extent, 0.1, spec, store=store)
    pyramid_est, memory_est, disk_est = tiled_estimates(extent, 0.1, spec)
    rng = np.random.default_rng(5)
    for _ in range(20):  # scattered batches, each spanning several tiles
        tiled(np.column_stack([rng.uniform(0, 12.7, 300), rng.uniform(0, 6.3, 300)]))
        assert tiled.memory_bytes <= spec.memory_mb * 1e6
    assert tiled.value_range == tiled.window(extent).value_range  # every tile once, then again
    assert tiled.peak_memory_bytes == memory_est.bytes == memory_est.count == 3 * 8192
    assert len(tiled._lru) == 3
    levels = tiled.pyramid()
    assert pyramid_est.count == sum(level.grid.size for level in levels)
    assert pyramid_est.bytes == sum(level.grid.nbytes for level in levels)
    on_disk = sum(p.stat().st_size for p in store.folder.iterdir() if p.name.startswith(("tile-", "level-")))
    assert disk_est.bytes == on_disk == store.bytes
    assert len(list(store.folder.glob("tile-*.npy"))) == 8
    # uneven tiles (EXTENT: 101 x 56 nodes, 16-node tiles): the cap holds, the estimate bounds the peak
    spec = TileSpec(tile_size=16, memory_mb=0.005)
    uneven = TiledCostMap(Waves(), EXTENT, 0.1, spec)
    assert uneven.value_range == full_map(Waves(), EXTENT, 0.1).value_range
    est = tiled_estimates(EXTENT, 0.1, spec)[1]
    assert uneven.peak_memory_bytes <= est.bytes <= 0.005e6
    with pytest.raises(size_limits.SizeLimitError, match=r"tiles\.memory_mb"):
        size_limits.check(tiled_estimates(EXTENT, 0.1, spec), {"tile_memory_bytes": 1000}, "big.toml")


def test_one_km_estimates():
    pyramid, memory, disk = tiled_estimates((0.0, 1000.0, 0.0, 1000.0), 0.1, TileSpec())
    assert pyramid.count == sum(math.prod(level_shape(10001, 10001, k)) for k in range(1, 7))
    # 488 whole 256 x 256 tiles (524 288 bytes each) in 256 MB, and edge tiles in what remains
    assert 488 * 8 * 256 * 256 <= memory.bytes == memory.count <= 256e6
    assert 8.0e8 < disk.bytes < 8.0e8 + 3e8  # 1e8 nodes, then the pyramid and the file headers
    size_limits.check([pyramid, memory, disk], None, "km.toml")  # within the default limits


def test_disk_cache_reloads_tiles_bit_for_bit_and_rebuilds_damaged_ones(tmp_path, monkeypatch):
    monkeypatch.setenv("COSTAWARE_CACHE_DIR", str(tmp_path / "cache"))
    spec = CostMapSpec(source="gp-prior", sigma_f2=1.0, length_scale2=5.0, noise_var=1e-4, seed=11, resolution=0.1)
    workspace = (0.0, 20.0, 0.0, 12.0)
    tiles = TileSpec(tile_size=64, memory_mb=1.0)
    first = build_tiled_costmap(spec, workspace, tiles)
    folder = tmp_path / "cache" / f"tiles-{cache_key(spec, workspace)}-64"
    assert sorted(p.name for p in folder.iterdir()) == ["level-1.npy", "level-2.npy", "model.npz"]
    rng = np.random.default_rng(2)
    pts = np.column_stack([rng.uniform(0, 12, 3000), rng.uniform(0, 12, 3000)])
    values = first(pts)
    # 201 x 121 nodes make 2 x 4 tiles; x <= 12 m touches the first two columns of them
    assert first.evaluated == 4 and sorted(p.name for p in folder.glob("tile-*.npy")) == [
        "tile-0-0.npy",
        "tile-0-1.npy",
        "tile-1-0.npy",
        "tile-1-1.npy",
    ]
    lo, hi = first.coarse_range()
    assert lo == 0.0 and hi == pytest.approx(1.0, abs=1e-12)  # normalised over the finest pyramid level

    second = build_tiled_costmap(spec, workspace, tiles)
    np.testing.assert_array_equal(second(pts), values)
    assert second.evaluated == 0 and second.loaded == first.evaluated
    for k in first.level_ids:
        np.testing.assert_array_equal(second.level(k).grid, first.level(k).grid)
    np.testing.assert_array_equal(second.exact(pts), first.exact(pts))

    # the nodes of the plain map of the same spec (the same model, evaluated on the whole grid at once)
    plain = build_costmap(spec, workspace, use_cache=False)
    raw = plain.model.mean_on_grid(first.xs, first.ys)
    expected = (first.scale * raw + first.offset)[:, :121]
    np.testing.assert_allclose(first.window((0, 12, 0, 12)).grid, expected, rtol=0, atol=1e-12)

    damaged = folder / "tile-0-1.npy"
    data = bytearray(damaged.read_bytes())
    data[200] ^= 0xFF  # one flipped byte in the values
    damaged.write_bytes(bytes(data))
    (folder / "tile-1-0.npy").write_bytes(damaged.read_bytes()[:1000])  # cut short
    third = build_tiled_costmap(spec, workspace, tiles)
    with pytest.warns(CacheWarning) as caught:
        np.testing.assert_array_equal(third(pts), values)
    messages = sorted(str(w.message) for w in caught)
    assert len(messages) == 2 and all("damaged" in m and "rebuilding it" in m for m in messages)
    assert "tile-0-1.npy" in messages[0] and "checksum" in messages[0] and "tile-1-0.npy" in messages[1]
    assert all("\n" not in m for m in messages)
    assert third.evaluated == 2 and third.loaded == 2
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # rebuilt and stored again: no warning now
        fourth = build_tiled_costmap(spec, workspace, tiles)
        np.testing.assert_array_equal(fourth(pts), values)
    assert fourth.evaluated == 0

    (folder / "model.npz").write_bytes(b"not a zip")
    with pytest.warns(CacheWarning, match="model.npz is damaged"):
        fifth = build_tiled_costmap(spec, workspace, tiles)
    np.testing.assert_allclose(fifth(pts), values, rtol=0, atol=1e-12)
    assert fifth.evaluated == 4  # the tiles normalised by the lost model.npz were removed with it

    (row,) = [r for r in cache_entries() if r["path"] == str(folder)]
    assert row["size_bytes"] == sum(p.stat().st_size for p in folder.iterdir()) and "tiles of 64" in row["describes"]
    n, freed = clear_cache()
    assert n == 7 and freed == row["size_bytes"] and not folder.exists()  # model, 2 levels, 4 tiles


def test_disk_cache_caps(tmp_path, monkeypatch):
    """The per-entry cap stops the folder growing (tiles then come from the model each time); the total cap
    removes the least recently used entries, never the one in use."""
    monkeypatch.setenv("COSTAWARE_CACHE_DIR", str(tmp_path / "cache"))
    spec = CostMapSpec(source="gp-prior", sigma_f2=1.0, length_scale2=5.0, noise_var=1e-4, seed=4, resolution=0.1)
    workspace = (0.0, 20.0, 0.0, 12.0)
    tiles = TileSpec(tile_size=64, memory_mb=1.0)
    monkeypatch.setenv("COSTAWARE_CACHE_MAX_ENTRY_MB", "0.2")
    capped = build_tiled_costmap(spec, workspace, tiles)
    assert capped.value_range[0] == pytest.approx(0.0, abs=0.05)  # normalised over level 1: about [0, 1]
    folder = capped.store.folder
    total = sum(p.stat().st_size for p in folder.iterdir())
    assert total <= 0.2e6 and capped.store.bytes == total and 0 < len(list(folder.glob("tile-*"))) < 8
    monkeypatch.delenv("COSTAWARE_CACHE_MAX_ENTRY_MB")
    small = CostMapSpec(source="gp-prior", sigma_f2=1.0, length_scale2=5.0, noise_var=1e-4, seed=5, resolution=0.2)
    old = build_costmap(small, (0.0, 10.0, 0.0, 10.0))
    assert old.grid.size and any(r["path"].endswith(".npz") for r in cache_entries())
    os.utime(folder, (1, 1))
    monkeypatch.setenv("COSTAWARE_CACHE_MAX_MB", str((total + 40e3) / 1e6))  # room for one more 57 x 64 tile
    fresh = build_tiled_costmap(spec, workspace, tiles)  # loads, then writes what it lacks: the old .npz goes
    assert fresh.value_range == capped.value_range
    assert [r["path"] for r in cache_entries()] == [str(folder)]


@pytest.mark.parametrize(
    ("tiles", "field", "problem"),
    [
        (TileSpec(tile_size=0), "tiles.tile_size", "expected a whole number of nodes >= 1, got 0"),
        (TileSpec(tile_size=-5), "tiles.tile_size", "got -5"),
        (TileSpec(tile_size=2.5), "tiles.tile_size", "got 2.5"),  # type: ignore[arg-type]
        (TileSpec(memory_mb=0), "tiles.memory_mb", "expected a size in MB > 0"),
        (TileSpec(tile_size=512, memory_mb=1), "tiles.memory_mb", "holds less than one tile of 512 x 512"),
        (TileSpec(levels=(0,)), "tiles.levels", "expected pyramid levels 1 to 30"),
    ],
)
def test_bad_tile_settings_are_one_line_naming_the_field(tiles, field, problem):
    with pytest.raises(MapSourceError) as err:
        TiledCostMap(Waves(), EXTENT, 0.1, tiles)
    assert err.value.key == field and problem in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(MapSourceError):
        tiled_estimates(EXTENT, 0.1, tiles)


def test_measure_script_bad_tile_size_is_one_line_exit_2():
    script = Path(__file__).resolve().parents[1] / "scripts" / "measure_tiled.py"
    out = subprocess.run(
        [sys.executable, str(script), "--tile-size", "0"], capture_output=True, text=True, timeout=120, check=False
    )
    assert out.returncode == 2 and out.stdout == ""
    assert out.stderr.strip() == "measure_tiled: error: --tile-size: expected a whole number of nodes >= 1, got 0"


def test_build_checks_sizes_first(tmp_path, monkeypatch):
    monkeypatch.setenv("COSTAWARE_CACHE_DIR", str(tmp_path / "cache"))
    spec = CostMapSpec(source="gp-prior", sigma_f2=1.0, length_scale2=5.0, noise_var=1e-4, seed=1, resolution=0.1)
    with pytest.raises(size_limits.SizeLimitError) as err:
        build_tiled_costmap(spec, (0.0, 20.0, 0.0, 12.0), TileSpec(tile_size=64), limits={"tile_disk_bytes": 1e5})
    message = str(err.value)
    assert message.startswith("tiled cost map: tiles.tile_size: every tile of 64 x 64 nodes of the 20 x 12 m map")
    assert "limits.tile_disk_bytes = 100,000" in message and "\n" not in message
    assert not (tmp_path / "cache").exists()  # refused before anything was built or written
    with pytest.raises(size_limits.SizeLimitError, match=r"costmap\.site_spacing"):  # the GP's own estimates
        build_tiled_costmap(spec, (0.0, 20.0, 0.0, 12.0), TileSpec(tile_size=64), limits={"gp_lattice_axis": 10})


def test_scenario_tiled_costmap(tmp_path, monkeypatch):
    """A scenario's map as a tiled map: the same nodes as its CostMap; bad settings and sizes are one line
    naming the scenario file and the field."""
    monkeypatch.setenv("COSTAWARE_CACHE_DIR", str(tmp_path / "cache"))
    data = scenario_dict(obstacles=None)
    data["costmap"] = {"source": "gp-prior", "resolution": 0.2, "seed": 3}
    data["limits"] = {"tile_disk_bytes": 1e9}
    sc = parse_scenario(data, source="field.toml")
    tiled = sc.tiled_costmap(TileSpec(tile_size=64))
    plain = sc.costmap
    assert (tiled.ny, tiled.nx) == plain.grid.shape and tiled.extent == plain.extent
    raw = plain.model.mean_on_grid(tiled.xs, tiled.ys)
    np.testing.assert_allclose(tiled.window(plain.extent).grid, tiled.scale * raw + tiled.offset, rtol=0, atol=1e-12)
    with pytest.raises(ScenarioError) as err:
        sc.tiled_costmap(TileSpec(tile_size=-1))
    assert str(err.value) == "field.toml: tiles.tile_size: expected a whole number of nodes >= 1, got -1"
    small = parse_scenario({**data, "limits": {"tile_disk_bytes": 1e4}}, source="field.toml")
    with pytest.raises(ScenarioError) as err:
        small.tiled_costmap()
    assert str(err.value).startswith("field.toml: tiles.tile_size: every tile of 256 x 256 nodes")
    assert err.value.key == "tiles.tile_size" and "\n" not in str(err.value)
