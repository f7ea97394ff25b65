"""Regenerate the built-in large-field set ``field`` (planner/scenarios/field/): square-kilometre problems.

Run once by hand (needs matplotlib, a runtime dependency, for its sample data); the TOML and data files are
the source of truth and are committed. Deterministic: same files on every run.

- ``field-survey``: a 1 km x 1 km field surveyed by a drone: 1 000 000 noisy measurements (noise variance
  0.01) of one draw of the GP prior (sigma_f^2 = 1, sigma_l = 2 m) along lawnmower lines 2 m apart. The
  survey is generated when the map is built (source ``synthetic-survey``; on disk it would be 24 MB), and
  its hyperparameters are learned from it like a real survey's. 40 obstacles: buildings (rotated
  rectangles, 10-40 m) and ponds (circles, 5-25 m).
- ``field-dem``: real data, the whole of matplotlib's Jacksboro fault elevation model (the terrain set's
  source, :mod:`make_terrain_scenarios`) at 1 m = 30 m of terrain: a 403 x 324-cell window of 3-arc-second
  cells (29.9 km x 29.9 km, 74.4 m x 92.7 m a cell) on a 997 m x 998 m workspace. The cost is the slope
  raster used as-is (bilinear), the robot drives on the elevation heightfield at the same scale (so the
  slopes it climbs are the real ones), 30 obstacles as above. Start and goal are the two spots of gentle
  ground (slope below 0.12 within 12 m) farthest apart, 1.2 km.

The node grids are 0.5 m (4e6 nodes, 32 MB): the fields' length scales are 2 m and, for the DEM, a cell of
2.5-3.1 m.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from make_hard_scenarios import circle, rect
from make_terrain_scenarios import slope_raster

OUT = Path(__file__).resolve().parents[1] / "planner" / "scenarios" / "field"
DEM_SCALE_M = 30.0  # metres of terrain per metre of workspace
DEM_ROWS = 324  # rows of the DEM window from the south: (324 - 1) x 92.7 m = the width of its 403 columns
ZONE = 1.5
TURN_RATE = math.pi / 2 - 0.01  # rad/s, as every built-in scenario


def obstacles(seed: int, n: int, extent, keep: list[tuple[float, float]], clear: float = 30.0) -> list[dict]:
    """``n`` buildings and ponds placed at random (seeded) in ``extent``: rotated rectangles of 10-40 m
    sides and circles of 5-25 m radius in turn, their bounding circles at least 8 m apart, at least
    ``clear`` m from the points in ``keep`` and 20 m inside the border."""
    rng = np.random.default_rng(seed)
    xmin, xmax, ymin, ymax = extent
    placed: list[tuple[float, float, float, dict]] = []
    tries = 0
    while len(placed) < n and tries < 100_000:
        tries += 1
        if len(placed) % 2 == 0:
            w, h = rng.uniform(10.0, 40.0, 2)
            reach = math.hypot(w, h) / 2
            make = lambda x, y, w=w, h=h: rect(x, y, w, h, rng.uniform(0.0, math.pi))  # noqa: E731
        else:
            reach = rng.uniform(5.0, 25.0)
            make = lambda x, y, r=reach: circle(x, y, r)  # noqa: E731
        x = rng.uniform(xmin + reach + 20.0, xmax - reach - 20.0)
        y = rng.uniform(ymin + reach + 20.0, ymax - reach - 20.0)
        if any(math.hypot(x - kx, y - ky) < reach + ZONE + clear for kx, ky in keep):
            continue
        if any(math.hypot(x - px, y - py) < reach + pr + 8.0 for px, py, pr, _ in placed):
            continue
        placed.append((x, y, reach, make(x, y)))
    if len(placed) < n:
        raise RuntimeError(f"seed {seed}: placed {len(placed)} of {n} obstacles")
    return [p[3] for p in placed]


def gentle_ends(slope: np.ndarray, extent, most: float = 0.12) -> tuple[tuple[float, float], tuple[float, float]]:
    """The two raster nodes farthest apart, at least 30 m inside the border, whose ground within about 12 m
    (a 9 x 9-cell window) is nowhere steeper than ``most`` (m/m): a start and a goal the robot can stand on
    (the model's rugged plateau has a median slope of 0.24)."""
    from scipy import ndimage

    ny, nx = slope.shape
    iy, ix = np.nonzero(ndimage.maximum_filter(slope, size=9) < most)
    x = extent[0] + ix * (extent[1] - extent[0]) / (nx - 1)
    y = extent[2] + iy * (extent[3] - extent[2]) / (ny - 1)
    inside = (x > extent[0] + 30) & (x < extent[1] - 30) & (y > extent[2] + 30) & (y < extent[3] - 30)
    x, y = x[inside], y[inside]
    d = np.hypot(x[:, None] - x[None, :], y[:, None] - y[None, :])
    i, j = np.unravel_index(int(np.argmax(d)), d.shape)
    return (round(float(x[i]), 3), round(float(y[i]), 3)), (round(float(x[j]), 3), round(float(y[j]), 3))


def value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    return repr(v)


def write_toml(name: str, description: str, extent, start, goal, costmap: dict, obs: list[dict], terrain=None) -> None:
    lines = [f'name = "{name}"', f'description = "{description}"', "", "[workspace]"]
    lines += [f"{k} = {v!r}" for k, v in zip(("xmin", "xmax", "ymin", "ymax"), extent, strict=True)]
    lines += ["", "[start]", f"x = {start[0]!r}", f"y = {start[1]!r}", f"theta = {round(start[2], 6)!r}"]
    lines += ["", "[goal]", f"x = {goal[0]!r}", f"y = {goal[1]!r}", "radius = 1.0"]
    lines += ["", "[objective]", "alpha = 0.1", "beta = 1.0", "phi_weight = 0.0"]
    lines += ["", "[robot]", "speed = 2.0", f"max_turn_rate = {TURN_RATE!r}", "ts = 0.1", "", "[costmap]"]
    lines += [f"{k} = {value(v)}" for k, v in costmap.items()]
    lines += ["", "[planner]", "deadline_s = 10.0", ""]
    if terrain:
        lines += ["[terrain]"] + [f"{k} = {value(v)}" for k, v in terrain.items()] + [""]
    for ob in obs:
        lines += ["[[obstacles]]"] + [f"{k} = {value(v)}" for k, v in ob.items()] + [""]
    (OUT / f"{name}.toml").write_text("\n".join(lines))


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    extent = (-500.0, 500.0, -500.0, 500.0)
    start, goal = (-480.0, -480.0, math.pi / 4), (480.0, 480.0)
    keep = [start[:2], goal]
    write_toml(
        "field-survey",
        "1 km x 1 km: GP of a 1 000 000-measurement drone survey (lawnmower lines 2 m apart) of a prior "
        "draw (sigma_l = 2 m), 40 buildings and ponds",
        extent,
        start,
        goal,
        {
            "source": "synthetic-survey",
            "n_sites": 1_000_000,
            "sites": "lawnmower",
            "site_spacing": 2.0,
            "sigma_f2": 1.0,
            "length_scale2": 4.0,
            "noise_var": 0.01,
            "seed": 0,
            "resolution": 0.5,
        },
        obstacles(2500, 40, extent, keep),
    )

    slope, elevation, dx, dy = slope_raster()
    z, s = elevation[:DEM_ROWS], slope[:DEM_ROWS]
    half_x = round((z.shape[1] - 1) * dx / DEM_SCALE_M / 2, 3)
    half_y = round((z.shape[0] - 1) * dy / DEM_SCALE_M / 2, 3)
    dem_extent = (-half_x, half_x, -half_y, half_y)
    np.save(OUT / "dem-slope.npy", s.astype(np.float32))
    np.save(OUT / "dem-elevation.npy", z.astype(np.float32))
    (sx, sy), dem_goal = gentle_ends(s, dem_extent)
    dem_start = (sx, sy, round(math.atan2(dem_goal[1] - sy, dem_goal[0] - sx), 6))
    write_toml(
        "field-dem",
        f"Jacksboro fault DEM (matplotlib sample data), slope of {z.shape[1]} x {z.shape[0]} cells, "
        f"1 m = {DEM_SCALE_M:.0f} m of terrain: 1 km of real relief, 30 buildings and ponds",
        dem_extent,
        dem_start,
        dem_goal,
        {"source": "raster", "file": "dem-slope.npy", "interpolation": "bilinear", "resolution": 0.5},
        obstacles(2501, 30, dem_extent, [dem_start[:2], dem_goal]),
        terrain={"file": "dem-elevation.npy", "scale": 1.0 / DEM_SCALE_M},
    )
    print(
        f"field-dem: {z.shape[1]} x {z.shape[0]} cells of {dx:.1f} m x {dy:.1f} m, elevations "
        f"{z.min():.0f}-{z.max():.0f} m, slope {s.min():.3f}-{s.max():.3f} m/m; workspace {dem_extent}"
    )


if __name__ == "__main__":
    main()
