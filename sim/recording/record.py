"""Write one Rerun recording (``.rrd``) per planning / simulation run.

Only this module and :mod:`sim.recording.logs` import ``rerun``. A recording is written to a temporary name in the
target folder and renamed once it is complete and re-readable, so a failure or Ctrl-C never leaves a
truncated file under the final name.

Entity hierarchy (all lengths in m, angles in rad, times in s; ``[S]`` = static, logged once;
``[plan_step]`` / ``[plan_time]`` / ``[sim_time]`` = the timeline the data is on)::

    /info/meta                      [S] TextDocument, JSON: format, scenario, planner, seed, created_utc,
                                        result ("success" / "failure" / "planned" / "unknown"), mode
    /info/scenario                  [S] TextDocument, the scenario as TOML (Scenario.to_toml())
    /info/planner                   [S] TextDocument, JSON: planner name, parameters, stats
    /info/params                    [S] TextDocument, JSON: the run parameters passed in (CLI options)
    /info/robot                     [S] TextDocument, JSON: robot parameters from models/diffdrive.xml
    /info/costmap_legend            [S] TextDocument: colormap and the value range of the cost map
    /info/summary                   [S] TextDocument, JSON: the summary dict (what ``--json`` prints)
    /world                          [S] ViewCoordinates RIGHT_HAND_Z_UP (x east, y north, z up)
    /world/costmap                  [S] GridMap, U8 "L" with Viridis colormap: 0 -> value min, 255 -> max;
                                        one cell per cost-map node (cell centred on the node), plus
                                        AnyValues value_min, value_max, nx, ny, hx, hy, extent
    /world/workspace                [S] LineStrips3D, the workspace rectangle
    /world/obstacles/circles        [S] Cylinders3D (0.5 m high)
    /world/obstacles/rectangles     [S] Boxes3D
    /world/obstacles/zones          [S] LineStrips3D, soft-obstacle zone outlines (obstacle grown by r)
    /world/start                    [S] Arrows3D + Points3D, start pose
    /world/goal                     [S] LineStrips3D (goal circle) + Points3D (centre)
    /world/plan/tree/edges          [plan_step] LineStrips3D, one row per node: the edge into node i at
                                        plan_step = i (the blueprint accumulates them: the tree grows)
    /world/plan/tree/nodes          [plan_step] Points3D, node i at plan_step = i
    /world/plan/ce/samples          [plan_step] LineStrips3D, subsampled CE samples of an extension
    /world/plan/ce/elites           [plan_step] LineStrips3D, its elites
    /world/plan/path                [S] LineStrips3D, the planner's best path (PlanResult.states)
    /world/reference/<name>/path    [S] LineStrips3D, a reference planner's path (e.g. the lattice)
    /world/robot                    [sim_time] Transform3D (translation x, y, 0; quaternion yaw), every
                                        control tick: the chassis pose
    /world/robot/geometry/*         [S] Boxes3D / Cylinders3D / Ellipsoids3D: visual geoms of the MJCF
                                        model in the chassis frame; footprint: LineStrips3D circle
    /world/sim/trail                [sim_time] Points3D, chassis position every tick (accumulated)
    /world/sim/reference            [sim_time] Transform3D of the planned reference pose, every tick,
                                        plus a static Arrows3D
    /world/sim/path                 [S] LineStrips3D, the whole simulated chassis path
    /plan/protocol/best_cost        [plan_time] Scalars, best cost so far of the deadline protocol
    /plan/protocol/run_cost         [plan_time] Scalars, J of each run at its end time
    /plan/protocol/run_success      [plan_time] Scalars, 1 / 0 for each run at its end time
    /sim/tracking/position_error_m      [sim_time] Scalars (SimResult.position_error_m)
    /sim/tracking/heading_error_rad     [sim_time] Scalars (SimResult.heading_error_rad)
    /sim/tracking/cross_track_error_m   [sim_time] Scalars
    /sim/wheels/cmd/left|right          [sim_time] Scalars, commanded wheel speeds (rad/s)
    /sim/wheels/meas/left|right         [sim_time] Scalars, measured wheel speeds (rad/s)
    /sim/wheels/saturated               [sim_time] Scalars, 1 when the actuators saturated
    /sim/cost/running                   [sim_time] Scalars, running cost at the chassis (cost/s)
    /sim/cost/J_sim                     [sim_time] Scalars, running cost integrated along the chassis
                                        (trapezoid; last interval cut at the goal entry, as sim.execution.execute)
    /sim/cost/J_plan                    [sim_time] Scalars, running cost integrated along the reference
                                        until the reference enters the goal disk
    /summary/<key>                  [sim_time, at the last tick; plan_time if no sim] Scalars, each
                                        numeric (or boolean) entry of the summary dict, nested keys
                                        joined with "/"

CE samples are read from ``PlanResult.extras["ce_samples"]``: a list of dicts
``{"step": int, "samples": (S, L, 2 or 3) array, "elites": (E, L, 2 or 3) array}``; ``step`` is the
plan_step (tree node index) of the extension. At most :data:`MAX_CE_STEPS` entries (evenly spread),
:data:`MAX_CE_SAMPLES` samples and :data:`MAX_CE_ELITES` elites each, :data:`MAX_TRAJ_POINTS` points per
trajectory are written.

The protocol result is duck-typed: ``protocol.runs`` (objects or dicts with a start time, an end time,
``success`` and a cost ``J`` / ``cost``) and a best-so-far curve ``protocol.best_so_far`` (or
``best_curve`` / ``curve``) as (time s, cost) pairs.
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
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

__all__ = [
    "APPLICATION_ID",
    "FORMAT_VERSION",
    "RecordingWriteError",
    "default_recording_path",
    "write_recording",
]

APPLICATION_ID = "costaware"
FORMAT_VERSION = 1
MAX_CE_STEPS = 25
MAX_CE_SAMPLES = 24
MAX_CE_ELITES = 8
MAX_TRAJ_POINTS = 60
TRAIL_Z, PATH_Z, TREE_Z, ZONE_Z = 0.03, 0.02, 0.01, 0.005
OBSTACLE_HEIGHT_M = 0.5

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


def _get(obj: Any, *names: str, default: Any = None) -> Any:
    for n in names:
        if isinstance(obj, Mapping) and n in obj:
            return obj[n]
        if hasattr(obj, n):
            return getattr(obj, n)
    return default


def _xyz(xy: np.ndarray, z: float) -> np.ndarray:
    xy = np.asarray(xy, dtype=np.float64)
    return np.column_stack([xy[:, 0], xy[:, 1], np.full(len(xy), z)]).astype(np.float32)


def _decimate(traj: np.ndarray, n_max: int) -> np.ndarray:
    traj = np.asarray(traj)
    if len(traj) <= n_max:
        return traj
    idx = np.unique(np.linspace(0, len(traj) - 1, n_max).round().astype(int))
    return traj[idx]


def _circle(cx: float, cy: float, r: float, z: float, n: int = 64) -> np.ndarray:
    a = np.linspace(0.0, 2.0 * math.pi, n + 1)
    return _xyz(np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a)]), z)


def _rounded_rect(ob: Any, grow: float, z: float, n_arc: int = 12) -> np.ndarray:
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


def _strips_arrow(strips: list[np.ndarray]) -> pa.Array:
    """Line strips (each (L_i, 3)) as one Arrow LineStrip3D array, built without a Python loop per point."""
    if not strips:
        return _strips_arrow_flat(np.zeros((0, 3), np.float32), [])
    return _strips_arrow_flat(np.concatenate([np.asarray(s, dtype=np.float32).reshape(-1, 3) for s in strips]),
                              [len(s) for s in strips])


def _yaw_quat(theta: np.ndarray) -> np.ndarray:
    th = np.asarray(theta, dtype=np.float64)
    return np.column_stack([np.zeros_like(th), np.zeros_like(th), np.sin(th / 2), np.cos(th / 2)])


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


# ------------------------------------------------------------------------------------------- static
def _log_static_world(rec: rr.RecordingStream, scenario: Any) -> None:
    rec.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    ws = scenario.workspace
    rect = np.array([[ws.xmin, ws.ymin], [ws.xmax, ws.ymin], [ws.xmax, ws.ymax], [ws.xmin, ws.ymax],
                     [ws.xmin, ws.ymin]])
    rec.log("/world/workspace", rr.LineStrips3D([_xyz(rect, ZONE_Z)], colors=[200, 200, 200], radii=0.05),
            static=True)

    circles = [o for o in scenario.world.obstacles if hasattr(o, "radius")]
    rects = [o for o in scenario.world.obstacles if not hasattr(o, "radius")]
    zr = float(scenario.world.zone_radius)
    if circles:
        rec.log("/world/obstacles/circles", rr.Cylinders3D(
            lengths=[OBSTACLE_HEIGHT_M] * len(circles), radii=[o.radius for o in circles],
            centers=[[o.cx, o.cy, OBSTACLE_HEIGHT_M / 2] for o in circles], colors=[120, 70, 40],
            fill_mode="solid"), static=True)
    if rects:
        rec.log("/world/obstacles/rectangles", rr.Boxes3D(
            half_sizes=[[o.half_x, o.half_y, OBSTACLE_HEIGHT_M / 2] for o in rects],
            centers=[[o.cx, o.cy, OBSTACLE_HEIGHT_M / 2] for o in rects],
            quaternions=_yaw_quat(np.array([o.angle for o in rects])), colors=[120, 70, 40],
            fill_mode="solid"), static=True)
    zones = [_circle(o.cx, o.cy, o.radius + zr, ZONE_Z) for o in circles]
    zones += [_rounded_rect(o, zr, ZONE_Z) for o in rects]
    if zones:
        rec.log("/world/obstacles/zones", rr.LineStrips3D(zones, colors=[255, 150, 0], radii=0.04), static=True)

    sx, sy, sth = (float(v) for v in scenario.start)
    rec.log("/world/start", rr.Arrows3D(origins=[[sx, sy, PATH_Z]], vectors=[[math.cos(sth), math.sin(sth), 0.0]],
                                        colors=[0, 120, 255], radii=0.06), static=True)
    rec.log("/world/start", rr.Points3D([[sx, sy, PATH_Z]], colors=[0, 120, 255], radii=0.15, labels=["start"]),
            static=True)
    gx, gy = (float(v) for v in scenario.goal)
    rec.log("/world/goal", rr.LineStrips3D([_circle(gx, gy, float(scenario.goal_radius), PATH_Z)],
                                           colors=[0, 200, 0], radii=0.05), static=True)
    rec.log("/world/goal", rr.Points3D([[gx, gy, PATH_Z]], colors=[0, 200, 0], radii=0.15, labels=["goal"]),
            static=True)


def _log_costmap(rec: rr.RecordingStream, cmap: Any) -> None:
    grid = np.asarray(cmap.grid, dtype=float)
    ny, nx = grid.shape
    xmin, xmax, ymin, ymax = cmap.extent
    hx, hy = (xmax - xmin) / (nx - 1), (ymax - ymin) / (ny - 1)
    lo, hi = float(grid.min()), float(grid.max())
    if abs(hx - hy) > 1e-3 * max(hx, hy):  # GridMap cells are square: resample on the finer spacing
        h = min(hx, hy)
        xs = np.linspace(xmin, xmax, int(round((xmax - xmin) / h)) + 1)
        ys = np.linspace(ymin, ymax, int(round((ymax - ymin) / h)) + 1)
        gx, gy = np.meshgrid(xs, ys)
        grid = np.asarray(cmap.values_xy(gx, gy), dtype=float)
        ny, nx = grid.shape
        hx = hy = h
    span = hi - lo if hi > lo else 1.0
    u8 = ((grid - lo) * (255.0 / span) + 0.5).astype(np.uint8)  # grid values lie in [lo, hi]
    rec.log("/world/costmap", rr.GridMap(
        data=np.ascontiguousarray(u8).tobytes(),
        format=rr.components.ImageFormat(width=nx, height=ny, color_model="L", channel_datatype="U8"),
        cell_size=hx, translation=[xmin - hx / 2, ymin - hy / 2, 0.0], colormap="Viridis"), static=True)
    rec.log("/world/costmap", rr.AnyValues(value_min=lo, value_max=hi, nx=nx, ny=ny, hx=hx, hy=hy,
                                           extent=np.array([xmin, xmax, ymin, ymax])), static=True)
    rec.log("/info/costmap_legend", rr.TextDocument(
        f"# Cost map\n\nColormap Viridis, linear: dark = {lo:.6g}, bright = {hi:.6g} (map units).\n\n"
        f"{nx} x {ny} nodes, spacing {hx:.4g} m x {hy:.4g} m, extent x [{xmin:g}, {xmax:g}], "
        f"y [{ymin:g}, {ymax:g}] m.", media_type="text/markdown"), static=True)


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


def _log_robot_geometry(rec: rr.RecordingStream) -> dict[str, Any]:
    from sim.execution.arena import nominal_robot_params

    boxes, cyls, spheres = _robot_geometry()
    if boxes:
        rec.log("/world/robot/geometry/boxes", rr.Boxes3D(
            half_sizes=[e[3] for e in boxes], centers=[e[0] for e in boxes], quaternions=[e[1] for e in boxes],
            colors=[e[2] for e in boxes], fill_mode="solid"), static=True)
    if cyls:
        rec.log("/world/robot/geometry/wheels", rr.Cylinders3D(
            lengths=[2 * e[3][1] for e in cyls], radii=[e[3][0] for e in cyls], centers=[e[0] for e in cyls],
            quaternions=[e[1] for e in cyls], colors=[e[2] for e in cyls], fill_mode="solid"), static=True)
    if spheres:
        rec.log("/world/robot/geometry/casters", rr.Ellipsoids3D(
            half_sizes=[[e[3][0]] * 3 for e in spheres], centers=[e[0] for e in spheres],
            colors=[e[2] for e in spheres], fill_mode="solid"), static=True)
    params = nominal_robot_params()
    rec.log("/world/robot/geometry/footprint", rr.LineStrips3D(
        [_circle(0.0, 0.0, params.footprint_radius_m, TRAIL_Z)], colors=[255, 255, 255], radii=0.01), static=True)
    return dataclasses.asdict(params)


# ------------------------------------------------------------------------------------------- planner
def _strip(states: np.ndarray, z: float) -> np.ndarray:
    s = np.asarray(states, dtype=float)
    return _xyz(s[:, :2], z) if len(s) else np.zeros((0, 3), np.float32)


def _log_tree(rec: rr.RecordingStream, tree: Any) -> None:
    nodes = np.asarray(tree.nodes, dtype=float)
    m = len(nodes)
    if m == 0:
        return
    edges = list(tree.edges)
    first = 0 if len(edges) == m else 1  # edges[i] is the edge into node i + first
    steps = np.arange(m)
    idx = rr.TimeColumn("plan_step", sequence=steps)
    rec.send_columns("/world/plan/tree/nodes", indexes=[idx],
                     columns=rr.Points3D.columns(positions=_xyz(nodes[:, :2], TREE_Z)))
    keep = [(i + first, np.asarray(e, dtype=float)) for i, e in enumerate(edges)]
    keep = [(i, e) for i, e in keep if e.ndim == 2 and len(e) >= 2]
    if keep:
        flat = np.concatenate([e[:, :2] for _, e in keep])
        pts = np.empty((len(flat), 3), dtype=np.float32)
        pts[:, :2] = flat
        pts[:, 2] = TREE_Z
        rec.send_columns("/world/plan/tree/edges",
                         indexes=[rr.TimeColumn("plan_step", sequence=[i for i, _ in keep])],
                         columns=rr.LineStrips3D.columns(strips=_strips_arrow_flat(pts, [len(e) for _, e in keep])))
        rec.log("/world/plan/tree/edges", rr.LineStrips3D.from_fields(colors=[150, 150, 150], radii=0.02),
                static=True)
    rec.log("/world/plan/tree/nodes", rr.Points3D.from_fields(colors=[110, 110, 110], radii=0.04), static=True)


def _log_ce(rec: rr.RecordingStream, entries: Any) -> int:
    entries = [e for e in (entries or []) if isinstance(e, Mapping) and "step" in e]
    if not entries:
        return 0
    if len(entries) > MAX_CE_STEPS:
        keep = np.unique(np.linspace(0, len(entries) - 1, MAX_CE_STEPS).round().astype(int))
        entries = [entries[i] for i in keep]
    for key, n_max, color in (("samples", MAX_CE_SAMPLES, [120, 170, 255, 110]),
                              ("elites", MAX_CE_ELITES, [255, 60, 200, 255])):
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
            pts[..., 2] = TREE_Z + 0.002
            steps.append(int(e["step"]))
            pts_all.append(pts.reshape(-1, 3))
            lengths += [pts.shape[1]] * pts.shape[0]
            per_row.append(pts.shape[0])
        if not steps:
            continue
        strips = _strips_arrow_flat(np.concatenate(pts_all), lengths)
        rec.send_columns(f"/world/plan/ce/{key}", indexes=[rr.TimeColumn("plan_step", sequence=steps)],
                         columns=rr.LineStrips3D.columns(strips=strips).partition(per_row))
        rec.log(f"/world/plan/ce/{key}", rr.LineStrips3D.from_fields(colors=np.array(color, np.uint8), radii=0.015),
                static=True)
    return len(entries)


def _plan_info(plan: Any) -> dict[str, Any]:
    return {"planner": _get(plan, "planner"), "params": _get(plan, "params", default={}),
            "success": _get(plan, "success"), "cost": _get(plan, "cost"), "mean_cost": _get(plan, "mean_cost"),
            "length": _get(plan, "length"), "duration": _get(plan, "duration"),
            "feasible": _get(plan, "feasible"), "stats": _get(plan, "stats", default={}),
            "tree_size": getattr(_get(plan, "tree"), "size", None)}


def _log_protocol(rec: rr.RecordingStream, protocol: Any) -> None:
    curve = _get(protocol, "best_so_far", "best_curve", "curve", "best_cost_curve", default=None)
    if curve is not None and len(curve):
        c = np.asarray([(float(t), float(j)) for t, j in curve], dtype=float)
        ok = np.isfinite(c[:, 1])
        if ok.any():
            rec.send_columns("/plan/protocol/best_cost",
                             indexes=[rr.TimeColumn("plan_time", duration=c[ok, 0])],
                             columns=rr.Scalars.columns(scalars=c[ok, 1]))
    runs = _get(protocol, "runs", default=None) or []
    t_end, cost, succ = [], [], []
    for r in runs:
        te = _get(r, "end_s", "end_time_s", "end", "t_end", "end_time", "finished_s")
        j = _get(r, "J", "cost", "j")
        if te is None:
            continue
        t_end.append(float(te))
        cost.append(float(j) if j is not None else math.nan)
        succ.append(1.0 if _get(r, "success", default=False) else 0.0)
    if t_end:
        idx = [rr.TimeColumn("plan_time", duration=t_end)]
        rec.send_columns("/plan/protocol/run_success", indexes=idx, columns=rr.Scalars.columns(scalars=succ))
        cost_arr = np.asarray(cost)
        ok = np.isfinite(cost_arr)
        if ok.any():
            rec.send_columns("/plan/protocol/run_cost",
                             indexes=[rr.TimeColumn("plan_time", duration=np.asarray(t_end)[ok])],
                             columns=rr.Scalars.columns(scalars=cost_arr[ok]))


# ------------------------------------------------------------------------------------------- sim
def _scalars(rec: rr.RecordingStream, path: str, idx: list, values: np.ndarray) -> None:
    rec.send_columns(path, indexes=idx, columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)))


def _log_sim(rec: rr.RecordingStream, scenario: Any, sim: Any, running_cost: RunningCost | None) -> None:
    t = np.asarray(sim.time_s, dtype=float)
    pose = np.asarray(sim.pose, dtype=float)
    ref = np.asarray(sim.ref_pose, dtype=float)
    idx = [rr.TimeColumn("sim_time", duration=t)]
    rec.send_columns("/world/robot", indexes=idx, columns=rr.Transform3D.columns(
        translation=np.column_stack([pose[:, 0], pose[:, 1], np.zeros(len(t))]), quaternion=_yaw_quat(pose[:, 2])))
    rec.send_columns("/world/sim/trail", indexes=idx, columns=rr.Points3D.columns(positions=_xyz(pose, TRAIL_Z)))
    rec.log("/world/sim/trail", rr.Points3D.from_fields(colors=[30, 144, 255], radii=0.03), static=True)
    rec.send_columns("/world/sim/reference", indexes=idx, columns=rr.Transform3D.columns(
        translation=np.column_stack([ref[:, 0], ref[:, 1], np.zeros(len(t))]), quaternion=_yaw_quat(ref[:, 2])))
    rec.log("/world/sim/reference", rr.Arrows3D(origins=[[0, 0, PATH_Z]], vectors=[[0.4, 0, 0]],
                                                colors=[255, 80, 80], radii=0.03), static=True)
    rec.log("/world/sim/path", rr.LineStrips3D([_xyz(pose, TRAIL_Z)], colors=[30, 144, 255], radii=0.02),
            static=True)

    _scalars(rec, "/sim/tracking/position_error_m", idx, sim.position_error_m)
    _scalars(rec, "/sim/tracking/heading_error_rad", idx, sim.heading_error_rad)
    _scalars(rec, "/sim/tracking/cross_track_error_m", idx, sim.cross_track_error_m)
    cmd = np.asarray(sim.wheel_cmd_rad_s, dtype=float)
    meas = np.asarray(sim.wheel_meas_rad_s, dtype=float)
    for k, side in enumerate(("left", "right")):
        _scalars(rec, f"/sim/wheels/cmd/{side}", idx, cmd[:, k])
        _scalars(rec, f"/sim/wheels/meas/{side}", idx, meas[:, k])
    _scalars(rec, "/sim/wheels/saturated", idx, np.asarray(sim.saturated, dtype=float))

    if running_cost is not None:
        c_pose = np.asarray(running_cost(pose[:, :2]), dtype=float)
        _scalars(rec, "/sim/cost/running", idx, c_pose)
        goal = tuple(float(v) for v in scenario.goal)
        gr = float(scenario.goal_radius)
        j_sim = cumulative_cost(running_cost, t, pose[:, :2], goal if sim.reached_goal else None, gr, c_pose)
        _scalars(rec, "/sim/cost/J_sim", idx, j_sim)
        _scalars(rec, "/sim/cost/J_plan", idx, cumulative_cost(running_cost, t, ref[:, :2], goal, gr))


def _flatten_numbers(d: Mapping[str, Any], prefix: str = "") -> dict[str, float]:
    out: dict[str, float] = {}
    for k, v in d.items():
        key = f"{prefix}{_slug(k)}"
        if isinstance(v, Mapping):
            out.update(_flatten_numbers(v, key + "/"))
        elif isinstance(v, bool | np.bool_):
            out[key] = float(v)
        elif isinstance(v, int | float | np.integer | np.floating) and math.isfinite(float(v)):
            out[key] = float(v)
    return out


def _blueprint(scenario: Any, has_sim: bool) -> rrb.Blueprint:
    ws = scenario.workspace
    cx, cy = (ws.xmin + ws.xmax) / 2, (ws.ymin + ws.ymax) / 2
    height = 1.3 * max(ws.xmax - ws.xmin, ws.ymax - ws.ymin)
    accumulate = [rrb.VisibleTimeRange(tl, start=rrb.TimeRangeBoundary.infinite(),
                                       end=rrb.TimeRangeBoundary.cursor_relative())
                  for tl in ("plan_step", "sim_time")]
    map_view = rrb.Spatial3DView(
        name="Map (top-down)", origin="/world",
        eye_controls=rrb.EyeControls3D(position=[cx, cy - 1e-3 * height, height], look_target=[cx, cy, 0.0],
                                       eye_up=[0.0, 0.0, 1.0]),
        time_ranges=accumulate)
    series = rrb.Vertical(
        rrb.TimeSeriesView(name="Tracking error", origin="/sim/tracking"),
        rrb.TimeSeriesView(name="Cost (running, J_sim, J_plan)", origin="/sim/cost"),
        rrb.TimeSeriesView(name="Wheel speeds (rad/s)", origin="/sim/wheels"),
        rrb.TimeSeriesView(name="Protocol: best cost so far", origin="/plan/protocol"),
    )
    texts = rrb.Tabs(
        rrb.TextDocumentView(name="Summary", origin="/info/summary"),
        rrb.TextDocumentView(name="Scenario", origin="/info/scenario"),
        rrb.TextDocumentView(name="Planner", origin="/info/planner"),
        rrb.TextDocumentView(name="Run parameters", origin="/info/params"),
        rrb.TextDocumentView(name="Cost map legend", origin="/info/costmap_legend"),
        rrb.TextDocumentView(name="Robot", origin="/info/robot"),
    )
    return rrb.Blueprint(
        rrb.Horizontal(map_view, rrb.Vertical(series, texts, row_shares=[3, 1]), column_shares=[3, 2]),
        rrb.TimePanel(timeline="sim_time" if has_sim else "plan_step"),
        collapse_panels=False,
    )


# ------------------------------------------------------------------------------------------- writer
def _result_label(plan: Any, sim: Any, summary: Mapping[str, Any] | None) -> str:
    if sim is not None:
        return "success" if (sim.reached_goal and not sim.collided) else "failure"
    if summary is not None and "success" in summary:
        return "success" if summary["success"] else "failure"
    if plan is not None:
        return "success" if _get(plan, "success") else "failure"
    return "unknown"


def _log_all(rec: rr.RecordingStream, scenario: Any, plan: Any, protocol: Any, sim: Any,
             summary: Mapping[str, Any] | None, running_cost: RunningCost | None,
             params: Mapping[str, Any] | None, reference: Any, created: str) -> None:
    params = dict(params or {})
    planner_name = params.get("planner") or (_get(plan, "planner") if plan is not None else None)
    meta = {"format": "costaware-recording", "format_version": FORMAT_VERSION, "scenario": scenario.name,
            "planner": planner_name, "seed": params.get("seed"), "created_utc": created,
            "result": _result_label(plan, sim, summary), "mode": getattr(sim, "mode", None),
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

    _log_static_world(rec, scenario)
    _log_costmap(rec, scenario.costmap)
    rec.log("/info/robot", _json_text(_log_robot_geometry(rec)), static=True)

    if plan is not None:
        tree = _get(plan, "tree")
        if tree is not None:
            _log_tree(rec, tree)
        _log_ce(rec, (_get(plan, "extras", default={}) or {}).get("ce_samples"))
        states = _get(plan, "states")
        if states is not None and len(states) >= 2:
            rec.log("/world/plan/path", rr.LineStrips3D([_strip(states, PATH_Z)], colors=[255, 40, 40], radii=0.06),
                    static=True)
    if reference is not None:
        name = _slug(_get(reference, "planner", default="reference") or "reference")
        states = _get(reference, "states")
        if states is not None and len(states) >= 2:
            rec.log(f"/world/reference/{name}/path",
                    rr.LineStrips3D([_strip(states, PATH_Z)], colors=[0, 220, 220], radii=0.05), static=True)
    if protocol is not None:
        _log_protocol(rec, protocol)
    if sim is not None:
        _log_sim(rec, scenario, sim, running_cost)
    if summary is not None:
        rec.log("/info/summary", _json_text(summary), static=True)
        nums = _flatten_numbers(summary)
        if sim is not None and len(sim.time_s):
            rec.set_time("sim_time", duration=float(np.asarray(sim.time_s)[-1]))
        else:
            rec.set_time("plan_time", duration=0.0)
        for key, v in nums.items():
            rec.log(f"/summary/{key}", rr.Scalars(v))
        rec.reset_time()
    rec.send_blueprint(_blueprint(scenario, sim is not None), make_active=True, make_default=True)


def write_recording(path: str | Path, scenario: Any, plan: Any = None, protocol: Any = None, sim: Any = None,
                    summary: Mapping[str, Any] | None = None, running_cost: RunningCost | None = None,
                    params: Mapping[str, Any] | None = None, reference: Any = None,
                    exclusive: bool = False) -> Path:
    """Write the recording of one run to ``path`` (see the module docstring for its contents).

    Args:
        path: the ``.rrd`` file to write; its folder must exist.
        scenario: the :class:`planner.scenario.Scenario`.
        plan: the :class:`PlanResult` that was executed (tree, CE samples in ``extras``, best path).
        protocol: the deadline-protocol result (``runs``, ``best_so_far``), duck-typed.
        sim: the :class:`sim.execution.execute.SimResult`.
        summary: the numbers ``--json`` prints (JSON-able dict).
        running_cost: cost per second at points (N, 2) -> (N,), e.g. ``scenario.objective.running_cost``;
            needed for the running-cost, J_sim and J_plan series.
        params: run parameters (planner, seed, mode, ... as given on the command line), logged as text;
            ``params["planner"]`` and ``params["seed"]`` go into the file's metadata.
        reference: another PlanResult whose path is shown for comparison (e.g. the lattice planner's).
        exclusive: never replace an existing file: if ``path`` exists, write ``<stem>-1.rrd`` (and so on)
            instead (for generated names, see :func:`default_recording_path`); otherwise ``path`` is replaced.

    Returns the final path. Raises :class:`RecordingWriteError` (one line) if the folder is missing or not
    writable or the written file does not read back; no file is left under ``path`` then, nor on Ctrl-C.
    """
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
