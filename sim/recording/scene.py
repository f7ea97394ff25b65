"""The static scene, logged once: the workspace, the obstacles and their soft-obstacle zones, start and goal,
the cost map with its colour scale, and the axes in m (entities under /world; see docs/recording.md).

Rerun has no colour-bar widget and a grid map's tooltip gives a cell's column and row, not a position in m:
a labelled scale strip beside the map, an invisible plane over it (its tooltip adds the position) and tick
labels along the map's edges stand in.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import rerun as rr

from planner.maps.costmap import CostMap
from planner.model.scenario import Scenario
from planner.model.world import CircleObstacle, RectObstacle
from sim.recording.geometry import Layout, circle, rounded_rect, xyz, yaw_quat
from sim.recording.style import COLORS, OBSTACLE_HEIGHT_M, Z, ui

__all__ = ["COLORBAR_ROWS", "DETAIL_ABOVE_M", "MAX_MAP_CELLS", "log_scene", "nice_ticks"]

COLORBAR_ROWS = 128
MAX_MAP_CELLS = 512  # per side of the displayed cost map: finer than the screen, and a bounded file size
DETAIL_ABOVE_M = (
    1.0  # m: a displayed cell coarser than this (a 1 km map's 2 m) gets full-resolution tiles along the paths
)
DETAIL_TILE_NODES = 256  # nodes per side of a full-resolution tile
DETAIL_REACH_M = 20.0  # m: the tiles within this distance of a path are logged


def log_scene(
    rec: rr.RecordingStream, scenario: Scenario, lay: Layout, paths: Sequence[np.ndarray] = ()
) -> dict[str, Any]:
    """Log the static scene of ``scenario``; returns what the map legend says about the cost map (its value
    range, whether the cells hold C_map itself, the displayed cells and the extent). ``paths`` ((N, 2+)
    positions in m: the plan, the simulated run) get the map's own nodes around them where the displayed
    map is coarser than :data:`DETAIL_ABOVE_M` (:func:`_log_costmap_detail`)."""
    _log_world(rec, scenario, lay)
    _log_axes(rec, lay)
    legend = _log_costmap(rec, scenario.costmap, lay)
    if max(legend["hx"], legend["hy"]) > DETAIL_ABOVE_M and len(paths):
        legend["detail_tiles"] = _log_costmap_detail(rec, scenario.costmap, legend, paths)
    return legend


def _log_world(rec: rr.RecordingStream, scenario: Scenario, lay: Layout) -> None:
    """The frame, the workspace outline, the obstacles and their zones, start and goal with their labels."""
    rec.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    ws = scenario.workspace
    rect = np.array(
        [[ws.xmin, ws.ymin], [ws.xmax, ws.ymin], [ws.xmax, ws.ymax], [ws.xmin, ws.ymax], [ws.xmin, ws.ymin]]
    )
    rec.log(
        "/world/workspace",
        rr.LineStrips3D([xyz(rect, Z["zone"])], colors=[COLORS["workspace"]], radii=ui("workspace")),
        static=True,
    )

    circles = [o for o in scenario.world.obstacles if isinstance(o, CircleObstacle)]
    rects = [o for o in scenario.world.obstacles if isinstance(o, RectObstacle)]
    zr = float(scenario.world.zone_radius)
    if circles:
        rec.log(
            "/world/obstacles/circles",
            rr.Cylinders3D(
                lengths=[OBSTACLE_HEIGHT_M] * len(circles),
                radii=[o.radius for o in circles],
                centers=[[o.cx, o.cy, OBSTACLE_HEIGHT_M / 2] for o in circles],
                colors=[COLORS["obstacle"]],
                fill_mode="solid",
            ),
            static=True,
        )
    if rects:
        rec.log(
            "/world/obstacles/rectangles",
            rr.Boxes3D(
                half_sizes=[[o.half_x, o.half_y, OBSTACLE_HEIGHT_M / 2] for o in rects],
                centers=[[o.cx, o.cy, OBSTACLE_HEIGHT_M / 2] for o in rects],
                quaternions=yaw_quat(np.array([o.angle for o in rects])),
                colors=[COLORS["obstacle"]],
                fill_mode="solid",
            ),
            static=True,
        )
    zones = [circle(o.cx, o.cy, o.radius + zr, Z["zone"]) for o in circles]
    zones += [rounded_rect(o, zr, Z["zone"]) for o in rects]
    if zones:
        rec.log(
            "/world/obstacles/zones", rr.LineStrips3D(zones, colors=[COLORS["zone"]], radii=ui("zone")), static=True
        )

    sx, sy, sth = (float(v) for v in scenario.start)
    zm = Z["marker"]
    rec.log(
        "/world/start",
        rr.Points3D([[sx, sy, zm]], colors=[COLORS["start"]], radii=ui("marker")),
        rr.Arrows3D(
            origins=[[sx, sy, zm]],
            vectors=[[lay.arrow_length * math.cos(sth), lay.arrow_length * math.sin(sth), 0.0]],
            colors=[COLORS["start"]],
            radii=ui("start_arrow"),
        ),
        static=True,
    )
    gx, gy = (float(v) for v in scenario.goal)
    rec.log(
        "/world/goal",
        rr.LineStrips3D([circle(gx, gy, float(scenario.goal_radius), zm)], colors=[COLORS["goal"]], radii=ui("goal")),
        rr.Points3D([[gx, gy, zm]], colors=[COLORS["goal"]], radii=ui("goal_centre")),
        static=True,
    )
    # Labels sit below their markers (the viewer draws a label under its anchor point), not on them.
    d = lay.label_offset
    rec.log(
        "/world/labels",
        rr.Points3D(
            [[sx, sy - d, zm], [gx, gy - d, zm]],
            colors=[COLORS["start_label"], COLORS["goal_label"]],
            radii=0.0,
            labels=["start", "goal"],
            show_labels=True,
        ),
        static=True,
    )


def _log_axes(rec: rr.RecordingStream, lay: Layout) -> None:
    """Tick marks and labels in m along the bottom (x) and left (y) edges of the workspace."""
    tick = 0.012 * lay.size
    strips, anchors, labels = [], [], []
    for x in nice_ticks(lay.xmin, lay.xmax):
        strips.append(xyz(np.array([[x, lay.ymin], [x, lay.ymin - tick]]), Z["zone"]))
        anchors.append([x, lay.ymin - 1.6 * tick, Z["zone"]])
        labels.append(_fmt_tick(x))
    for y in nice_ticks(lay.ymin, lay.ymax):
        strips.append(xyz(np.array([[lay.xmin, y], [lay.xmin - tick, y]]), Z["zone"]))
        anchors.append([lay.xmin - 4.5 * tick, y + 0.9 * tick, Z["zone"]])
        labels.append(_fmt_tick(y))
    anchors.append([(lay.xmin + lay.xmax) / 2, lay.ymin - 5.5 * tick, Z["zone"]])
    labels.append("x (m)")
    anchors.append([lay.xmin - 4.5 * tick, lay.ymax + 3.0 * tick, Z["zone"]])
    labels.append("y (m)")
    _log_ticks(rec, "/world/legend/axes", strips, anchors, labels)


def _log_ticks(rec: rr.RecordingStream, entity: str, strips: list, anchors: list, labels: list[str]) -> None:
    """Tick marks (line strips) and their labels (text at the anchor points), static."""
    rec.log(
        entity,
        rr.LineStrips3D(strips, colors=[COLORS["axes"]], radii=ui("tick")),
        rr.Points3D(anchors, colors=[COLORS["axes"]], radii=0.0, labels=labels, show_labels=True),
        static=True,
    )


def _display_grid(cmap: CostMap) -> tuple[np.ndarray, float, float]:
    """The map as the GridMap shows it: (grid[iy, ix] with iy = 0 at y_min, h_x, h_y) on square cells, at most
    :data:`MAX_MAP_CELLS` per side. Every k-th node of the cost map when that fits exactly, else the map's own
    bilinear interpolation at the display nodes, so a hovered cell value is C_map at that cell's centre."""
    grid = np.asarray(cmap.grid, dtype=float)
    ny, nx = grid.shape
    xmin, xmax, ymin, ymax = cmap.extent
    hx, hy = (xmax - xmin) / (nx - 1), (ymax - ymin) / (ny - 1)
    stride = max(1, math.ceil((max(nx, ny) - 1) / (MAX_MAP_CELLS - 1)))
    if abs(hx - hy) <= 1e-3 * max(hx, hy) and (nx - 1) % stride == 0 and (ny - 1) % stride == 0:
        return grid[::stride, ::stride], hx * stride, hy * stride
    h = max(min(hx, hy), max(xmax - xmin, ymax - ymin) / (MAX_MAP_CELLS - 1))
    xs = np.linspace(xmin, xmax, int(round((xmax - xmin) / h)) + 1)
    ys = np.linspace(ymin, ymax, int(round((ymax - ymin) / h)) + 1)
    gx, gy = np.meshgrid(xs, ys)
    return (
        np.asarray(cmap.values_xy(gx, gy), dtype=float),
        (xmax - xmin) / (len(xs) - 1),
        (ymax - ymin) / (len(ys) - 1),
    )


