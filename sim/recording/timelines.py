"""The data on the timelines: the planner's search on plan_step, the deadline protocol on plan_time, the
simulated run on sim_time, and the final paths on each timeline from the moment they exist (see
docs/recording.md).

Large inputs are thinned so that a recording stays small: CE samples are read from
``PlanResult.extras["ce_samples"]`` (a list of ``{"step", "samples", "elites"}`` dicts) and cut to the MAX_CE_*
limits; the trail, the whole executed path and the smooth cost series are written at TRAIL_RATE_HZ and the last
tick, poses, tracking errors and wheel data at every tick.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr

from planner.model.result import PlanResult, Tree
from planner.model.scenario import Scenario
from planner.protocol import ProtocolResult
from sim.execution.execute import RunningCost, SimResult
from sim.recording.geometry import Layout, xyz, yaw_quat
from sim.recording.names import slug
from sim.recording.robot import log_robot
from sim.recording.style import COLORS, SERIES, Z, ui

__all__ = [
    "MAX_CE_ELITES",
    "MAX_CE_SAMPLES",
    "MAX_CE_STEPS",
    "MAX_TRAJ_POINTS",
    "TRAIL_RATE_HZ",
    "cumulative_cost",
    "log_planning",
    "log_sim",
]

MAX_CE_STEPS = 25
MAX_CE_SAMPLES = 24
MAX_CE_ELITES = 8
MAX_TRAJ_POINTS = 60
# 20 Hz samples are 10 cm apart at 2 m/s: a continuous line at any useful zoom.
TRAIL_RATE_HZ = 20.0


def log_planning(
    rec: rr.RecordingStream,
    plan: PlanResult | None,
    protocol: ProtocolResult | None,
    sim: SimResult | None,
    reference: PlanResult | None,
) -> None:
    """The search tree and CE samples on plan_step, the planned and the reference path on every timeline from
    when the best path exists, and the protocol on plan_time."""
    tree_step = None
    if plan is not None:
        if plan.tree is not None:
            tree_step = _log_tree(rec, plan.tree)
        _log_ce(rec, (plan.extras or {}).get("ce_samples"))
    times = _final_path_times(tree_step, protocol, sim)
    if plan is not None and plan.states is not None and len(plan.states) >= 2:
        _log_path(rec, "/world/plan/path", plan.states, times, Z["plan"], COLORS["plan"], ui("plan"))
    if reference is not None and reference.states is not None and len(reference.states) >= 2:
        _log_path(
            rec,
            f"/world/reference/{slug(reference.planner or 'reference')}/path",
            reference.states,
            times,
            Z["reference"],
            COLORS["reference"],
            ui("reference"),
        )
    if protocol is not None:
        _log_protocol(rec, protocol)


def _strips_arrow_flat(pts: np.ndarray, lengths: np.ndarray | list[int]) -> pa.Array:
    """Line strips given as all points (N, 3) and the strip lengths, as one Arrow LineStrip3D array."""
    dtype = rr.components.LineStrip3DBatch._ARROW_DATATYPE
    offsets = np.concatenate([[0], np.cumsum(np.asarray(lengths, dtype=np.int64))]).astype(np.int32)
    flat = np.ascontiguousarray(pts, dtype=np.float32).ravel()
    inner = pa.FixedSizeListArray.from_arrays(pa.array(flat, type=pa.float32()), type=dtype.value_type)
    return pa.ListArray.from_arrays(pa.array(offsets), inner, type=dtype)


def _strip(states: np.ndarray, z: float) -> np.ndarray:
    """A path's states (N, >= 2) as a line strip at height ``z``."""
    s = np.asarray(states, dtype=float)
    return xyz(s[:, :2], z) if len(s) else np.zeros((0, 3), np.float32)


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
    rec.send_columns(
        "/world/plan/tree/nodes", indexes=[idx], columns=rr.Points3D.columns(positions=xyz(nodes[:, :2], Z["tree"]))
    )
    keep = [(i + first, np.asarray(e, dtype=float)) for i, e in enumerate(edges)]
    keep = [(i, e) for i, e in keep if e.ndim == 2 and len(e) >= 2]
    if keep:
        flat = np.concatenate([e[:, :2] for _, e in keep])
        pts = np.empty((len(flat), 3), dtype=np.float32)
        pts[:, :2] = flat
        pts[:, 2] = Z["tree"]
        rec.send_columns(
            "/world/plan/tree/edges",
            indexes=[rr.TimeColumn("plan_step", sequence=[i for i, _ in keep])],
            columns=rr.LineStrips3D.columns(strips=_strips_arrow_flat(pts, [len(e) for _, e in keep])),
        )
        rec.log(
            "/world/plan/tree/edges",
            rr.LineStrips3D.from_fields(colors=[COLORS["tree"]], radii=ui("tree_edge")),
            static=True,
        )
    rec.log(
        "/world/plan/tree/nodes", rr.Points3D.from_fields(colors=[COLORS["tree"]], radii=ui("tree_node")), static=True
    )
    return m - 1


