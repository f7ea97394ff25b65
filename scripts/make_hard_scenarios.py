"""Regenerate the ``hard`` scenario set (planner/scenarios/hard/): problems where the turning limit binds.

Run once by hand (it also draws docs/hard-scenarios.png); the TOML files are the source of truth and are
committed. Every layout is drawn with a
fixed seed. The zones (1.5 m around every obstacle) are where no trajectory may go, so a passage between two
obstacles exists only where their surfaces are more than 3 m apart; the forests keep every pair between
3.3 m and a few metres apart, so the passages are only a few decimetres wider than the zones, while the
turning radius is v / omega = 1.28 m. The cost maps are GP prior draws like the paper's (sigma_f^2 = 1,
sigma_l^2 = 5 m^2, Sec. IV-D) on smaller fields.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parents[1] / "planner" / "scenarios" / "hard"
ZONE = 1.5
TURN_RATE = math.pi / 2 - 0.01  # rad/s, as every built-in scenario


def circle(x: float, y: float, r: float) -> dict:
    return {"type": "circle", "x": round(float(x), 3), "y": round(float(y), 3), "radius": round(float(r), 3)}


def rect(x: float, y: float, w: float, h: float, angle: float = 0.0) -> dict:
    return {
        "type": "rectangle",
        "x": round(float(x), 3),
        "y": round(float(y), 3),
        "width": round(float(w), 3),
        "height": round(float(h), 3),
        "angle": round(float(angle), 4),
    }


def forest(seed: int, n: int, half: float, radii: tuple[float, float], gap: float, keep: list) -> list[dict]:
    """Random sequential placement of ``n`` disks in [-half, half]^2 whose surfaces stay at least ``gap`` m
    apart (and from the border), and at least 4 m clear of the points in ``keep``."""
    rng = np.random.default_rng(seed)
    placed: list[tuple[float, float, float]] = []
    tries = 0
    while len(placed) < n and tries < 200_000:
        tries += 1
        r = rng.uniform(*radii)
        c = rng.uniform(-half + r + gap / 2, half - r - gap / 2, size=2)
        if any(math.hypot(c[0] - k[0], c[1] - k[1]) < r + ZONE + 2.5 for k in keep):
            continue
        if any(math.hypot(c[0] - x, c[1] - y) < r + q + gap for x, y, q in placed):
            continue
        placed.append((float(c[0]), float(c[1]), float(r)))
    if len(placed) < n:
        raise RuntimeError(f"forest seed {seed}: placed {len(placed)} of {n} disks")
    return [circle(*p) for p in placed]


def rotated_clutter(seed: int, n: int, half: float, gap: float, keep: list) -> list[dict]:
    """``n`` rotated rectangles whose bounding circles keep ``gap`` m between surfaces."""
    rng = np.random.default_rng(seed)
    placed: list[tuple[float, float, float, dict]] = []
    tries = 0
    while len(placed) < n and tries < 200_000:
        tries += 1
        w, h = rng.uniform(1.0, 4.0), rng.uniform(0.4, 1.2)
        reach = math.hypot(w, h) / 2
        c = rng.uniform(-half + reach + gap / 2, half - reach - gap / 2, size=2)
        if any(math.hypot(c[0] - k[0], c[1] - k[1]) < reach + ZONE + 2.5 for k in keep):
            continue
        if any(math.hypot(c[0] - x, c[1] - y) < reach + q + gap for x, y, q, _ in placed):
            continue
        placed.append((float(c[0]), float(c[1]), reach, rect(c[0], c[1], w, h, rng.uniform(0, math.pi))))
    if len(placed) < n:
        raise RuntimeError(f"clutter seed {seed}: placed {len(placed)} of {n} rectangles")
    return [p[3] for p in placed]


def maze(seed: int, cells: int, cell: float, wall: float) -> list[dict]:
    """A perfect maze of ``cells`` x ``cells`` square cells of ``cell`` m centred on the origin (a seeded
    depth-first search), as wall rectangles of thickness ``wall``; the outer border is the workspace's."""
    rng = np.random.default_rng(seed)
    open_east = np.zeros((cells, cells), bool)  # wall between (i, j) and (i + 1, j) removed
    open_north = np.zeros((cells, cells), bool)  # wall between (i, j) and (i, j + 1) removed
    seen = np.zeros((cells, cells), bool)
    stack = [(0, 0)]
    seen[0, 0] = True
    while stack:
        i, j = stack[-1]
        nbrs = [(i + di, j + dj) for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1))]
        nbrs = [(a, b) for a, b in nbrs if 0 <= a < cells and 0 <= b < cells and not seen[a, b]]
        if not nbrs:
            stack.pop()
            continue
        a, b = nbrs[rng.integers(len(nbrs))]
        if a != i:
            open_east[min(a, i), j] = True
        else:
            open_north[i, min(b, j)] = True
        seen[a, b] = True
        stack.append((a, b))
    x0 = -cells * cell / 2
    walls = []
    for i in range(cells - 1):  # vertical walls east of column i
        for j in range(cells):
            if not open_east[i, j]:
                walls.append(rect(x0 + (i + 1) * cell, x0 + (j + 0.5) * cell, wall, cell + wall))
    for i in range(cells):  # horizontal walls north of row j
        for j in range(cells - 1):
            if not open_north[i, j]:
                walls.append(rect(x0 + (i + 0.5) * cell, x0 + (j + 1) * cell, cell + wall, wall))
    return walls


