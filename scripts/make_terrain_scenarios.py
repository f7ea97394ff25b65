"""Regenerate the built-in real-data scenario set ``terrain`` (planner/scenarios/terrain/).

Run once by hand (needs matplotlib, a runtime dependency, for its sample data); the TOML and data files
are the source of truth and are committed. Deterministic: same files on every run.

The data: matplotlib's ``jacksboro_fault_dem.npz``, a 3-arc-second digital elevation model (344 x 403
cells, elevations 236-1076 m) of the Jacksboro fault, Tennessee, near 36.6 N, 84.2 W. A cell spans
3" of latitude and longitude: 92.7 m north-south and 74.4 m east-west at that latitude. Its rows run
from north to south; here row 0 is the southern edge, as ``grid[iy, ix]`` with iy = 0 at y_min.

The cost: the terrain slope |grad z| (rise over run, m/m), by central differences in real metres on
the whole model, then cut to a window of 182 x 146 cells (13.5 km x 13.4 km) holding the fault's
escarpments, the dissected plateau west of them and the flat valley between them. C_map is that slope
normalised to [0, 1] over the workspace: the robot pays for steep ground whichever way it crosses it
(the cost map is isotropic).

The scale: one metre of workspace stands for 150 m of terrain (a 1:150 model), the same in x and y; a
DEM cell is 0.496 m x 0.618 m of workspace and the window spans 89.8 m x 89.6 m, the paper's 90 m
workspace. The robot's 2 m/s is then 300 m/s over the real ground: the scenario is about where to cross
the terrain, not about a real vehicle's speed on it.

The surveys: measurements of the slope at uniformly random points of the workspace (seeded), each the
true surface (the raster's bilinear interpolation) plus Gaussian noise of standard deviation 0.03 m/m
(1.7 degrees), stored as float32 ``x, y, value`` in ``.npz`` files: 50 000 uniformly spread over the
workspace (dense; the scalable GP), and 500 along six straight tracks, three north-south at
x = -30, 0, 30 m and three east-west at y = -30, 0, 30 m (sparse, the survey a ground robot makes along
trails; the exact GP, with and without the risk term: between the tracks the data say little).

The node grids: 0.05 m for the slope raster and the dense survey's map (its fitted length scale, about
0.8 m, needs it for the bilinear grid to stay within 1e-3 of the GP; the raster's own kinks, every
0.5-0.6 m, still leave up to 0.015 between the raster's bilinear surface and its resampling), 0.1 m for
the smooth maps of the sparse survey.

The elevation: the DEM's own elevations on the same window and nodes, ``elevation.npy`` (float32, metres of
real terrain, grid[iy, ix] with iy = 0 south), referenced by every scenario's ``[terrain]`` table with
``scale = 1/150`` (the vertical scale of x and y, so the slopes the simulated robot climbs are the real ones);
the planner never reads it, the MuJoCo arena drives the robot on it (sim.execution.arena).

Scenarios, all with the same start and goal across the window:

- ``terrain-slope``: the true slope raster used as-is (bilinear): the reference map;
- ``terrain-survey``: the 50 000-measurement survey, GP regression with learned hyperparameters;
- ``terrain-sparse``: the 500-measurement survey, posterior mean;
- ``terrain-sparse-risk``: the same survey, posterior mean + 2 posterior standard deviations.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parents[1] / "planner" / "scenarios" / "terrain"
SCALE_M = 150.0  # metres of terrain per metre of workspace
WINDOW = (150, 110, 182, 146)  # first column, first row (from the south), columns, rows
NOISE_SD = 0.03  # m/m, survey measurement noise
START = (-40.0, -40.0, math.pi / 4)
GOAL = (40.0, 40.0)
TRACKS = np.array([-30.0, 0.0, 30.0])  # m, the sparse survey's tracks


def slope_raster() -> tuple[np.ndarray, np.ndarray, float, float]:
    """The whole model's slope (m/m) and elevation (m) rasters (grid[iy, ix], iy = 0 south) and its cell
    sizes dx (east-west) and dy (north-south) in m."""
    from matplotlib import cbook

    dem = cbook.get_sample_data("jacksboro_fault_dem.npz")
    z = np.asarray(dem["elevation"], dtype=float)[::-1]  # row 0 = the southern edge
    lat = math.radians((float(dem["ymin"]) + float(dem["ymax"])) / 2)
    dy = 111_200.0 * float(dem["dy"])  # m per cell, north-south (the matplotlib hillshading example's)
    dx = 111_200.0 * float(dem["dx"]) * math.cos(lat)  # m per cell, east-west
    gy, gx = np.gradient(z, dy, dx)
    return np.hypot(gx, gy), z, dx, dy


def slope_window() -> tuple[np.ndarray, tuple[float, float, float, float], dict]:
    """The slope raster of the window (grid[iy, ix], iy = 0 south), its workspace extent and provenance (with
    ``info["elevation"]``, the window's elevations in m on the same nodes)."""
    slope, z, dx, dy = slope_raster()
    c0, r0, nc, nr = WINDOW
    win = slope[r0 : r0 + nr, c0 : c0 + nc]
    half_x = (nc - 1) * dx / SCALE_M / 2
    half_y = (nr - 1) * dy / SCALE_M / 2
    extent = (-round(half_x, 3), round(half_x, 3), -round(half_y, 3), round(half_y, 3))
    info = {
        "dx": dx,
        "dy": dy,
        "elev": (float(z.min()), float(z.max())),
        "shape": z.shape,
        "slope_range": (float(win.min()), float(win.max())),
        "elevation": z[r0 : r0 + nr, c0 : c0 + nc],
    }
    return win, extent, info


def survey(raster: np.ndarray, extent, n: int, seed: int) -> dict[str, np.ndarray]:
    """n noisy measurements of the raster's bilinear surface at uniform random points (float32)."""
    from planner.maps.costmap import CostMap

    rng = np.random.default_rng(seed)
    x = rng.uniform(extent[0], extent[1], n)
    y = rng.uniform(extent[2], extent[3], n)
    truth = CostMap(raster.astype(float), extent)(np.column_stack([x, y]))
    value = truth + NOISE_SD * rng.standard_normal(n)
    return {"x": x.astype(np.float32), "y": y.astype(np.float32), "value": value.astype(np.float32)}


def track_survey(raster: np.ndarray, extent, n: int, seed: int) -> dict[str, np.ndarray]:
    """n noisy measurements along six straight tracks: three north-south (x = -30, 0, 30 m) and three
    east-west (y = -30, 0, 30 m), uniformly spread along them with 0.3 m of sideways scatter (float32)."""
    from planner.maps.costmap import CostMap

    rng = np.random.default_rng(seed)
    track = rng.integers(0, 6, n)
    along = rng.uniform(0.0, 1.0, n)
    side = TRACKS[track % 3] + 0.3 * rng.standard_normal(n)
    ns = track < 3  # north-south tracks: x fixed
    x = np.where(ns, side, extent[0] + along * (extent[1] - extent[0]))
    y = np.where(ns, extent[2] + along * (extent[3] - extent[2]), side)
    x = np.clip(x, extent[0], extent[1])
    y = np.clip(y, extent[2], extent[3])
    truth = CostMap(raster.astype(float), extent)(np.column_stack([x, y]))
    value = truth + NOISE_SD * rng.standard_normal(n)
    return {"x": x.astype(np.float32), "y": y.astype(np.float32), "value": value.astype(np.float32)}


def write_toml(name: str, description: str, extent, costmap: dict) -> None:
    lines = [
        f'name = "{name}"',
        f'description = "{description}"',
        "",
        "[workspace]",
        f"xmin = {extent[0]}",
        f"xmax = {extent[1]}",
        f"ymin = {extent[2]}",
        f"ymax = {extent[3]}",
        "",
        "[start]",
        f"x = {START[0]}",
        f"y = {START[1]}",
        f"theta = {round(START[2], 6)}",
        "",
        "[goal]",
        f"x = {GOAL[0]}",
        f"y = {GOAL[1]}",
        "radius = 1.0",
        "",
        "[objective]",
        "alpha = 0.1",
        "beta = 1.0",
        "phi_weight = 0.0",
        "",
        "[robot]",
        "speed = 2.0",
        f"max_turn_rate = {math.pi / 2 - 0.01!r}",
        "ts = 0.1",
        "",
        "[costmap]",
    ]
    for k, v in costmap.items():
        lines.append(f'{k} = "{v}"' if isinstance(v, str) else f"{k} = {v!r}")
    lines += ["", "[planner]", "deadline_s = 10.0", ""]
    lines += ["[terrain]", 'file = "elevation.npy"', f"scale = {1.0 / SCALE_M!r}", ""]
    (OUT / f"{name}.toml").write_text("\n".join(lines))


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    raster, extent, info = slope_window()
    np.save(OUT / "slope.npy", raster.astype(np.float32))
    np.save(OUT / "elevation.npy", info["elevation"].astype(np.float32))
    np.savez(OUT / "survey-50k.npz", **survey(raster, extent, 50_000, seed=1600))
    np.savez(OUT / "survey-500.npz", **track_survey(raster, extent, 500, seed=1601))
    where = (
        f"Jacksboro fault DEM (matplotlib sample data), slope of a {WINDOW[2]} x {WINDOW[3]}-cell window, "
        f"1 m = {SCALE_M:.0f} m of terrain"
    )
    write_toml(
        "terrain-slope",
        f"{where}: the true slope raster (bilinear)",
        extent,
        {"source": "raster", "file": "slope.npy", "interpolation": "bilinear", "resolution": 0.05},
    )
    write_toml(
        "terrain-survey",
        f"{where}: GP of 50 000 noisy slope measurements",
        extent,
        {"source": "measurements", "file": "survey-50k.npz", "seed": 0, "resolution": 0.05},
    )
    tracks = "GP of 500 noisy slope measurements along 6 tracks"
    write_toml(
        "terrain-sparse",
        f"{where}: {tracks} (posterior mean)",
        extent,
        {"source": "measurements", "file": "survey-500.npz", "seed": 0, "resolution": 0.1},
    )
    write_toml(
        "terrain-sparse-risk",
        f"{where}: {tracks}, mean + 2 sd",
        extent,
        {"source": "measurements", "file": "survey-500.npz", "seed": 0, "resolution": 0.1, "risk_kappa": 2.0},
    )
    print(
        f"DEM {info['shape']} cells of {info['dx']:.1f} m x {info['dy']:.1f} m, elevations "
        f"{info['elev'][0]:.0f}-{info['elev'][1]:.0f} m; window slope {info['slope_range'][0]:.3f}-"
        f"{info['slope_range'][1]:.3f} m/m; workspace {extent}"
    )


if __name__ == "__main__":
    main()