def _log_ce(rec: rr.RecordingStream, entries: Any) -> int:
    """CE samples and elites of the recorded extensions, each row at its extension's plan_step (at most
    MAX_CE_STEPS rows of MAX_CE_SAMPLES / MAX_CE_ELITES trajectories of MAX_TRAJ_POINTS points, evenly
    spread); returns the number of rows."""
    entries = [e for e in (entries or []) if isinstance(e, Mapping) and "step" in e]
    if not entries:
        return 0
    if len(entries) > MAX_CE_STEPS:
        keep = np.unique(np.linspace(0, len(entries) - 1, MAX_CE_STEPS).round().astype(int))
        entries = [entries[i] for i in keep]
    for key, n_max, color, radius in (
        ("samples", MAX_CE_SAMPLES, COLORS["ce_sample"], ui("ce_sample")),
        ("elites", MAX_CE_ELITES, COLORS["ce_elite"], ui("ce_elite")),
    ):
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
        rec.send_columns(
            f"/world/plan/ce/{key}",
            indexes=[rr.TimeColumn("plan_step", sequence=steps)],
            columns=rr.LineStrips3D.columns(strips=strips).partition(per_row),
        )
        rec.log(f"/world/plan/ce/{key}", rr.LineStrips3D.from_fields(colors=[color], radii=radius), static=True)
    return len(entries)


def _final_path_times(
    tree_step: int | None,
    protocol: ProtocolResult | None,
    sim: SimResult | None,
) -> dict[str, float | int]:
    """When the best path exists: at the tree's last step, at the end of the best run, from the simulation's start."""
    times: dict[str, float | int] = {"plan_step": tree_step or 0}
    if protocol is not None and protocol.best_index is not None and protocol.runs:
        times["plan_time"] = float(protocol.runs[protocol.best_index].end_s)
    if sim is not None and len(sim.time_s):
        times["sim_time"] = float(np.asarray(sim.time_s)[0])
    return times


def _log_path(
    rec: rr.RecordingStream,
    entity: str,
    states: np.ndarray,
    times: Mapping[str, float | int],
    z: float,
    color: Sequence[int],
    radius: float,
) -> None:
    """A final path, on the given timelines only (it does not exist before the planner has found it)."""
    for name, value in times.items():
        if name == "plan_step":
            rec.set_time(name, sequence=int(value))
        else:
            rec.set_time(name, duration=float(value))
    rec.log(entity, rr.LineStrips3D([_strip(states, z)], colors=[color], radii=radius))
    rec.reset_time()


def _log_protocol(rec: rr.RecordingStream, protocol: ProtocolResult) -> None:
    """The deadline protocol on plan_time: the best J so far (held to the protocol's end), each run's outcome
    and each successful run's J."""
    curve = [(float(t), float(j)) for t, j in protocol.best_so_far if math.isfinite(float(j))]
    if curve:
        end = max(float(protocol.elapsed_s), curve[-1][0])
        if end > curve[-1][0]:
            curve.append((end, curve[-1][1]))  # the best so far holds until the protocol stops
        c = np.asarray(curve, dtype=float)
        rec.send_columns(
            "/plan/protocol/best_cost",
            indexes=[rr.TimeColumn("plan_time", duration=c[:, 0])],
            columns=rr.Scalars.columns(scalars=c[:, 1]),
        )
        rec.log(
            "/plan/protocol/best_cost",
            rr.SeriesLines(
                colors=[[255, 200, 60]], names=["best J so far"], widths=[2.0], interpolation_mode="StepAfter"
            ),
            static=True,
        )
    runs = list(protocol.runs)
    if runs:
        t_end = np.array([r.end_s for r in runs], dtype=float)
        succ = np.array([1.0 if r.success else 0.0 for r in runs])
        cost = np.array([r.cost if r.success else math.nan for r in runs], dtype=float)
        rec.send_columns(
            "/plan/protocol/run_success",
            indexes=[rr.TimeColumn("plan_time", duration=t_end)],
            columns=rr.Scalars.columns(scalars=succ),
        )
        rec.log(
            "/plan/protocol/run_success",
            rr.SeriesPoints(
                colors=[[120, 200, 255]], names=["run outcome (1 = success)"], markers=["circle"], marker_sizes=[3.0]
            ),
            static=True,
        )
        ok = np.isfinite(cost)
        if ok.any():
            rec.send_columns(
                "/plan/protocol/run_cost",
                indexes=[rr.TimeColumn("plan_time", duration=t_end[ok])],
                columns=rr.Scalars.columns(scalars=cost[ok]),
            )
            rec.log(
                "/plan/protocol/run_cost",
                rr.SeriesPoints(
                    colors=[[120, 200, 255]], names=["J of a successful run"], markers=["circle"], marker_sizes=[3.0]
                ),
                static=True,
            )