def _log_costmap(rec: rr.RecordingStream, cmap: CostMap, lay: Layout) -> dict[str, Any]:
    """The cost map and its colour scale; returns what the legend says about them."""
    grid, hx, hy = _display_grid(cmap)
    ny, nx = grid.shape
    xmin, xmax, ymin, ymax = cmap.extent
    lo, hi = cmap.value_range
    # The viewer maps F32 cells through the colormap over [0, 1] and shows the cell value on hover: log C_map
    # itself when it fits, so hovering reads the cost; otherwise stretch the range to [0, 1].
    raw = lo >= 0.0 and hi <= 1.0
    span = hi - lo if hi > lo else 1.0
    shown = grid if raw else (grid - lo) / span
    d_lo, d_hi = (0.0, 1.0) if raw else (lo, hi)
    rec.log(
        "/world/costmap",
        rr.GridMap(
            data=np.ascontiguousarray(shown[::-1], dtype=np.float32).tobytes(),  # row 0 is drawn at the top
            format=rr.components.ImageFormat(width=nx, height=ny, color_model="L", channel_datatype="F32"),
            cell_size=hx,
            translation=[xmin - hx / 2, ymin - hy / 2, 0.0],
            colormap="Viridis",
        ),
        static=True,
    )
    rec.log(
        "/world/costmap",
        rr.AnyValues(
            value_min=lo,
            value_max=hi,
            nx=nx,
            ny=ny,
            hx=hx,
            hy=hy,
            extent=np.array([xmin, xmax, ymin, ymax]),
            display="raw" if raw else "normalised",
            rows="top_down",
        ),
        static=True,
    )

    # An invisible plane over the map: hovering the map then also shows the position in m (the GridMap's own
    # tooltip gives the cell's column and row).
    rec.log(
        "/world/hover_plane",
        rr.Boxes3D(
            centers=[[(xmin + xmax) / 2, (ymin + ymax) / 2, 0.005]],
            half_sizes=[[(xmax - xmin) / 2, (ymax - ymin) / 2, 0.001]],
            colors=[[0, 0, 0, 0]],
            fill_mode="solid",
        ),
        static=True,
    )

    # Colour scale: a strip of the same colormap, bottom = d_lo, top = d_hi, with labelled ticks.
    x0, x1 = lay.bar_x
    height = ymax - ymin
    cell = height / COLORBAR_ROWS
    ncol = max(1, int(round((x1 - x0) / cell)))
    frac = np.linspace(0.0, 1.0, COLORBAR_ROWS)[::-1]  # top row first
    strip = np.repeat(frac[:, None], ncol, axis=1).astype(np.float32)
    rec.log(
        "/world/legend/colorbar",
        rr.GridMap(
            data=np.ascontiguousarray(strip).tobytes(),
            format=rr.components.ImageFormat(width=ncol, height=COLORBAR_ROWS, color_model="L", channel_datatype="F32"),
            cell_size=cell,
            translation=[x0, ymin, 0.0],
            colormap="Viridis",
        ),
        static=True,
    )
    right = x0 + ncol * cell
    tick = 0.012 * lay.size
    ticks = nice_ticks(d_lo, d_hi)
    strips, anchors, labels = [], [], []
    for v in ticks:
        f = (v - d_lo) / (d_hi - d_lo) if d_hi > d_lo else 0.0
        y = ymin + 0.5 * cell + f * (height - cell)  # row centres run from ymin + cell/2 to ymax - cell/2
        strips.append(xyz(np.array([[right, y], [right + tick, y]]), Z["zone"]))
        anchors.append([right + 3.2 * tick, y + 0.9 * tick, Z["zone"]])
        labels.append(f"{v:.3g}")
    anchors.append([(x0 + right) / 2, ymax + 3.0 * tick, Z["zone"]])
    labels.append("C_map")
    _log_ticks(rec, "/world/legend/colorbar_ticks", strips, anchors, labels)
    return {"lo": lo, "hi": hi, "raw": raw, "nx": nx, "ny": ny, "hx": hx, "hy": hy, "extent": (xmin, xmax, ymin, ymax)}


