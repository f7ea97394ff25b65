"""Write one Rerun recording (``.rrd``) per planning / simulation run, with a blueprint that reads right.

Only this module and :mod:`sim.recording.logs` import ``rerun``. A recording is written to a temporary name in the
target folder and renamed once it is complete and re-readable, so a failure or Ctrl-C never leaves a
truncated file under the final name.

Entity hierarchy (all lengths in m, angles in rad, times in s; ``[S]`` = static, logged once;
``[plan_step]`` / ``[plan_time]`` / ``[sim_time]`` = the timeline the data is on; a row on several timelines
exists only on those, so nothing of the robot or of the final paths shows on a timeline before it exists)::

    /info/meta                      [S] TextDocument, JSON: format, format_version, scenario, planner, seed,
                                        created_utc, result ("success" / "failure" / "unknown"),
                                        mode, has_plan, has_sim, has_protocol
    /info/scenario                  [S] TextDocument, the scenario as TOML (Scenario.to_toml())
    /info/planner                   [S] TextDocument, JSON: planner name, parameters, stats
    /info/params                    [S] TextDocument, JSON: the run parameters passed in (CLI options)
    /info/robot                     [S] TextDocument, JSON: robot parameters from models/diffdrive.xml
    /info/legend                    [S] TextDocument, Markdown: colours of the map view, the colour scale,
                                        what hovering shows
    /info/summary                   [S] TextDocument, JSON: the summary dict (what ``--json`` prints)
    /info/summary_text              [S] TextDocument, Markdown: the same summary, rounded, for reading
    /world                          [S] ViewCoordinates RIGHT_HAND_Z_UP (x east, y north, z up)
    /world/costmap                  [S] GridMap, F32 "L", Viridis over [0, 1]: one cell per displayed node
                                        (cell centred on the node; every k-th cost-map node, at most
                                        MAX_MAP_CELLS a side); data row 0 is the top row (y = y_max),
                                        as the viewer draws it; the values are C_map itself when it lies in
                                        [0, 1] (AnyValues display = "raw"), else (C_map - value_min) /
                                        (value_max - value_min) (display = "normalised"); plus AnyValues
                                        value_min, value_max (of the whole map), nx, ny, hx, hy (the displayed
                                        nodes and their spacing), extent, rows = "top_down"
    /world/hover_plane              [S] Boxes3D, fully transparent, over the workspace: hovering the map shows
                                        the position in m beside the cost map's value
    /world/legend/colorbar          [S] GridMap, the colour scale right of the map: the same colormap from
                                        0 (bottom) to 1 (top) of the cells' scale
    /world/legend/colorbar_ticks    [S] LineStrips3D tick marks + Points3D labels, in C_map
    /world/legend/axes              [S] LineStrips3D tick marks + Points3D labels, x and y in m
    /world/workspace                [S] LineStrips3D, the workspace rectangle
    /world/obstacles/circles        [S] Cylinders3D (0.5 m high)
    /world/obstacles/rectangles     [S] Boxes3D
    /world/obstacles/zones          [S] LineStrips3D, soft-obstacle zone outlines (obstacle grown by r)
    /world/start                    [S] Points3D marker + Arrows3D heading, start pose
    /world/goal                     [S] LineStrips3D (goal circle, true radius) + Points3D (centre)
    /world/labels                   [S] Points3D, the "start" and "goal" labels, placed beside the markers
    /world/plan/tree/edges          [plan_step] LineStrips3D, one row per node: the edge into node i at
                                        plan_step = i (the blueprint accumulates them: the tree grows)
    /world/plan/tree/nodes          [plan_step] Points3D, node i at plan_step = i (accumulated)
    /world/plan/ce/samples          [plan_step] LineStrips3D, subsampled CE samples of an extension (shown
                                        until the next recorded extension)
    /world/plan/ce/elites           [plan_step] LineStrips3D, its elites
    /world/plan/path                [plan_step = last tree step (0 without a tree), plan_time = end of the
                                        best run (with a protocol), sim_time = 0 (with a sim)] LineStrips3D,
                                        the planner's best path (PlanResult.states)
    /world/reference/<name>/path    [same times as /world/plan/path] LineStrips3D, a reference planner's
                                        path (e.g. the lattice)
    /world/robot                    [sim_time] Transform3D (translation x, y, 0; quaternion yaw), every
                                        control tick: the chassis pose
    /world/robot/geometry/*         [sim_time = 0] Boxes3D / Cylinders3D / Ellipsoids3D: visual geoms of the
                                        MJCF model in the chassis frame, true size; footprint: LineStrips3D
                                        circle
    /world/robot/marker             [sim_time = 0] Points3D + Arrows3D: a marker and a heading arrow that
                                        stay visible at any zoom
    /world/sim/trail                [sim_time] Points3D, chassis position at TRAIL_RATE_HZ and at the last
                                        tick (accumulated: the path driven so far)
    /world/sim/reference            [sim_time] Transform3D of the planned reference pose, every tick,
                                        plus an Arrows3D at sim_time = 0
    /world/sim/path                 [sim_time = 0] LineStrips3D, the whole simulated chassis path (TRAIL_RATE_HZ
                                        samples and the last tick)
    /plan/protocol/best_cost        [plan_time] Scalars, best J so far of the deadline protocol at each
                                        improvement, and once more at the protocol's end (a step line)
    /plan/protocol/run_cost         [plan_time] Scalars, J of each successful run at its end time (points)
    /plan/protocol/run_success      [plan_time] Scalars, 1 / 0 for each run at its end time (points)
    /sim/tracking/position_error_m      [sim_time] Scalars (SimResult.position_error_m)
    /sim/tracking/heading_error_rad     [sim_time] Scalars (SimResult.heading_error_rad)
    /sim/tracking/cross_track_error_m   [sim_time] Scalars
    /sim/wheels/cmd                     [sim_time] Scalars (left, right), commanded wheel speeds (rad/s); NaN
                                        at the last tick, which no command follows
    /sim/wheels/meas                    [sim_time] Scalars (left, right), measured wheel speeds (rad/s)
    /sim/wheels/saturated               [sim_time] Scalars, 1 when the actuators saturated
    /sim/cost/running                   [sim_time] Scalars, running cost at the chassis (cost/s)
    /sim/cost/J_sim                     [sim_time] Scalars, running cost integrated along the chassis at every
                                        tick (trapezoid; last interval cut at the goal entry, as
                                        sim.execution.execute)
    /sim/cost/J_plan                    [sim_time] Scalars, running cost integrated along the reference
                                        until the reference enters the goal disk
                                        (the three /sim/cost series are written at TRAIL_RATE_HZ and the last
                                        tick; every other /sim series and the two transforms at every tick)
    /summary                        [S] AnyValues, each numeric (or boolean, as 0 / 1) entry of the summary
                                        dict, nested keys joined with "."

The Scalars under /sim and /plan also carry a static SeriesLines or SeriesPoints (name, colour); the blueprint
groups them by unit, over the whole run. Lines and markers have radii in UI points (they keep their size on
screen at any zoom); the robot's geometry, the obstacles, the goal circle and the cost map are drawn at their
true size in m.

CE samples are read from ``PlanResult.extras["ce_samples"]``: a list of dicts
``{"step": int, "samples": (S, L, 2 or 3) array, "elites": (E, L, 2 or 3) array}``; ``step`` is the
plan_step (tree node index) of the extension. At most :data:`MAX_CE_STEPS` entries (evenly spread),
:data:`MAX_CE_SAMPLES` samples and :data:`MAX_CE_ELITES` elites each, :data:`MAX_TRAJ_POINTS` points per
trajectory are written.

What Rerun 0.41 cannot show directly, and what stands in: it has no colour-bar widget, so /world/legend/colorbar
is a labelled scale strip in the scene; a grid map's tooltip gives the cell's value (C_map, since the cells are
F32) and its column and row (row 0 at the top), not a position in m, so the invisible /world/hover_plane adds a
"Hover position" in m to the same tooltip, and tick labels in m run along the map's edges.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import functools
import json
import math
import os
import re
import secrets
import tempfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

from planner.costmap import CostMap
from planner.planners.base import PlanResult, Tree
from planner.protocol import ProtocolResult
from planner.scenario import Scenario
from planner.world import CircleObstacle, RectObstacle
from sim.execution.execute import SimResult

__all__ = [
    "APPLICATION_ID",
    "COLORS",
    "FORMAT_VERSION",
    "RecordingWriteError",
    "blueprint",
    "default_recording_path",
    "map_view",
    "write_recording",
]

APPLICATION_ID = "costaware"
FORMAT_VERSION = 2  # 2: cost map as F32 with rows top-down; robot and final paths off the planning timelines
MAX_CE_STEPS = 25
MAX_CE_SAMPLES = 24
MAX_CE_ELITES = 8
MAX_TRAJ_POINTS = 60
OBSTACLE_HEIGHT_M = 0.5
COLORBAR_ROWS = 128
MAX_MAP_CELLS = 512  # per side of the displayed cost map: finer than the screen, and a bounded file size

# Heights (m) that layer the top-down view: later items are drawn over earlier ones.
Z = {"zone": 0.02, "tree": 0.04, "ce": 0.05, "reference": 0.06, "plan": 0.07, "sim": 0.08, "trail": 0.09,
     "marker": 0.6}

# One colour per kind of item (RGB or RGBA), shared with ``costaware logs plot``; chosen to stand out on Viridis.
COLORS: dict[str, tuple[int, ...]] = {
    "workspace": (210, 210, 210), "obstacle": (125, 75, 45), "zone": (255, 150, 0),
    "start": (30, 110, 255), "goal": (255, 35, 35), "tree": (235, 235, 235, 170),
    "ce_sample": (160, 200, 255, 120), "ce_elite": (255, 60, 210), "plan": (255, 255, 255),
    "reference": (0, 225, 225), "sim_path": (15, 15, 15), "trail": (255, 135, 0), "robot": (235, 0, 255),
    "sim_reference": (255, 255, 255), "axes": (200, 200, 200),
    "start_label": (150, 190, 255), "goal_label": (255, 150, 150),
}

# What the legend calls each colour of the map view, and what it shows.
LEGEND = {
    "start": ("blue", "start pose: marker and heading arrow"), "goal": ("red", "goal disk (true radius) and centre"),
    "obstacle": ("brown", "obstacles (0.5 m high)"),
    "zone": ("orange outline", "soft-obstacle zones (obstacle grown by r)"),
    "tree": ("light grey", "search tree (plan_step: grows with the cursor)"),
    "ce_sample": ("pale blue", "CE samples of the latest recorded extension"), "ce_elite": ("pink", "their elites"),
    "plan": ("white", "planned path (shown once the planner has found it)"),
    "reference": ("cyan", "reference planner's path"),
    "trail": ("orange", "path driven so far (sim_time)"), "sim_path": ("black, thin", "whole executed path (sim_time)"),
    "robot": ("magenta", "robot marker and heading arrow (its true footprint: white circle)"),
    "sim_reference": ("white arrow", "reference pose the controller tracks"),
}

# Sizes in UI points (a point is a pixel at 100 % scale): lines are given by their half width.
UI = {"workspace": 1.0, "zone": 1.0, "marker": 6.0, "goal_centre": 3.5, "start_arrow": 1.6, "goal": 1.6,
      "tree_edge": 0.6, "tree_node": 1.5, "ce_sample": 0.5, "ce_elite": 0.9, "plan": 1.6, "reference": 1.2,
      "sim_path": 0.6, "trail": 1.8, "robot": 5.0, "robot_arrow": 1.4, "sim_reference": 0.8, "tick": 0.7}

RunningCost = Callable[[np.ndarray], np.ndarray]


class RecordingWriteError(ValueError):
    """The recording could not be written (folder missing or unwritable, disk error); one line."""


# ------------------------------------------------------------------------------------------- paths
def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "-", str(text)).strip("-") or "x"


def default_recording_path(scenario_name: str, planner: str, seed: int, logs_dir: str | Path = "logs",
                           now: _dt.datetime | None = None, suffix: str | None = None) -> Path:
    """``<logs_dir>/<scenario>__<planner>__seed<N>__<UTC time>-<suffix>.rrd``.

    The UTC time is ``YYYYmmddTHHMMSS.ffffffZ`` (microseconds) and ``suffix`` six random hex digits (drawn
    when not given), so two runs started together get different names; ``write_recording(...,
    exclusive=True)`` still never replaces an existing file if they collide.
    """
    now = now or _dt.datetime.now(_dt.UTC)
    stamp = now.astimezone(_dt.UTC).strftime("%Y%m%dT%H%M%S.%fZ")
    suffix = secrets.token_hex(3) if suffix is None else _slug(suffix)
    return Path(logs_dir) / f"{_slug(scenario_name)}__{_slug(planner)}__seed{int(seed)}__{stamp}-{suffix}.rrd"


def _publish(tmp: Path, path: Path, exclusive: bool) -> Path:
    """Give the finished file ``tmp`` its final name; returns that name.

    ``exclusive=False`` replaces ``path`` (the caller named it). ``exclusive=True`` never replaces a file
    this call did not create: the file is hard-linked under the name (which fails if the name exists) and
    on a collision the next free name ``<stem>-1``, ``<stem>-2``, ... is taken.
    """
    if not exclusive:
        os.replace(tmp, path)
        return path
    for k in range(1000):
        target = path if k == 0 else path.with_name(f"{path.stem}-{k}{path.suffix}")
        try:
            os.link(tmp, target)
        except FileExistsError:
            continue
        except OSError:  # a file system without hard links: claim the name exclusively, then replace it
            try:
                os.close(os.open(target, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
            except FileExistsError:
                continue
            os.replace(tmp, target)
            return target
        tmp.unlink()
        return target
    raise RecordingWriteError(f"{path}: cannot write the recording: 1000 files of that name exist")


# ------------------------------------------------------------------------------------------- helpers
def _ui(name: str) -> float:
    return rr.Radius.ui_points(UI[name])


def _jsonable(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return _jsonable(dataclasses.asdict(obj))
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist() if obj.size <= 64 else f"<array {obj.shape}>"
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return str(obj)
    if obj is None or isinstance(obj, bool | int | float | str):
        return obj
    return str(obj)


def _json_text(obj: Any) -> rr.TextDocument:
    return rr.TextDocument(json.dumps(_jsonable(obj), indent=2), media_type="text/plain")


def _xyz(xy: np.ndarray, z: float) -> np.ndarray:
    xy = np.asarray(xy, dtype=np.float64)
    return np.column_stack([xy[:, 0], xy[:, 1], np.full(len(xy), z)]).astype(np.float32)


def _circle(cx: float, cy: float, r: float, z: float, n: int = 64) -> np.ndarray:
    a = np.linspace(0.0, 2.0 * math.pi, n + 1)
    return _xyz(np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a)]), z)


def _rounded_rect(ob: RectObstacle, grow: float, z: float, n_arc: int = 12) -> np.ndarray:
    """Outline of a rotated rectangle grown by ``grow`` (rounded corners)."""
    hx, hy = float(ob.half_x), float(ob.half_y)
    pts = []
    for (sx, sy), a0 in (((1, 1), 0.0), ((-1, 1), math.pi / 2), ((-1, -1), math.pi), ((1, -1), 1.5 * math.pi)):
        a = np.linspace(a0, a0 + math.pi / 2, n_arc)
        pts.append(np.column_stack([sx * hx + grow * np.cos(a), sy * hy + grow * np.sin(a)]))
    p = np.vstack(pts + [pts[0][:1]])
    c, s = math.cos(ob.angle), math.sin(ob.angle)
    rot = np.column_stack([ob.cx + c * p[:, 0] - s * p[:, 1], ob.cy + s * p[:, 0] + c * p[:, 1]])
    return _xyz(rot, z)


def _strips_arrow_flat(pts: np.ndarray, lengths: np.ndarray | list[int]) -> pa.Array:
    """Line strips given as all points (N, 3) and the strip lengths, as one Arrow LineStrip3D array."""
    dtype = rr.components.LineStrip3DBatch._ARROW_DATATYPE
    offsets = np.concatenate([[0], np.cumsum(np.asarray(lengths, dtype=np.int64))]).astype(np.int32)
    flat = np.ascontiguousarray(pts, dtype=np.float32).ravel()
    inner = pa.FixedSizeListArray.from_arrays(pa.array(flat, type=pa.float32()), type=dtype.value_type)
    return pa.ListArray.from_arrays(pa.array(offsets), inner, type=dtype)


def _yaw_quat(theta: np.ndarray) -> np.ndarray:
    th = np.asarray(theta, dtype=np.float64)
    return np.column_stack([np.zeros_like(th), np.zeros_like(th), np.sin(th / 2), np.cos(th / 2)])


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


def cumulative_cost(running_cost: RunningCost, t: np.ndarray, xy: np.ndarray,
                    goal: tuple[float, float] | None = None, goal_radius: float = 0.0,
                    costs: np.ndarray | None = None) -> np.ndarray:
    """Running cost integrated along ``xy`` at times ``t`` (trapezoid), one value per sample.

    If a sample lies inside the goal disk, the interval that enters it is cut at the linearly interpolated
    entry (as ``sim.execution.execute``) and the integral stays constant from there on. ``costs``: running_cost(xy)
    when already computed.
    """
    t = np.asarray(t, dtype=float)
    xy = np.asarray(xy, dtype=float)
    if len(t) == 0:
        return np.zeros(0)
    c = np.asarray(running_cost(xy) if costs is None else costs, dtype=float)
    inc = 0.5 * (c[1:] + c[:-1]) * np.diff(t)
    if goal is not None and len(t) > 1:
        d = np.hypot(xy[:, 0] - goal[0], xy[:, 1] - goal[1])
        inside = np.nonzero(d <= goal_radius)[0]
        if inside.size and inside[0] > 0:
            k = int(inside[0])
            d0, d1 = d[k - 1], d[k]
            frac = (d0 - goal_radius) / (d0 - d1) if d0 > d1 else 1.0
            frac = min(max(frac, 0.0), 1.0)
            t_e = t[k - 1] + frac * (t[k] - t[k - 1])
            p_e = xy[k - 1] + frac * (xy[k] - xy[k - 1])
            c_e = float(np.asarray(running_cost(p_e[None, :]), dtype=float)[0])
            inc[k - 1] = 0.5 * (c[k - 1] + c_e) * (t_e - t[k - 1])
            inc[k:] = 0.0
        elif inside.size:  # starts inside the goal
            inc[:] = 0.0
    return np.concatenate([[0.0], np.cumsum(inc)])


# ------------------------------------------------------------------------------------------- layout
@dataclasses.dataclass(frozen=True)
class _Layout:
    """Where the map, the colour scale and the axis labels go in the scene (m), from the workspace alone."""

    xmin: float
    xmax: float
    ymin: float
    ymax: float

    @property
    def size(self) -> float:
        return max(self.xmax - self.xmin, self.ymax - self.ymin)

    @property
    def bar_x(self) -> tuple[float, float]:
        x0 = self.xmax + 0.05 * self.size
        return x0, x0 + 0.035 * self.size

    @property
    def label_offset(self) -> float:
        """How far below a marker its label is anchored (clear of the marker at the default zoom)."""
        return 0.03 * self.size

    @property
    def arrow_length(self) -> float:
        return 0.045 * self.size

    def camera(self) -> tuple[list[float], list[float]]:
        """(eye position, look target): straight above the scene, looking down, far enough to frame it."""
        left = self.xmin - 0.09 * self.size  # the y-axis labels
        right = self.bar_x[1] + 0.09 * self.size  # the colour scale and its labels
        bottom = self.ymin - 0.08 * self.size
        top = self.ymax + 0.04 * self.size
        cx, cy = (left + right) / 2, (bottom + top) / 2
        return [cx, cy, 1.25 * max(right - left, top - bottom)], [cx, cy, 0.0]


def _layout(scenario: Scenario) -> _Layout:
    ws = scenario.workspace
    return _Layout(float(ws.xmin), float(ws.xmax), float(ws.ymin), float(ws.ymax))


# ------------------------------------------------------------------------------------------- static
def _log_static_world(rec: rr.RecordingStream, scenario: Scenario, lay: _Layout) -> None:
    rec.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    ws = scenario.workspace
    rect = np.array([[ws.xmin, ws.ymin], [ws.xmax, ws.ymin], [ws.xmax, ws.ymax], [ws.xmin, ws.ymax],
                     [ws.xmin, ws.ymin]])
    rec.log("/world/workspace", rr.LineStrips3D([_xyz(rect, Z["zone"])], colors=[COLORS["workspace"]],
                                                radii=_ui("workspace")), static=True)

    circles = [o for o in scenario.world.obstacles if isinstance(o, CircleObstacle)]
    rects = [o for o in scenario.world.obstacles if isinstance(o, RectObstacle)]
    zr = float(scenario.world.zone_radius)
    if circles:
        rec.log("/world/obstacles/circles", rr.Cylinders3D(
            lengths=[OBSTACLE_HEIGHT_M] * len(circles), radii=[o.radius for o in circles],
            centers=[[o.cx, o.cy, OBSTACLE_HEIGHT_M / 2] for o in circles], colors=[COLORS["obstacle"]],
            fill_mode="solid"), static=True)
    if rects:
        rec.log("/world/obstacles/rectangles", rr.Boxes3D(
            half_sizes=[[o.half_x, o.half_y, OBSTACLE_HEIGHT_M / 2] for o in rects],
            centers=[[o.cx, o.cy, OBSTACLE_HEIGHT_M / 2] for o in rects],
            quaternions=_yaw_quat(np.array([o.angle for o in rects])), colors=[COLORS["obstacle"]],
            fill_mode="solid"), static=True)
    zones = [_circle(o.cx, o.cy, o.radius + zr, Z["zone"]) for o in circles]
    zones += [_rounded_rect(o, zr, Z["zone"]) for o in rects]
    if zones:
        rec.log("/world/obstacles/zones", rr.LineStrips3D(zones, colors=[COLORS["zone"]], radii=_ui("zone")),
                static=True)

    sx, sy, sth = (float(v) for v in scenario.start)
    zm = Z["marker"]
    rec.log("/world/start", rr.Points3D([[sx, sy, zm]], colors=[COLORS["start"]], radii=_ui("marker")),
            rr.Arrows3D(origins=[[sx, sy, zm]], vectors=[[lay.arrow_length * math.cos(sth),
                                                          lay.arrow_length * math.sin(sth), 0.0]],
                        colors=[COLORS["start"]], radii=_ui("start_arrow")), static=True)
    gx, gy = (float(v) for v in scenario.goal)
    rec.log("/world/goal", rr.LineStrips3D([_circle(gx, gy, float(scenario.goal_radius), zm)],
                                           colors=[COLORS["goal"]], radii=_ui("goal")),
            rr.Points3D([[gx, gy, zm]], colors=[COLORS["goal"]], radii=_ui("goal_centre")), static=True)
    # Labels sit below their markers (the viewer draws a label under its anchor point), not on them.
    d = lay.label_offset
    rec.log("/world/labels", rr.Points3D([[sx, sy - d, zm], [gx, gy - d, zm]],
                                         colors=[COLORS["start_label"], COLORS["goal_label"]], radii=0.0,
                                         labels=["start", "goal"], show_labels=True), static=True)


def _axes(rec: rr.RecordingStream, lay: _Layout) -> None:
    """Tick marks and labels in m along the bottom (x) and left (y) edges of the workspace."""
    tick = 0.012 * lay.size
    strips, anchors, labels = [], [], []
    for x in nice_ticks(lay.xmin, lay.xmax):
        strips.append(_xyz(np.array([[x, lay.ymin], [x, lay.ymin - tick]]), Z["zone"]))
        anchors.append([x, lay.ymin - 1.6 * tick, Z["zone"]])
        labels.append(_fmt_tick(x))
    for y in nice_ticks(lay.ymin, lay.ymax):
        strips.append(_xyz(np.array([[lay.xmin, y], [lay.xmin - tick, y]]), Z["zone"]))
        anchors.append([lay.xmin - 4.5 * tick, y + 0.9 * tick, Z["zone"]])
        labels.append(_fmt_tick(y))
    anchors.append([(lay.xmin + lay.xmax) / 2, lay.ymin - 5.5 * tick, Z["zone"]])
    labels.append("x (m)")
    anchors.append([lay.xmin - 4.5 * tick, lay.ymax + 3.0 * tick, Z["zone"]])
    labels.append("y (m)")
    rec.log("/world/legend/axes", rr.LineStrips3D(strips, colors=[COLORS["axes"]], radii=_ui("tick")),
            rr.Points3D(anchors, colors=[COLORS["axes"]], radii=0.0, labels=labels, show_labels=True),
            static=True)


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
    return (np.asarray(cmap.values_xy(gx, gy), dtype=float), (xmax - xmin) / (len(xs) - 1),
            (ymax - ymin) / (len(ys) - 1))


def _log_costmap(rec: rr.RecordingStream, cmap: CostMap, lay: _Layout) -> dict[str, Any]:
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
    rec.log("/world/costmap", rr.GridMap(
        data=np.ascontiguousarray(shown[::-1], dtype=np.float32).tobytes(),  # row 0 is drawn at the top
        format=rr.components.ImageFormat(width=nx, height=ny, color_model="L", channel_datatype="F32"),
        cell_size=hx, translation=[xmin - hx / 2, ymin - hy / 2, 0.0], colormap="Viridis"), static=True)
    rec.log("/world/costmap", rr.AnyValues(value_min=lo, value_max=hi, nx=nx, ny=ny, hx=hx, hy=hy,
                                           extent=np.array([xmin, xmax, ymin, ymax]),
                                           display="raw" if raw else "normalised", rows="top_down"),
            static=True)

    # An invisible plane over the map: hovering the map then also shows the position in m (the GridMap's own
    # tooltip gives the cell's column and row).
    rec.log("/world/hover_plane", rr.Boxes3D(centers=[[(xmin + xmax) / 2, (ymin + ymax) / 2, 0.005]],
                                             half_sizes=[[(xmax - xmin) / 2, (ymax - ymin) / 2, 0.001]],
                                             colors=[[0, 0, 0, 0]], fill_mode="solid"), static=True)

    # Colour scale: a strip of the same colormap, bottom = d_lo, top = d_hi, with labelled ticks.
    x0, x1 = lay.bar_x
    height = ymax - ymin
    cell = height / COLORBAR_ROWS
    ncol = max(1, int(round((x1 - x0) / cell)))
    frac = np.linspace(0.0, 1.0, COLORBAR_ROWS)[::-1]  # top row first
    strip = np.repeat(frac[:, None], ncol, axis=1).astype(np.float32)
    rec.log("/world/legend/colorbar", rr.GridMap(
        data=np.ascontiguousarray(strip).tobytes(),
        format=rr.components.ImageFormat(width=ncol, height=COLORBAR_ROWS, color_model="L", channel_datatype="F32"),
        cell_size=cell, translation=[x0, ymin, 0.0], colormap="Viridis"), static=True)
    right = x0 + ncol * cell
    tick = 0.012 * lay.size
    ticks = nice_ticks(d_lo, d_hi)
    strips, anchors, labels = [], [], []
    for v in ticks:
        f = (v - d_lo) / (d_hi - d_lo) if d_hi > d_lo else 0.0
        y = ymin + 0.5 * cell + f * (height - cell)  # row centres run from ymin + cell/2 to ymax - cell/2
        strips.append(_xyz(np.array([[right, y], [right + tick, y]]), Z["zone"]))
        anchors.append([right + 3.2 * tick, y + 0.9 * tick, Z["zone"]])
        labels.append(f"{v:.3g}")
    anchors.append([(x0 + right) / 2, ymax + 3.0 * tick, Z["zone"]])
    labels.append("C_map")
    rec.log("/world/legend/colorbar_ticks", rr.LineStrips3D(strips, colors=[COLORS["axes"]], radii=_ui("tick")),
            rr.Points3D(anchors, colors=[COLORS["axes"]], radii=0.0, labels=labels, show_labels=True),
            static=True)
    return {"lo": lo, "hi": hi, "raw": raw, "nx": nx, "ny": ny, "hx": hx, "hy": hy,
            "extent": (xmin, xmax, ymin, ymax)}


def _legend_text(info: Mapping[str, Any]) -> str:
    xmin, xmax, ymin, ymax = info["extent"]
    lo, hi = info["lo"], info["hi"]
    value = ("the cell value is C_map itself" if info["raw"] else
             f"the cell value is (C_map - {lo:.4g}) / ({hi:.4g} - {lo:.4g}); the scale is labelled in C_map")
    rows = "\n".join(f"| {colour} | {text} |" for colour, text in LEGEND.values())
    return (f"# Map legend\n\n"
            f"**Cost map** (Viridis, dark = cheap, yellow = expensive): C_map from {lo:.4g} to {hi:.4g}; the "
            f"scale strip right of the map is its colour bar. {info['nx']} x {info['ny']} cells of "
            f"{info['hx']:.4g} m, x [{xmin:g}, {xmax:g}] m, y [{ymin:g}, {ymax:g}] m, +x right, +y up.\n\n"
            f"**Hover** the map: {value}; *Position* is the cell's column, row (row 0 at y = {ymax:g} m): "
            f"x = {xmin:g} + column x {info['hx']:.4g} m, y = {ymax:g} - row x {info['hy']:.4g} m; *Hover "
            f"position* is the point under the pointer in m (x, y, z).\n\n"
            f"| colour | item |\n|---|---|\n{rows}\n")


@functools.cache
def _robot_geometry() -> tuple[list, list, list]:
    """Visual geoms of models/diffdrive.xml in the chassis frame (z from the floor): boxes, cylinders,
    spheres as (centre, quaternion xyzw, rgba u8, size) tuples."""
    import mujoco

    from sim.execution.arena import robot_spec

    model = robot_spec().compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    chassis = model.body("chassis").id
    c_pos = data.xpos[chassis].copy()
    boxes, cyls, spheres = [], [], []
    for g in range(model.ngeom):
        if model.geom_group[g] != 1 or model.geom_bodyid[g] == 0:
            continue
        centre = data.geom_xpos[g] - np.array([c_pos[0], c_pos[1], 0.0])  # chassis frame, z from the floor
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, data.geom_xmat[g])
        quat = [q[1], q[2], q[3], q[0]]  # wxyz -> xyzw
        rgba = (np.asarray(model.geom_rgba[g]) * 255).astype(np.uint8)
        size = model.geom_size[g]
        entry = (centre, quat, rgba, size)
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
            boxes.append(entry)
        elif model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER:
            cyls.append(entry)
        elif model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE:
            spheres.append(entry)
    return boxes, cyls, spheres


def _robot_info() -> dict[str, Any]:
    from sim.execution.arena import nominal_robot_params

    return dataclasses.asdict(nominal_robot_params())


def _log_robot(rec: rr.RecordingStream, lay: _Layout) -> None:
    """The robot in its chassis frame, on sim_time only (it has no pose on the planning timelines)."""
    from sim.execution.arena import nominal_robot_params

    boxes, cyls, spheres = _robot_geometry()
    if boxes:
        rec.log("/world/robot/geometry/boxes", rr.Boxes3D(
            half_sizes=[e[3] for e in boxes], centers=[e[0] for e in boxes], quaternions=[e[1] for e in boxes],
            colors=[e[2] for e in boxes], fill_mode="solid"))
    if cyls:
        rec.log("/world/robot/geometry/wheels", rr.Cylinders3D(
            lengths=[2 * e[3][1] for e in cyls], radii=[e[3][0] for e in cyls], centers=[e[0] for e in cyls],
            quaternions=[e[1] for e in cyls], colors=[e[2] for e in cyls], fill_mode="solid"))
    if spheres:
        rec.log("/world/robot/geometry/casters", rr.Ellipsoids3D(
            half_sizes=[[e[3][0]] * 3 for e in spheres], centers=[e[0] for e in spheres],
            colors=[e[2] for e in spheres], fill_mode="solid"))
    footprint = nominal_robot_params().footprint_radius_m
    rec.log("/world/robot/geometry/footprint", rr.LineStrips3D(
        [_circle(0.0, 0.0, footprint, Z["trail"] + 0.01)], colors=[[255, 255, 255]], radii=0.01))
    zm = Z["marker"] + 0.02
    rec.log("/world/robot/marker", rr.Points3D([[0.0, 0.0, zm]], colors=[COLORS["robot"]], radii=_ui("robot")),
            rr.Arrows3D(origins=[[0.0, 0.0, zm]], vectors=[[lay.arrow_length, 0.0, 0.0]], colors=[COLORS["robot"]],
                        radii=_ui("robot_arrow")))


# ------------------------------------------------------------------------------------------- planner
def _strip(states: np.ndarray, z: float) -> np.ndarray:
    s = np.asarray(states, dtype=float)
    return _xyz(s[:, :2], z) if len(s) else np.zeros((0, 3), np.float32)


def _log_tree(rec: rr.RecordingStream, tree: Tree) -> int:
    """The tree, node i at plan_step = i; returns the last step (0 for an empty tree)."""
    nodes = np.asarray(tree.nodes, dtype=float)
    m = len(nodes)
    if m == 0:
        return 0
    edges = list(tree.edges)
    first = 0 if len(edges) == m else 1  # edges[i] is the edge into node i + first
    steps = np.arange(m)
    idx = rr.TimeColumn("plan_step", sequence=steps)
    rec.send_columns("/world/plan/tree/nodes", indexes=[idx],
                     columns=rr.Points3D.columns(positions=_xyz(nodes[:, :2], Z["tree"])))
    keep = [(i + first, np.asarray(e, dtype=float)) for i, e in enumerate(edges)]
    keep = [(i, e) for i, e in keep if e.ndim == 2 and len(e) >= 2]
    if keep:
        flat = np.concatenate([e[:, :2] for _, e in keep])
        pts = np.empty((len(flat), 3), dtype=np.float32)
        pts[:, :2] = flat
        pts[:, 2] = Z["tree"]
        rec.send_columns("/world/plan/tree/edges",
                         indexes=[rr.TimeColumn("plan_step", sequence=[i for i, _ in keep])],
                         columns=rr.LineStrips3D.columns(strips=_strips_arrow_flat(pts, [len(e) for _, e in keep])))
        rec.log("/world/plan/tree/edges", rr.LineStrips3D.from_fields(colors=[COLORS["tree"]],
                                                                      radii=_ui("tree_edge")), static=True)
    rec.log("/world/plan/tree/nodes", rr.Points3D.from_fields(colors=[COLORS["tree"]], radii=_ui("tree_node")),
            static=True)
    return m - 1


def _log_ce(rec: rr.RecordingStream, entries: Any) -> int:
    entries = [e for e in (entries or []) if isinstance(e, Mapping) and "step" in e]
    if not entries:
        return 0
    if len(entries) > MAX_CE_STEPS:
        keep = np.unique(np.linspace(0, len(entries) - 1, MAX_CE_STEPS).round().astype(int))
        entries = [entries[i] for i in keep]
    for key, n_max, color, radius in (("samples", MAX_CE_SAMPLES, COLORS["ce_sample"], _ui("ce_sample")),
                                      ("elites", MAX_CE_ELITES, COLORS["ce_elite"], _ui("ce_elite"))):
        steps, pts_all, lengths, per_row = [], [], [], []
        for e in entries:
            arr = e.get(key)
            if arr is None or len(arr) == 0:
                continue
            arr = np.asarray(arr, dtype=float)
            if arr.ndim != 3 or arr.shape[1] < 2:
                continue
            if len(arr) > n_max:
                arr = arr[np.unique(np.linspace(0, len(arr) - 1, n_max).round().astype(int))]
            if arr.shape[1] > MAX_TRAJ_POINTS:
                arr = arr[:, np.unique(np.linspace(0, arr.shape[1] - 1, MAX_TRAJ_POINTS).round().astype(int))]
            pts = np.empty(arr.shape[:2] + (3,), dtype=np.float32)
            pts[..., :2] = arr[..., :2]
            pts[..., 2] = Z["ce"] + (0.002 if key == "elites" else 0.0)
            steps.append(int(e["step"]))
            pts_all.append(pts.reshape(-1, 3))
            lengths += [pts.shape[1]] * pts.shape[0]
            per_row.append(pts.shape[0])
        if not steps:
            continue
        strips = _strips_arrow_flat(np.concatenate(pts_all), lengths)
        rec.send_columns(f"/world/plan/ce/{key}", indexes=[rr.TimeColumn("plan_step", sequence=steps)],
                         columns=rr.LineStrips3D.columns(strips=strips).partition(per_row))
        rec.log(f"/world/plan/ce/{key}", rr.LineStrips3D.from_fields(colors=[color], radii=radius), static=True)
    return len(entries)


def _plan_info(plan: PlanResult) -> dict[str, Any]:
    return {"planner": plan.planner, "params": plan.params, "success": plan.success, "cost": plan.cost,
            "mean_cost": plan.mean_cost, "length": plan.length, "duration": plan.duration,
            "feasible": plan.feasible, "stats": plan.stats,
            "tree_size": plan.tree.size if plan.tree is not None else None}


def _log_path(rec: rr.RecordingStream, entity: str, states: np.ndarray, times: Mapping[str, float | int],
              z: float, color: Sequence[int], radius: float) -> None:
    """A final path, on the given timelines only (it does not exist before the planner has found it)."""
    for name, value in times.items():
        if name == "plan_step":
            rec.set_time(name, sequence=int(value))
        else:
            rec.set_time(name, duration=float(value))
    rec.log(entity, rr.LineStrips3D([_strip(states, z)], colors=[color], radii=radius))
    rec.reset_time()


def _log_protocol(rec: rr.RecordingStream, protocol: ProtocolResult) -> None:
    curve = [(float(t), float(j)) for t, j in protocol.best_so_far if math.isfinite(float(j))]
    if curve:
        end = max(float(protocol.elapsed_s), curve[-1][0])
        if end > curve[-1][0]:
            curve.append((end, curve[-1][1]))  # the best so far holds until the protocol stops
        c = np.asarray(curve, dtype=float)
        rec.send_columns("/plan/protocol/best_cost", indexes=[rr.TimeColumn("plan_time", duration=c[:, 0])],
                         columns=rr.Scalars.columns(scalars=c[:, 1]))
        rec.log("/plan/protocol/best_cost", rr.SeriesLines(colors=[[255, 200, 60]], names=["best J so far"],
                                                           widths=[2.0], interpolation_mode="StepAfter"),
                static=True)
    runs = list(protocol.runs)
    if runs:
        t_end = np.array([r.end_s for r in runs], dtype=float)
        succ = np.array([1.0 if r.success else 0.0 for r in runs])
        cost = np.array([r.cost if r.success else math.nan for r in runs], dtype=float)
        rec.send_columns("/plan/protocol/run_success", indexes=[rr.TimeColumn("plan_time", duration=t_end)],
                         columns=rr.Scalars.columns(scalars=succ))
        rec.log("/plan/protocol/run_success", rr.SeriesPoints(colors=[[120, 200, 255]],
                                                              names=["run outcome (1 = success)"],
                                                              markers=["circle"], marker_sizes=[3.0]), static=True)
        ok = np.isfinite(cost)
        if ok.any():
            rec.send_columns("/plan/protocol/run_cost", indexes=[rr.TimeColumn("plan_time", duration=t_end[ok])],
                             columns=rr.Scalars.columns(scalars=cost[ok]))
            rec.log("/plan/protocol/run_cost", rr.SeriesPoints(colors=[[120, 200, 255]],
                                                               names=["J of a successful run"],
                                                               markers=["circle"], marker_sizes=[3.0]),
                    static=True)


# ------------------------------------------------------------------------------------------- sim
SERIES = {  # entity: (legend name, colour)
    "/sim/tracking/position_error_m": ("position error (m)", (255, 140, 0)),
    "/sim/tracking/cross_track_error_m": ("cross-track error (m)", (80, 170, 255)),
    "/sim/tracking/heading_error_rad": ("heading error (rad)", (230, 90, 230)),
    "/sim/cost/running": ("running cost C (cost/s)", (120, 220, 120)),
    "/sim/cost/J_sim": ("J_sim (simulated)", (255, 140, 0)),
    "/sim/cost/J_plan": ("J_plan (reference)", (230, 230, 230)),
    "/sim/wheels/cmd": (["left, commanded", "right, commanded"], [(80, 170, 255), (255, 170, 80)]),
    "/sim/wheels/meas": (["left, measured", "right, measured"], [(20, 80, 200), (210, 90, 0)]),
    "/sim/wheels/saturated": ("saturated (1 = at the torque limit)", (255, 70, 70)),
}
# The trail, the whole executed path and the smooth cost series are drawn from 20 Hz samples (10 cm apart at 2 m/s,
# a continuous line at any useful zoom) and the last tick; poses, tracking errors and wheel data keep every tick.
TRAIL_RATE_HZ = 20.0


def _scalars(rec: rr.RecordingStream, path: str, idx: list, values: np.ndarray) -> None:
    """One Scalars series (N,) or several (N, K) on sim_time, with its names and colours."""
    values = np.asarray(values, dtype=np.float64)
    rec.send_columns(path, indexes=idx, columns=rr.Scalars.columns(scalars=values))
    names, colors = SERIES[path]
    if isinstance(names, str):
        names, colors = [names], [colors]
    rec.log(path, rr.SeriesLines(colors=np.array(colors, np.uint8), names=names, widths=[1.5] * len(names)),
            static=True)


def _log_sim(rec: rr.RecordingStream, scenario: Scenario, sim: SimResult, running_cost: RunningCost | None,
             lay: _Layout) -> dict[str, tuple[float, float]]:
    """The execution on sim_time; returns the y ranges of the plots the viewer's automatic range gets wrong."""
    t = np.asarray(sim.time_s, dtype=float)
    pose = np.asarray(sim.pose, dtype=float)
    ref = np.asarray(sim.ref_pose, dtype=float)
    idx = [rr.TimeColumn("sim_time", duration=t)]
    rec.send_columns("/world/robot", indexes=idx, columns=rr.Transform3D.columns(
        translation=np.column_stack([pose[:, 0], pose[:, 1], np.zeros(len(t))]), quaternion=_yaw_quat(pose[:, 2])))
    k = max(1, int(round(float(sim.control_rate_hz) / TRAIL_RATE_HZ)))
    keep = np.unique(np.append(np.arange(0, len(t), k), len(t) - 1)) if len(t) else np.arange(0)
    idx_20 = [rr.TimeColumn("sim_time", duration=t[keep])]
    rec.send_columns("/world/sim/trail", indexes=idx_20, columns=rr.Points3D.columns(positions=_xyz(pose[keep],
                                                                                                      Z["trail"])))
    rec.log("/world/sim/trail", rr.Points3D.from_fields(colors=[COLORS["trail"]], radii=_ui("trail")), static=True)
    rec.send_columns("/world/sim/reference", indexes=idx, columns=rr.Transform3D.columns(
        translation=np.column_stack([ref[:, 0], ref[:, 1], np.zeros(len(t))]), quaternion=_yaw_quat(ref[:, 2])))
    t0 = float(t[0]) if len(t) else 0.0
    rec.set_time("sim_time", duration=t0)
    _log_robot(rec, lay)
    rec.log("/world/sim/reference", rr.Arrows3D(origins=[[0, 0, Z["marker"]]], vectors=[[0.8 * lay.arrow_length, 0, 0]],
                                                colors=[COLORS["sim_reference"]], radii=_ui("sim_reference")))
    rec.log("/world/sim/path", rr.LineStrips3D([_xyz(pose[keep], Z["sim"])], colors=[COLORS["sim_path"]],
                                               radii=_ui("sim_path")))
    rec.reset_time()

    ranges: dict[str, tuple[float, float]] = {}
    cte = np.asarray(sim.cross_track_error_m, dtype=float)
    pos = np.asarray(sim.position_error_m, dtype=float)
    head = np.asarray(sim.heading_error_rad, dtype=float)
    _scalars(rec, "/sim/tracking/position_error_m", idx, pos)
    _scalars(rec, "/sim/tracking/heading_error_rad", idx, head)
    _scalars(rec, "/sim/tracking/cross_track_error_m", idx, cte)
    ranges["heading"] = _axis_range(head, symmetric=True)  # 0 in the middle
    cmd = np.asarray(sim.wheel_cmd_rad_s, dtype=float)
    meas = np.asarray(sim.wheel_meas_rad_s, dtype=float)
    cmd = cmd.copy()
    if len(cmd):
        cmd[-1] = np.nan  # no command follows the last tick (SimResult stores 0 there): a gap, not a drop to 0
    _scalars(rec, "/sim/wheels/cmd", idx, cmd)  # columns left, right
    _scalars(rec, "/sim/wheels/meas", idx, meas)
    ranges["wheels"] = _axis_range(np.concatenate([cmd.ravel(), meas.ravel()]), zero=False)  # NaN ignored
    _scalars(rec, "/sim/wheels/saturated", idx, np.asarray(sim.saturated, dtype=float))

    if running_cost is not None:
        c_pose = np.asarray(running_cost(pose[:, :2]), dtype=float)
        _scalars(rec, "/sim/cost/running", idx_20, c_pose[keep])
        goal = tuple(float(v) for v in scenario.goal)
        gr = float(scenario.goal_radius)
        j_sim = cumulative_cost(running_cost, t, pose[:, :2], goal if sim.reached_goal else None, gr, c_pose)
        j_plan = cumulative_cost(running_cost, t, ref[:, :2], goal, gr)
        _scalars(rec, "/sim/cost/J_sim", idx_20, j_sim[keep])  # integrated at every tick, shown at 20 Hz
        _scalars(rec, "/sim/cost/J_plan", idx_20, j_plan[keep])
    return ranges