def _scalars(rec: rr.RecordingStream, path: str, idx: list, values: np.ndarray) -> None:
    """One Scalars series (N,) or several (N, K) on sim_time, with its names and colours."""
    values = np.asarray(values, dtype=np.float64)
    rec.send_columns(path, indexes=idx, columns=rr.Scalars.columns(scalars=values))
    names, colors = SERIES[path]
    if isinstance(names, str):
        names, colors = [names], [colors]
    rec.log(
        path, rr.SeriesLines(colors=np.array(colors, np.uint8), names=names, widths=[1.5] * len(names)), static=True
    )


def log_sim(
    rec: rr.RecordingStream, scenario: Scenario, sim: SimResult, running_cost: RunningCost | None, lay: Layout
) -> dict[str, tuple[float, float]]:
    """The execution on sim_time; returns the y ranges of the plots the viewer's automatic range gets wrong."""
    t = np.asarray(sim.time_s, dtype=float)
    pose = np.asarray(sim.pose, dtype=float)
    ref = np.asarray(sim.ref_pose, dtype=float)
    idx = [rr.TimeColumn("sim_time", duration=t)]
    rec.send_columns(
        "/world/robot",
        indexes=idx,
        columns=rr.Transform3D.columns(
            translation=np.column_stack([pose[:, 0], pose[:, 1], np.zeros(len(t))]), quaternion=yaw_quat(pose[:, 2])
        ),
    )
    k = max(1, int(round(float(sim.control_rate_hz) / TRAIL_RATE_HZ)))
    keep = np.unique(np.append(np.arange(0, len(t), k), len(t) - 1)) if len(t) else np.arange(0)
    idx_20 = [rr.TimeColumn("sim_time", duration=t[keep])]
    rec.send_columns(
        "/world/sim/trail", indexes=idx_20, columns=rr.Points3D.columns(positions=xyz(pose[keep], Z["trail"]))
    )
    rec.log("/world/sim/trail", rr.Points3D.from_fields(colors=[COLORS["trail"]], radii=ui("trail")), static=True)
    rec.send_columns(
        "/world/sim/reference",
        indexes=idx,
        columns=rr.Transform3D.columns(
            translation=np.column_stack([ref[:, 0], ref[:, 1], np.zeros(len(t))]), quaternion=yaw_quat(ref[:, 2])
        ),
    )
    est = np.asarray(sim.est_pose if sim.est_pose is not None else pose, dtype=float)
    rec.send_columns(
        "/world/sim/estimate",
        indexes=idx,
        columns=rr.Transform3D.columns(
            translation=np.column_stack([est[:, 0], est[:, 1], np.zeros(len(t))]), quaternion=yaw_quat(est[:, 2])
        ),
    )
    t0 = float(t[0]) if len(t) else 0.0
    rec.set_time("sim_time", duration=t0)
    log_robot(rec, lay, scenario.robot)
    rec.log(
        "/world/sim/estimate",
        rr.Arrows3D(
            origins=[[0, 0, Z["marker"]]],
            vectors=[[0.6 * lay.arrow_length, 0, 0]],
            colors=[COLORS["sim_estimate"]],
            radii=ui("sim_estimate"),
        ),
    )
    rec.log(
        "/world/sim/reference",
        rr.Arrows3D(
            origins=[[0, 0, Z["marker"]]],
            vectors=[[0.8 * lay.arrow_length, 0, 0]],
            colors=[COLORS["sim_reference"]],
            radii=ui("sim_reference"),
        ),
    )
    rec.log(
        "/world/sim/path",
        rr.LineStrips3D([xyz(pose[keep], Z["sim"])], colors=[COLORS["sim_path"]], radii=ui("sim_path")),
    )
    rec.reset_time()

    ranges: dict[str, tuple[float, float]] = {}
    cte = np.asarray(sim.cross_track_error_m, dtype=float)
    pos = np.asarray(sim.position_error_m, dtype=float)
    head = np.asarray(sim.heading_error_rad, dtype=float)
    _scalars(rec, "/sim/tracking/position_error_m", idx, pos)
    _scalars(rec, "/sim/tracking/heading_error_rad", idx, head)
    _scalars(rec, "/sim/tracking/cross_track_error_m", idx, cte)
    est_err = sim.estimation_error_m if sim.estimation_error_m is not None else np.zeros(len(t))
    _scalars(rec, "/sim/tracking/estimation_error_m", idx, np.asarray(est_err, dtype=float))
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


def cumulative_cost(
    running_cost: RunningCost,
    t: np.ndarray,
    xy: np.ndarray,
    goal: tuple[float, float] | None = None,
    goal_radius: float = 0.0,
    costs: np.ndarray | None = None,
) -> np.ndarray:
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