def _log_costmap_detail(
    rec: rr.RecordingStream, cmap: CostMap, legend: dict[str, Any], paths: Sequence[np.ndarray]
) -> int:
    """The cost map's own nodes in tiles of :data:`DETAIL_TILE_NODES` a side wherever a path passes within
    :data:`DETAIL_REACH_M`, drawn just above the coarse map in the same colours (``/world/costmap/detail/
    <row>_<col>``), so the ground the robot drove over reads at full resolution while the recording stays
    small (a 1.4 km path over a 1 km map at 0.5 m: about 25 tiles of 128 m, 6 MB). Returns the tile count."""
    grid = np.asarray(cmap.grid)
    ny, nx = grid.shape
    xmin, xmax, ymin, ymax = cmap.extent
    hx, hy = (xmax - xmin) / (nx - 1), (ymax - ymin) / (ny - 1)
    t = DETAIL_TILE_NODES
    pts = np.concatenate([np.asarray(p, dtype=float)[:, :2] for p in paths if len(p)])
    reach_x, reach_y = DETAIL_REACH_M / hx, DETAIL_REACH_M / hy
    fx, fy = (pts[:, 0] - xmin) / hx, (pts[:, 1] - ymin) / hy
    tiles: set[tuple[int, int]] = set()
    for dx in (-reach_x, 0.0, reach_x):  # the tiles of the points and of their reach on either side
        for dy in (-reach_y, 0.0, reach_y):
            cols = np.clip(((fx + dx) // t).astype(int), 0, (nx - 1) // t)
            rows = np.clip(((fy + dy) // t).astype(int), 0, (ny - 1) // t)
            tiles.update(zip(rows.tolist(), cols.tolist(), strict=True))
    lo, hi = legend["lo"], legend["hi"]
    span = hi - lo if hi > lo else 1.0
    for r, c in sorted(tiles):
        block = grid[r * t : min(ny, (r + 1) * t + 1), c * t : min(nx, (c + 1) * t + 1)]  # shares its edge nodes
        shown = block if legend["raw"] else (block - lo) / span
        h, w = block.shape
        rec.log(
            f"/world/costmap/detail/{r}_{c}",
            rr.GridMap(
                data=np.ascontiguousarray(shown[::-1], dtype=np.float32).tobytes(),
                format=rr.components.ImageFormat(width=w, height=h, color_model="L", channel_datatype="F32"),
                cell_size=hx,
                translation=[xmin + c * t * hx - hx / 2, ymin + r * t * hy - hy / 2, 0.2 * Z["zone"]],
                colormap="Viridis",
            ),
            static=True,
        )
    return len(tiles)


def nice_ticks(lo: float, hi: float, n: int = 5) -> np.ndarray:
    """Round tick values (multiples of 1, 2, 2.5 or 5 times a power of ten) in [lo, hi], as close to ``n`` of
    them as those steps allow (the coarser step on a tie)."""
    span = hi - lo
    if not (span > 0 and math.isfinite(span)):
        return np.array([lo])
    mag = 10.0 ** math.floor(math.log10(span / max(n - 1, 1)))
    best = None
    for step in (m * mag for m in (0.5, 1, 2, 2.5, 5, 10, 20)):
        first = math.ceil(lo / step - 1e-9) * step
        ticks = np.arange(first, hi + 1e-9 * span, step)
        score = abs(len(ticks) - n)
        if best is None or score <= best[0]:
            best = (score, ticks)
    return np.round(best[1], 12)


def _fmt_tick(v: float) -> str:
    return f"{v:.10g}" if abs(v) >= 1e-12 else "0"