def write(name: str, description: str, half, start, goal, cm: dict, obstacles: list[dict], extra="") -> None:
    """Write one scenario; ``half`` is the workspace's half side (m), or (half_x, half_y)."""
    hx, hy = (half, half) if isinstance(half, float) else half
    lines = [
        f'name = "{name}"',
        f'description = "{description}"',
        "",
        "[workspace]",
        f"xmin = {-hx!r}",
        f"xmax = {hx!r}",
        f"ymin = {-hy!r}",
        f"ymax = {hy!r}",
        "",
        "[start]",
        f"x = {float(start[0])!r}",
        f"y = {float(start[1])!r}",
        f"theta = {round(start[2], 6)!r}",
        "",
        "[goal]",
        f"x = {float(goal[0])!r}",
        f"y = {float(goal[1])!r}",
        "radius = 1.0",
        "",
        "[objective]",
        "alpha = 0.1",
        "beta = 1.0",
        "phi_weight = 0.0",
        "",
        "[robot]",
        "speed = 2.0",
        f"max_turn_rate = {TURN_RATE!r}",
        "ts = 0.1",
        "",
        "[zone]",
        f"radius = {ZONE}",
        "nu = 5.0",
        "",
        "[costmap]",
    ]
    lines += [f"{k} = {v!r}" if not isinstance(v, str) else f'{k} = "{v}"' for k, v in cm.items()]
    lines += ["", "[planner]", "deadline_s = 10.0", ""]
    if extra:
        lines += [extra.strip(), ""]
    for o in obstacles:
        lines.append("[[obstacles]]")
        lines += [f"{k} = {v!r}" if not isinstance(v, str) else f'{k} = "{v}"' for k, v in o.items()]
        lines.append("")
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"{name}.toml").write_text("\n".join(lines))


def gp(seed: int, l2: float = 5.0) -> dict:
    return {
        "source": "gp-prior",
        "sigma_f2": 1.0,
        "length_scale2": l2,
        "noise_var": 0.0001,
        "seed": seed,
        "site_spacing": 1.0,
        "resolution": 0.1,
    }


