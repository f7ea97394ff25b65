"""Measure a tiled cost map (planner.maps.tiled) on a large synthetic field: the pyramid, a long path's tiles,
memory and disk.

    python scripts/measure_tiled.py [--side 1000] [--resolution 0.1] [--tile-size 256] [--memory-mb 256]
                                    [--levels 1 2 3] [--model waves|gp-prior] [--path-length 1500]
                                    [--json out.json]

``waves`` is an analytic field (sinusoids and Gaussian bumps, evaluated point by point); ``gp-prior`` is
the scenario source of that name (a GP prior draw on a 1 m lattice, posterior mean evaluated per tile by
its separable ``mean_on_grid``), built through :func:`~planner.maps.tiled.build_tiled_costmap` with the
cache's usual key. Tiles are cached under the cost-map cache folder with its caps
(``$COSTAWARE_CACHE_DIR``, ``$COSTAWARE_CACHE_MAX_ENTRY_MB``, ``$COSTAWARE_CACHE_MAX_MB``). The path is a
zigzag of ``--path-length`` m across the field, evaluated every 0.05 m in batches of 2 000 points (as a
planner's rollouts would be): first with nothing cached (cold), then by a new map object reading the disk
cache (warm), then again from memory (hot). Times are wall-clock seconds on the machine it runs on.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time

import numpy as np

PROG = "measure_tiled"
FLAGS = {"tiles.tile_size": "--tile-size", "tiles.memory_mb": "--memory-mb", "tiles.levels": "--levels"}


class Waves:
    """A smooth synthetic cost field over a square of ``side`` m: six sinusoids and forty Gaussian bumps."""

    def __init__(self, side: float, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        self.k = rng.uniform(0.005, 0.2, (6, 2)) * rng.choice([-1, 1], (6, 2))  # rad/m
        self.phase = rng.uniform(0, 2 * np.pi, 6)
        self.centres = rng.uniform(0, side, (40, 2))
        self.width2 = rng.uniform(5.0, 40.0, 40) ** 2  # m^2
        self.height = rng.uniform(0.5, 2.0, 40)

    def mean(self, points: np.ndarray) -> np.ndarray:
        x, y = points[:, 0], points[:, 1]
        out = 3.0 + sum(0.3 * np.sin(kx * x + ky * y + p) for (kx, ky), p in zip(self.k, self.phase, strict=True))
        for (cx, cy), w2, h in zip(self.centres, self.width2, self.height, strict=True):
            near = (np.abs(x - cx) < 4 * np.sqrt(w2)) & (np.abs(y - cy) < 4 * np.sqrt(w2))
            if near.any():
                out[near] += h * np.exp(-((x[near] - cx) ** 2 + (y[near] - cy) ** 2) / (2 * w2))
        return out


def zigzag(side: float, length: float, step: float = 0.05) -> np.ndarray:
    """Points every ``step`` m along a zigzag of ``length`` m inside the square [0, side]^2."""
    corners = np.array([[0.05, 0.05], [0.95, 0.35], [0.10, 0.65], [0.90, 0.95]]) * side
    seg = np.diff(corners, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    s = np.arange(0.0, min(length, seg_len.sum()), step)
    edges = np.concatenate([[0.0], np.cumsum(seg_len)])
    i = np.minimum(np.searchsorted(edges, s, side="right") - 1, len(seg) - 1)
    t = (s - edges[i]) / seg_len[i]
    return corners[i] + t[:, None] * seg[i]


def _walk(cmap, path: np.ndarray, batch: int = 2000) -> float:
    t0 = time.perf_counter()
    for j in range(0, len(path), batch):
        cmap(path[j : j + batch])
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    p.add_argument("--side", type=float, default=1000.0, help="field side (m)")
    p.add_argument("--resolution", type=float, default=0.1, help="node spacing (m)")
    p.add_argument("--tile-size", type=int, default=256, help="tile side (nodes)")
    p.add_argument("--memory-mb", type=float, default=256.0, help="memory cap of the tiles (MB)")
    p.add_argument("--levels", type=int, nargs="+", default=None, help="pyramid levels (spacing 2**k)")
    p.add_argument("--model", choices=("waves", "gp-prior"), default="waves")
    p.add_argument("--path-length", type=float, default=1500.0, help="length of the path (m)")
    p.add_argument("--json", default=None, help="write the numbers to this file")
    args = p.parse_args(argv)

    from planner.maps import cache
    from planner.maps.sizes import tiled_estimates
    from planner.maps.spec import CostMapSpec, MapSourceError
    from planner.maps.tiled import TiledCostMap, TileSpec, TileStore, build_tiled_costmap
    from planner.util.sizes import SizeLimitError, check

    workspace = (0.0, args.side, 0.0, args.side)
    try:
        tiles = TileSpec(args.tile_size, args.memory_mb, tuple(args.levels) if args.levels else None).validated()
        estimates = tiled_estimates(workspace, args.resolution, tiles)
        check(estimates, None, PROG)
        policy = cache.cache_policy()
    except SizeLimitError as exc:
        print(f"{PROG}: error: {str(exc).removeprefix(PROG + ': ')}", file=sys.stderr)
        return 2
    except (MapSourceError, cache.CacheConfigError) as exc:
        flag = FLAGS.get(getattr(exc, "key", ""), "")
        print(f"{PROG}: error: {flag + ': ' if flag else ''}{exc}", file=sys.stderr)
        return 2
    folder = cache.cache_dir()
    t0 = time.perf_counter()
    if args.model == "waves":
        model = Waves(args.side)
        store = None
        if folder is not None:
            name = f"tiles-waves-{args.side:g}-{args.resolution:g}-{tiles.tile_size}"
            cache.clear_entry(folder / name)
            store = TileStore(folder / name, policy)
        cmap = TiledCostMap(model, workspace, args.resolution, tiles, store=store)
        cmap.pyramid()

        def reopen() -> TiledCostMap:
            again = TileStore(folder / name, policy) if folder is not None else None
            return TiledCostMap(model, workspace, args.resolution, tiles, store=again)
    else:
        spec = CostMapSpec(
            source="gp-prior", resolution=args.resolution, sigma_f2=1.0, length_scale2=5.0, noise_var=1e-4, seed=0
        )
        if folder is not None:
            cache.clear_entry(folder / f"tiles-{cache.cache_key(spec, workspace)}-{tiles.tile_size}")
        cmap = build_tiled_costmap(spec, workspace, tiles)

        def reopen() -> TiledCostMap:
            return build_tiled_costmap(spec, workspace, tiles)

    t_pyramid = time.perf_counter() - t0
    path = zigzag(args.side, args.path_length)
    t_cold = _walk(cmap, path)
    t_hot = _walk(cmap, path)
    t1 = time.perf_counter()
    warm = reopen()
    t_reopen = time.perf_counter() - t1
    t_warm = _walk(warm, path)
    np.testing.assert_array_equal(warm(path), cmap(path))
    warm_loaded, warm_evaluated = warm.loaded, warm.evaluated
    t1 = time.perf_counter()
    corridor = warm.window((0.4 * args.side, 0.6 * args.side, 0.4 * args.side, 0.6 * args.side))
    t_window = time.perf_counter() - t1
    out = {
        "side_m": args.side,
        "resolution_m": args.resolution,
        "nodes": cmap.nx * cmap.ny,
        "model": args.model,
        "tile_size": tiles.tile_size,
        "tiles": cmap.tile_rows * cmap.tile_cols,
        "levels": list(cmap.level_ids),
        "level_shapes": [list(cmap.level(k).grid.shape) for k in cmap.level_ids],
        "pyramid_bytes": sum(cmap.level(k).grid.nbytes for k in cmap.level_ids),
        "pyramid_s": t_pyramid,
        "path_m": float(np.hypot(*np.diff(path, axis=0).T).sum()),
        "path_points": len(path),
        "tiles_touched": cmap.evaluated,
        "cold_s": t_cold,
        "hot_s": t_hot,
        "reopen_s": t_reopen,
        "warm_s": t_warm,
        "warm_tiles_loaded": warm_loaded,
        "warm_tiles_evaluated": warm_evaluated,
        "peak_tile_memory_bytes": cmap.peak_memory_bytes,
        "disk_bytes": cmap.store.bytes if cmap.store is not None else 0,
        "corridor_window_nodes": corridor.grid.size,
        "corridor_window_s": t_window,
        "max_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
        "estimates": {e.limit: {"count": e.count, "bytes": e.bytes} for e in estimates},
        "cache_policy_bytes": list(policy),
    }
    text = json.dumps(out, indent=2)
    print(text)
    if args.json:
        with open(args.json, "w") as fh:
            fh.write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