def _axis_range(values: np.ndarray, symmetric: bool = False, zero: bool = True) -> tuple[float, float]:
    """A y-axis range that shows every value with a margin (and 0 when ``zero``)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return (-1.0, 1.0)
    lo, hi = float(v.min()), float(v.max())
    if symmetric:
        m = max(abs(lo), abs(hi))
        lo, hi = -m, m
    if zero:
        lo, hi = min(lo, 0.0), max(hi, 0.0)
    pad = 0.08 * (hi - lo) if hi > lo else max(abs(hi), 1.0) * 0.5
    return (lo - pad if lo < 0 or not zero else lo, hi + pad)


def _flatten_numbers(d: Mapping[str, Any], prefix: str = "") -> dict[str, float]:
    out: dict[str, float] = {}
    for k, v in d.items():
        key = f"{prefix}{_slug(k)}"
        if isinstance(v, Mapping):
            out.update(_flatten_numbers(v, key + "."))
        elif isinstance(v, bool | np.bool_):
            out[key] = float(v)
        elif isinstance(v, int | float | np.integer | np.floating) and math.isfinite(float(v)):
            out[key] = float(v)
    return out


def _fmt_value(v: Any) -> str:
    if isinstance(v, bool | np.bool_):
        return "yes" if v else "no"
    if isinstance(v, float | np.floating):
        if not math.isfinite(float(v)):
            return str(v)
        return f"{float(v):.4g}" if abs(float(v)) < 1e5 else f"{float(v):.6g}"
    if isinstance(v, list | tuple):
        return "(" + ", ".join(_fmt_value(x) for x in v) + ")"
    if v is None:
        return "–"
    return str(v)


def summary_markdown(summary: Mapping[str, Any]) -> str:
    """The summary dict as a Markdown table, numbers to 4 significant digits (nested dicts flattened)."""

    def rows(d: Mapping[str, Any], prefix: str = "") -> list[str]:
        out = []
        for k, v in d.items():
            if isinstance(v, Mapping):
                out += rows(v, f"{prefix}{k}.")
            else:
                out.append(f"| {prefix}{k} | {_fmt_value(v)} |")
        return out

    head = []
    if "scenario" in summary:
        who = ", ".join(f"{k} {summary[k]}" for k in ("planner", "seed", "mode") if summary.get(k) is not None)
        head.append(f"**{summary['scenario']}**" + (f" ({who})" if who else ""))
    if "reached_goal" in summary:
        outcome = ("reached the goal" if summary["reached_goal"] else "missed the goal") + (
            ", COLLISION" if summary.get("collided") else ", no collision")
        head.append(outcome)
    if summary.get("J_plan") is not None and summary.get("J_sim") is not None:
        rel = summary.get("J_rel_diff")
        head.append(f"J_plan {_fmt_value(summary['J_plan'])}, J_sim {_fmt_value(summary['J_sim'])}"
                    + (f" ({100 * rel:+.2f} %)" if isinstance(rel, int | float) else ""))
    if "max_position_error_m" in summary:
        head.append(f"tracking error max {1e3 * summary['max_position_error_m']:.1f} mm, "
                    f"rms {1e3 * summary.get('rms_position_error_m', math.nan):.1f} mm")
    text = "# Summary\n\n" + ("  \n".join(head) + "\n\n" if head else "")
    return text + "| key | value |\n|---|---|\n" + "\n".join(rows(summary)) + "\n"


# ------------------------------------------------------------------------------------------- blueprint
def _accumulate(timeline: str) -> rrb.VisibleTimeRanges:
    return rrb.VisibleTimeRanges(timeline=timeline, start=rrb.TimeRangeBoundary.infinite(),
                                 end=rrb.TimeRangeBoundary.cursor_relative())


def map_view(scenario: Scenario, name: str = "Map (top-down, +x right, +y up)") -> rrb.Spatial3DView:
    """The top-down map view: a camera straight above the scene with +y up; the tree and the trail
    accumulate up to the time cursor, everything else shows its latest value."""
    eye, target = _layout(scenario).camera()
    return rrb.Spatial3DView(
        name=name, origin="/world",
        eye_controls=rrb.EyeControls3D(position=eye, look_target=target, eye_up=[0.0, 1.0, 0.0]),
        line_grid=rrb.LineGrid3D(visible=False),
        overrides={"/world/plan/tree/edges": _accumulate("plan_step"),
                   "/world/plan/tree/nodes": _accumulate("plan_step"),
                   "/world/sim/trail": _accumulate("sim_time")})


def _plot(name: str, contents: list[str], timeline_s: float | None, y: tuple[float, float] | None,
          ) -> rrb.TimeSeriesView:
    """A time-series view over the whole run; the title names the series (a legend box covers small plots)."""
    axis_x = None
    if timeline_s is not None and timeline_s > 0:  # the whole run, not a fixed window
        # margins so that the first and the last points (a run's end, the protocol's end) are not cut by the frame
        axis_x = rrb.TimeAxis(view_range=rrb.TimeRange(
            start=rrb.TimeRangeBoundary.absolute(seconds=-0.02 * timeline_s),
            end=rrb.TimeRangeBoundary.absolute(seconds=1.05 * timeline_s)))
    return rrb.TimeSeriesView(
        name=name, origin="/", contents=contents, axis_x=axis_x,
        axis_y=rrb.ScalarAxis(range=y) if y is not None else None,
        plot_legend=rrb.PlotLegend(visible=False))


def blueprint(scenario: Scenario, *, sim_end_s: float | None = None, plan_end_s: float | None = None,
              ranges: Mapping[str, tuple[float, float]] | None = None, has_plan: bool = True,
              timeline: str | None = None, play_state: str | None = None) -> rrb.Blueprint:
    """The recording's default layout: the map on the left; plots (by unit, whole run) and texts on the right.

    ``sim_end_s``: the simulation's last time (None: no simulation); ``plan_end_s``: the protocol's end;
    ``ranges``: y ranges of the simulation plots; ``timeline`` / ``play_state``: the time panel's (default:
    sim_time when there is a simulation, else plan_step).
    """
    ranges = dict(ranges or {})
    has_sim = sim_end_s is not None
    # Plots name their series in the title (a legend box would cover the data of a small plot); the ones with
    # long titles get the full width.
    sim_plots = rrb.Vertical(
        _plot("Tracking error (m): position (orange), cross-track (blue)",
              ["/sim/tracking/position_error_m", "/sim/tracking/cross_track_error_m"], sim_end_s, None),
        rrb.Horizontal(
            _plot("Heading error (rad)", ["/sim/tracking/heading_error_rad"], sim_end_s, ranges.get("heading")),
            _plot("Running cost C at the robot (cost/s)", ["/sim/cost/running"], sim_end_s, None)),
        rrb.Horizontal(
            _plot("J_sim (orange), J_plan (white)", ["/sim/cost/J_sim", "/sim/cost/J_plan"], sim_end_s, None),
            _plot("Actuator saturation (1 = at the limit)", ["/sim/wheels/saturated"], sim_end_s, (-0.1, 1.1))),
        _plot("Wheel speeds (rad/s): left (blue), right (orange); light = commanded, dark = measured",
              ["/sim/wheels/cmd", "/sim/wheels/meas"],
              sim_end_s, ranges.get("wheels")),
        name="Simulation (sim_time)")
    plan_plots = rrb.Vertical(
        _plot("Protocol: best J so far (line), J of each successful run (dots)",
              ["/plan/protocol/best_cost", "/plan/protocol/run_cost"], plan_end_s, None),
        _plot("Protocol: run outcome (1 = success, 0 = failure)", ["/plan/protocol/run_success"], plan_end_s,
              (-0.15, 1.15)),
        row_shares=[2.0, 1.0], name="Planning (plan_time)")
    plots = rrb.Tabs(sim_plots, plan_plots, active_tab=0 if has_sim else 1)
    texts = rrb.Tabs(
        rrb.TextDocumentView(name="Summary", origin="/info/summary_text"),
        rrb.TextDocumentView(name="Legend", origin="/info/legend"),
        rrb.TextDocumentView(name="Scenario", origin="/info/scenario"),
        rrb.TextDocumentView(name="Planner", origin="/info/planner"),
        rrb.TextDocumentView(name="Run parameters", origin="/info/params"),
    )  # the JSON texts (/info/summary, /info/robot, /info/meta) are in the streams panel
    if timeline is None:
        timeline = "sim_time" if has_sim else ("plan_step" if has_plan else "plan_time")
    return rrb.Blueprint(
        rrb.Horizontal(map_view(scenario), rrb.Vertical(plots, texts, row_shares=[2.6, 1.0]),
                       column_shares=[1.25, 1.0]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=timeline, play_state=play_state),
    )


# ------------------------------------------------------------------------------------------- writer
def _result_label(plan: PlanResult | None, sim: SimResult | None, summary: Mapping[str, Any] | None) -> str:
    if sim is not None:
        return "success" if (sim.reached_goal and not sim.collided) else "failure"
    if summary is not None and "success" in summary:
        return "success" if summary["success"] else "failure"
    if plan is not None:
        return "success" if plan.success else "failure"
    return "unknown"


def _final_path_times(tree_step: int | None, protocol: ProtocolResult | None, sim: SimResult | None,
                      ) -> dict[str, float | int]:
    """When the best path exists: at the tree's last step, at the end of the best run, from the simulation's start."""
    times: dict[str, float | int] = {"plan_step": tree_step or 0}
    if protocol is not None and protocol.best_index is not None and protocol.runs:
        times["plan_time"] = float(protocol.runs[protocol.best_index].end_s)
    if sim is not None and len(sim.time_s):
        times["sim_time"] = float(np.asarray(sim.time_s)[0])
    return times


def _log_all(rec: rr.RecordingStream, scenario: Scenario, plan: PlanResult | None, protocol: ProtocolResult | None,
             sim: SimResult | None, summary: Mapping[str, Any] | None, running_cost: RunningCost | None,
             params: Mapping[str, Any] | None, reference: PlanResult | None, created: str) -> None:
    params = dict(params or {})
    planner_name = params.get("planner") or (plan.planner if plan is not None else None)
    meta = {"format": "costaware-recording", "format_version": FORMAT_VERSION, "scenario": scenario.name,
            "planner": planner_name, "seed": params.get("seed"), "created_utc": created,
            "result": _result_label(plan, sim, summary), "mode": sim.mode if sim is not None else None,
            "has_plan": plan is not None, "has_sim": sim is not None, "has_protocol": protocol is not None}
    rec.log("/info/meta", _json_text(meta), static=True)
    try:
        toml = scenario.to_toml()
    except Exception as exc:  # noqa: BLE001 - a scenario without a raw table still records
        toml = f"# scenario {scenario.name}: TOML not available ({exc})"
    rec.log("/info/scenario", rr.TextDocument(toml, media_type="text/plain"), static=True)
    rec.log("/info/params", _json_text(params), static=True)
    if plan is not None:
        rec.log("/info/planner", _json_text(_plan_info(plan)), static=True)

    lay = _layout(scenario)
    _log_static_world(rec, scenario, lay)
    _axes(rec, lay)
    legend = _log_costmap(rec, scenario.costmap, lay)
    rec.log("/info/legend", rr.TextDocument(_legend_text(legend), media_type="text/markdown"), static=True)
    rec.log("/info/robot", _json_text(_robot_info()), static=True)

    tree_step = None
    if plan is not None:
        if plan.tree is not None:
            tree_step = _log_tree(rec, plan.tree)
        _log_ce(rec, (plan.extras or {}).get("ce_samples"))
    times = _final_path_times(tree_step, protocol, sim)
    if plan is not None and plan.states is not None and len(plan.states) >= 2:
        _log_path(rec, "/world/plan/path", plan.states, times, Z["plan"], COLORS["plan"], _ui("plan"))
    if reference is not None and reference.states is not None and len(reference.states) >= 2:
        _log_path(rec, f"/world/reference/{_slug(reference.planner or 'reference')}/path", reference.states, times,
                  Z["reference"], COLORS["reference"], _ui("reference"))
    if protocol is not None:
        _log_protocol(rec, protocol)
    ranges: dict[str, tuple[float, float]] = {}
    if sim is not None:
        ranges = _log_sim(rec, scenario, sim, running_cost, lay)
    if summary is not None:
        rec.log("/info/summary", _json_text(summary), static=True)
        rec.log("/info/summary_text", rr.TextDocument(summary_markdown(summary), media_type="text/markdown"),
                static=True)
        nums = _flatten_numbers(summary)
        if nums:
            rec.log("/summary", rr.AnyValues(**nums), static=True)
    sim_end = float(np.asarray(sim.time_s)[-1]) if sim is not None and len(sim.time_s) else None
    plan_end = float(protocol.elapsed_s) if protocol is not None else None
    rec.send_blueprint(blueprint(scenario, sim_end_s=sim_end, plan_end_s=plan_end, ranges=ranges,
                                 has_plan=plan is not None and plan.tree is not None),
                       make_active=True, make_default=True)


def write_recording(path: str | Path, scenario: Scenario, plan: PlanResult | None = None,
                    protocol: ProtocolResult | None = None, sim: SimResult | None = None,
                    summary: Mapping[str, Any] | None = None, running_cost: RunningCost | None = None,
                    params: Mapping[str, Any] | None = None, reference: PlanResult | None = None,
                    exclusive: bool = False) -> Path:
    """Write the recording of one run to ``path`` (see the module docstring for its contents).

    Args:
        path: the ``.rrd`` file to write; its folder must exist.
        scenario: the scenario that was planned on and executed.
        plan: the plan that was executed (its tree, CE samples in ``extras``, best path).
        protocol: the deadline protocol's result (every run, the best-so-far curve).
        sim: the MuJoCo execution of ``plan``.
        summary: the numbers ``--json`` prints (JSON-able dict).
        running_cost: cost per second at points (N, 2) -> (N,) for the running-cost, J_sim and J_plan series;
            default: the scenario's ``objective.running_cost``.
        params: run parameters (planner, seed, mode, ... as given on the command line), logged as text;
            ``params["planner"]`` and ``params["seed"]`` go into the file's metadata.
        reference: another plan whose path is shown for comparison (e.g. the lattice planner's).
        exclusive: never replace an existing file: if ``path`` exists, write ``<stem>-1.rrd`` (and so on)
            instead (for generated names, see :func:`default_recording_path`); otherwise ``path`` is replaced.

    Returns the final path. Raises :class:`RecordingWriteError` (one line) if the folder is missing or not
    writable or the written file does not read back; no file is left under ``path`` then, nor on Ctrl-C.
    """
    if running_cost is None and sim is not None:
        running_cost = scenario.objective.running_cost
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise RecordingWriteError(f"{path}: cannot write the recording: the folder {folder} does not exist")
    try:
        fd, tmp_name = tempfile.mkstemp(dir=folder, prefix=f".{path.name}.", suffix=".part")
        os.close(fd)
    except OSError as exc:
        raise RecordingWriteError(f"{path}: cannot write the recording in {folder}: {exc.strerror}") from None
    tmp = Path(tmp_name)
    created = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    rec = rr.RecordingStream(APPLICATION_ID, make_default=False, make_thread_default=False)
    try:
        rec.set_log_tick_enabled(False)  # only the timelines of the module docstring
        rec.set_log_time_enabled(False)
        rec.save(tmp)
        rec.send_recording_name(path.stem)
        _log_all(rec, scenario, plan, protocol, sim, summary, running_cost, params, reference, created)
        rec.flush()
        rec.disconnect()
        _verify(tmp, path)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; a log file is as readable as any other
        path = _publish(tmp, path, exclusive)
    except BaseException:
        try:
            rec.disconnect()  # type: ignore[possibly-undefined]
        except Exception:  # noqa: BLE001
            pass
        tmp.unlink(missing_ok=True)
        raise
    return path


def _verify(tmp: Path, final: Path) -> None:
    """The written file must be a complete recording (footer and manifest present)."""
    try:
        size = tmp.stat().st_size
        store = rr.chunk.RrdReader(tmp).store()
        n = len(store)
    except Exception as exc:  # noqa: BLE001 - the reader raises several types
        raise RecordingWriteError(f"{final}: the recording did not read back ({type(exc).__name__}: "
                                  f"{str(exc).splitlines()[0] if str(exc) else ''}); disk full?") from None
    if size == 0 or n == 0:
        raise RecordingWriteError(f"{final}: the recording is empty after writing; disk full?")