def main() -> None:
    # forests: passages 0.3-1.5 m wider than the two zones
    s, g = (-22.0, -22.0, math.pi / 4), (22.0, 22.0)
    obs = forest(501, 40, 25.0, (0.5, 1.5), 3.3, [s, g])
    write("hard-forest-40", "40 trees 3.3 m or more apart on a paper-like GP map", 25.0, s, g, gp(601), obs)

    s, g = (-33.0, 0.0, 0.0), (33.0, 0.0)
    obs = forest(502, 150, 36.0, (0.3, 0.8), 3.3, [s, g])
    write("hard-forest-150", "150 trees 3.3 m or more apart on a paper-like GP map", 36.0, s, g, gp(602), obs)

    # a pocket: a U of walls open towards the goal; the start inside faces its closed end
    s, g = (-12.0, 0.0, math.pi), (20.0, 0.0)
    inner = 3.6 + 2 * ZONE  # 3.6 m of free width: a U-turn (2.56 m) must first swing out to one side
    pocket = [
        rect(-13.0, inner / 2 + 0.25, 8.0, 0.5),
        rect(-13.0, -inner / 2 - 0.25, 8.0, 0.5),
        rect(-17.25, 0.0, 0.5, inner + 1.0),
    ]
    obs = pocket + forest(503, 12, 25.0, (0.5, 1.2), 3.4, [s, g, (-13.0, 0.0), (-13, 5), (-13, -5), (-17, 0)])
    obs = [o for o in obs if o["type"] == "rectangle" or not (-19.5 < o["x"] < -6.5 and abs(o["y"]) < 7.5)]
    write("hard-pocket", "start inside a pocket facing its closed end, away from the goal", 25.0, s, g, gp(603), obs)

    # a slalom: seven staggered walls 6 m apart from alternate borders; the lanes between two walls' zones are
    # 2.4 m wide (less than a U-turn's 2.56 m) and the gap past each wall's end 3.4 m
    s, g = (-22.0, 0.0, 0.0), (22.0, 0.0)
    walls = []
    length = 50.0 - 0.25 - 3.4 - ZONE
    for k, x in enumerate(np.linspace(-18.0, 18.0, 7)):
        side = 1 if k % 2 == 0 else -1
        walls.append(rect(x, side * (25.0 - length / 2), 0.6, length))
    write("hard-slalom", "seven staggered walls 6 m apart: a U-turn round every wall", 25.0, s, g, gp(604), walls)

    # a long corridor with bends: walls 3.6 m of free width apart, turning 45 degrees twice
    s, g = (-32.0, -16.0, 0.0), (32.0, 16.0)
    half_gap = (3.6 + 2 * ZONE) / 2 + 0.25
    corridor = []
    pts = [(-36.0, -16.0), (-8.0, -16.0), (8.0, 16.0), (36.0, 16.0)]
    for (x0, y0), (x1, y1) in zip(pts[:-1], pts[1:], strict=True):
        ang = math.atan2(y1 - y0, x1 - x0)
        length = math.hypot(x1 - x0, y1 - y0)
        nx, ny = -math.sin(ang), math.cos(ang)
        for side in (1, -1):
            cx, cy = (x0 + x1) / 2 + side * half_gap * nx, (y0 + y1) / 2 + side * half_gap * ny
            corridor.append(rect(cx, cy, length + 2.0, 0.5, ang))
    write(
        "hard-corridor", "a long corridor, 3.6 m wide between the zones, with two bends", 36.0, s, g, gp(605), corridor
    )

    # a maze: 6 x 6 cells of 7 m, so 3.6 m of free width between the zones of two walls
    cells, cell = 6, 7.0
    half = cells * cell / 2
    s, g = (-half + cell / 2, -half + cell / 2, math.pi / 2), (half - cell / 2, half - cell / 2)
    write("hard-maze", "a 6 x 6 perfect maze of 7 m cells", half, s, g, gp(606), maze(506, cells, cell, 0.4))

    # the goal right behind a wall the start faces
    s, g = (-4.0, 0.0, 0.0), (4.0, 0.0)
    wall = [rect(0.0, 0.0, 0.6, 30.0)]
    obs = wall + forest(507, 14, 25.0, (0.5, 1.2), 3.4, [s, g, (0, 16), (0, -16), (0, 8), (0, -8), (0, 0)])
    obs = [o for o in obs if o["type"] == "rectangle" or abs(o["x"]) > 3.5]
    write("hard-behind-wall", "the goal 8 m away behind a 30 m wall the start faces", 25.0, s, g, gp(607), obs)

    # rotated rectangles in clutter, start facing away from the goal
    s, g = (-20.0, 18.0, -math.pi / 2), (20.0, -18.0)
    obs = rotated_clutter(508, 45, 25.0, 3.3, [s, g])
    write("hard-rotated", "45 rotated rectangles 3.3 m or more apart", 25.0, s, g, gp(608), obs)

    # clutter on the terrain set's DEM: slope cost, the heightfield under the robot
    s, g = (-40.0, -40.0, math.pi / 4), (40.0, 40.0)
    obs = forest(509, 70, 44.7, (0.6, 2.0), 3.3, [s, g])
    cm = {"source": "raster", "file": "../terrain/slope.npy", "interpolation": "bilinear", "resolution": 0.05}
    terrain = '[terrain]\nfile = "../terrain/elevation.npy"\nscale = 0.006666666666666667'
    write(
        "hard-terrain",
        "70 trees 3.3 m or more apart on the terrain set's slope map and heightfield",
        (44.891, 44.789),
        s,
        g,
        cm,
        obs,
        extra=terrain,
    )


def figure(path: Path) -> None:
    """docs/hard-scenarios.png: every hard scenario's cost map, obstacles (black), zones (grey), the start
    pose (white arrow), the goal disk and the lattice A* reference plan (white)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from planner.methods.budget import Budget
    from planner.model.scenario import load_scenario, scenario_sets
    from planner.planners import make_planner

    names = scenario_sets()["hard"]
    cols = 3
    fig, axes = plt.subplots((len(names) + cols - 1) // cols, cols, figsize=(12, 4.2 * ((len(names) + 2) // 3)))
    for ax, name in zip(axes.flat, names, strict=False):
        sc = load_scenario(name)
        ws = sc.workspace
        gx, gy = np.meshgrid(np.linspace(ws.xmin, ws.xmax, 600), np.linspace(ws.ymin, ws.ymax, 600))
        ax.contourf(gx, gy, sc.objective.running_cost_xy(gx, gy), levels=12, cmap="jet", alpha=0.75)
        d = sc.world.signed_distance_xy(gx, gy)
        ax.contourf(gx, gy, (d <= sc.world.zone_radius).astype(float), levels=[0.5, 1.5], colors=["0.55"], alpha=0.7)
        ax.contourf(gx, gy, (d <= 0).astype(float), levels=[0.5, 1.5], colors=["k"])
        result = make_planner("lattice-astar").plan(sc, np.random.default_rng(0), Budget(None))
        if result.success:
            states = sc.car.rollout(np.asarray(sc.start), result.controls)[0]
            ax.plot(states[:, 0], states[:, 1], "w-", lw=1.4)
        x0, y0, th = sc.start
        ax.arrow(x0, y0, 2.5 * np.cos(th), 2.5 * np.sin(th), width=0.35, color="w", ec="k", lw=0.5)
        ax.add_patch(plt.Circle(sc.goal, sc.goal_radius, fill=False, color="w", lw=2))
        ax.set_aspect("equal")
        ax.set_xlim(ws.xmin, ws.xmax)
        ax.set_ylim(ws.ymin, ws.ymax)
        ax.set_title(f"{name}: {len(sc.world.obstacles)} obstacles, J = {result.cost:.2f}", fontsize=9)
        ax.tick_params(labelsize=7)
    for ax in axes.flat[len(names) :]:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=80)


if __name__ == "__main__":
    main()
    figure(Path(__file__).resolve().parents[1] / "docs" / "hard-scenarios.png")
