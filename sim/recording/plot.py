"""A picture of one run drawn from its recording alone: ``costaware logs plot FILE.rrd --out run.png``.

Everything comes from the ``.rrd`` file, read back with Rerun's reader (:mod:`sim.recording.logs`), so the
picture shows what the recording holds: the cost map with its colour bar (axes in m), obstacles and their
soft-obstacle zones, the search tree, the planned against the executed path, start and goal, and the tracking
errors over the simulated time. For users on headless machines and for papers; matplotlib draws it (no
display, no pyplot state).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from sim.recording import logs
from sim.recording.style import COLORS

__all__ = ["PLOT_FORMATS", "PlotError", "plot_recording", "read_run"]

PLOT_FORMATS = ("png", "pdf", "svg")


class PlotError(ValueError):
    """The file is a Rerun recording but not one of ours (no cost map, ...); one line naming the file."""


def _rgb(name: str) -> tuple[float, ...]:
    return tuple(c / 255.0 for c in COLORS[name][:3])


def _optional(fn, *args, **kwargs):
    """A reader's result, or None when the recording does not hold that entity."""
    try:
        return fn(*args, **kwargs)
    except KeyError:
        return None


def _strips(store, entity: str) -> list[np.ndarray]:
    """Every strip of a LineStrips3D entity, over all its rows (static or on any timeline), as (L, 2) arrays."""
    got = _optional(logs.read_line_strips, store, entity)
    if got is None:
        return []
    return [s[:, :2] for row in got[1] for s in row if len(s)]


def _last(store, entity: str, component: str) -> np.ndarray | None:
    got = _optional(logs.read_component, store, entity, component)
    if got is None or not got[1] or got[1][-1] is None:
        return None
    return np.asarray(got[1][-1], dtype=float)


def read_run(path: str | Path) -> dict[str, Any]:
    """What :func:`plot_recording` draws, read from the recording: cost map, geometry, paths, series.

    Raises :class:`logs.RecordingReadError` for a missing, foreign or truncated file and :class:`PlotError`
    for a Rerun recording that is not a costaware recording.
    """
    store = logs.open_store(path)
    try:
        costmap = logs.read_costmap(store)
    except KeyError:
        raise PlotError(f"{path}: not a costaware recording (no /world/costmap cost map)") from None
    run: dict[str, Any] = {
        "path": str(path),
        "costmap": costmap,
        "meta": _optional(logs.read_json, store, "/info/meta") or {},
        "summary": _optional(logs.read_json, store, "/info/summary") or {},
    }
    run["circles"] = (
        _last(store, "/world/obstacles/circles", "Cylinders3D:centers"),
        _last(store, "/world/obstacles/circles", "Cylinders3D:radii"),
    )
    run["boxes"] = (
        _last(store, "/world/obstacles/rectangles", "Boxes3D:centers"),
        _last(store, "/world/obstacles/rectangles", "Boxes3D:half_sizes"),
        _last(store, "/world/obstacles/rectangles", "Boxes3D:quaternions"),
    )
    run["zones"] = _strips(store, "/world/obstacles/zones")
    run["tree"] = _strips(store, "/world/plan/tree/edges")
    run["plan"] = _strips(store, "/world/plan/path")
    run["executed"] = _strips(store, "/world/sim/path")
    run["references"] = {}
    for e in logs.show_recording(path)["entities"]:
        name = e["entity"]
        if name.startswith("/world/reference/") and name.endswith("/path"):
            run["references"][name.split("/")[3]] = _strips(store, name)
    start = _last(store, "/world/start", "Points3D:positions")
    heading = _last(store, "/world/start", "Arrows3D:vectors")
    run["start"] = None if start is None else start[0, :2]
    run["start_heading"] = None if heading is None else math.atan2(heading[0, 1], heading[0, 0])
    goal = _last(store, "/world/goal", "Points3D:positions")
    run["goal"] = None if goal is None else goal[0, :2]
    circle = _strips(store, "/world/goal")
    run["goal_radius"] = (
        float(np.median(np.hypot(*(circle[0] - run["goal"]).T))) if circle and run["goal"] is not None else None
    )
    run["series"] = {}
    for key in ("position_error_m", "cross_track_error_m", "heading_error_rad"):
        got = _optional(logs.read_scalars, store, f"/sim/tracking/{key}", "sim_time")
        if got is not None:
            run["series"][key] = got
    for key in ("J_sim", "J_plan"):
        got = _optional(logs.read_scalars, store, f"/sim/cost/{key}", "sim_time")
        if got is not None:
            run["series"][key] = got
    run["protocol"] = {}
    for key in ("best_cost", "run_cost"):
        got = _optional(logs.read_scalars, store, f"/plan/protocol/{key}", "plan_time")
        if got is not None:
            run["protocol"][key] = got
    return run


def _title(run: dict[str, Any]) -> str:
    meta, s = run["meta"], run["summary"]
    head = f"{meta.get('scenario', '?')}: {meta.get('planner', '?')}, seed {meta.get('seed', '?')}"
    parts = [meta.get("result") or "?"]
    if s.get("J_plan") is not None:
        parts.append(f"J_plan {s['J_plan']:.4g}")
    if s.get("J_sim") is not None:
        parts.append(f"J_sim {s['J_sim']:.4g}")
    if s.get("max_position_error_m") is not None:
        parts.append(f"tracking error max {1e3 * s['max_position_error_m']:.1f} mm")
    return head + " (" + ", ".join(parts) + ")"


def _draw_map(ax, fig, run: dict[str, Any]) -> None:
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Circle, Polygon

    cm = run["costmap"]
    xmin, xmax, ymin, ymax = cm["extent"]
    hx, hy = cm["hx"], cm["hy"]
    lo, hi = cm["value_range"]
    im = ax.imshow(
        cm["grid"],
        origin="lower",
        cmap="viridis",
        vmin=lo,
        vmax=hi,
        interpolation="nearest",
        extent=(xmin - hx / 2, xmax + hx / 2, ymin - hy / 2, ymax + hy / 2),
    )
    bar = fig.colorbar(im, ax=ax, fraction=0.046, pad=0.03)
    bar.set_label("C_map (cost map value)")
    brown, zone = _rgb("obstacle"), _rgb("zone")
    centres, radii = run["circles"]
    if centres is not None and radii is not None:
        for (cx, cy, _), r in zip(centres, radii, strict=False):
            ax.add_patch(Circle((cx, cy), r, facecolor=brown, edgecolor="none", zorder=3))
    centres, halves, quats = run["boxes"]
    if centres is not None and halves is not None:
        quats = quats if quats is not None else np.tile([0.0, 0.0, 0.0, 1.0], (len(centres), 1))
        for (cx, cy, _), (hx_, hy_, _), (qx, qy, qz, qw) in zip(centres, halves, quats, strict=False):
            yaw = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
            c, s = math.cos(yaw), math.sin(yaw)
            corners = [
                (cx + c * u - s * v, cy + s * u + c * v)
                for u, v in ((hx_, hy_), (-hx_, hy_), (-hx_, -hy_), (hx_, -hy_))
            ]
            ax.add_patch(Polygon(corners, closed=True, facecolor=brown, edgecolor="none", zorder=3))
    for k, z in enumerate(run["zones"]):
        ax.plot(z[:, 0], z[:, 1], color=zone, lw=1.0, zorder=3, label="soft-obstacle zone" if k == 0 else None)
    if run["tree"]:
        ax.add_collection(
            LineCollection(
                run["tree"], colors=[(0.92, 0.92, 0.92, 0.55)], linewidths=0.6, zorder=4, label="search tree"
            )
        )
    for name, strips in run["references"].items():
        for k, p in enumerate(strips):
            ax.plot(
                p[:, 0],
                p[:, 1],
                color=_rgb("reference"),
                lw=1.2,
                zorder=5,
                label=f"reference ({name})" if k == 0 else None,
            )
    for k, p in enumerate(run["plan"]):
        ax.plot(p[:, 0], p[:, 1], color=_rgb("plan"), lw=2.4, zorder=6, label="planned path" if k == 0 else None)
    for k, p in enumerate(run["executed"]):
        ax.plot(
            p[:, 0],
            p[:, 1],
            color=_rgb("trail"),
            lw=1.1,
            ls=(0, (4, 2)),
            zorder=7,
            label="executed path (MuJoCo)" if k == 0 else None,
        )
    if run["start"] is not None:
        sx, sy = run["start"]
        ax.plot([sx], [sy], "o", color=_rgb("start"), ms=8, mec="white", mew=1.0, zorder=8, label="start")
        if run["start_heading"] is not None:
            d = 0.05 * max(xmax - xmin, ymax - ymin)
            ax.annotate(
                "",
                xy=(sx + d * math.cos(run["start_heading"]), sy + d * math.sin(run["start_heading"])),
                xytext=(sx, sy),
                arrowprops={"arrowstyle": "->", "color": _rgb("start"), "lw": 1.6},
                zorder=8,
            )
    if run["goal"] is not None:
        gx, gy = run["goal"]
        ax.plot([gx], [gy], "o", color=_rgb("goal"), ms=6, mec="white", mew=1.0, zorder=8, label="goal")
        if run["goal_radius"]:
            ax.add_patch(Circle((gx, gy), run["goal_radius"], fill=False, edgecolor=_rgb("goal"), lw=1.5, zorder=8))
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    # below the figure, in a dark box so that the white planned path and the light tree show as on the map
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(
        handles,
        labels,
        loc="outside lower left",
        ncol=7,
        fontsize=8,
        facecolor="0.25",
        edgecolor="0.25",
        framealpha=1.0,
        labelcolor="white",
    )


def _draw_series(axes, run: dict[str, Any]) -> None:
    s = run["series"]
    ax_pos, ax_head, ax_cost = axes
    if not s:  # a planning run only: say so, and show the protocol's costs instead
        ax_pos.text(
            0.5,
            0.5,
            "no simulation in this recording (a planning run)",
            ha="center",
            va="center",
            transform=ax_pos.transAxes,
        )
        ax_pos.set_axis_off()
        ax_head.set_visible(False)
        proto = run["protocol"]
        if not proto:
            ax_cost.set_visible(False)
            return
        if "best_cost" in proto:
            t, v = proto["best_cost"]
            ax_cost.step(t, v, where="post", color=(1.0, 0.78, 0.24), lw=1.6, label="best J so far")
        if "run_cost" in proto:
            t, v = proto["run_cost"]
            ax_cost.plot(t, v, "o", color=(0.47, 0.78, 1.0), ms=4, label="J of a successful run")
        t_end = max(float(np.max(t)) for t, _ in proto.values())
        ax_cost.set_xlim(0.0, 1.05 * t_end if t_end > 0 else 1.0)  # from the protocol's start
        ax_cost.set_xlabel("planning time (s)")
        ax_cost.set_ylabel("J")
        ax_cost.set_title("deadline protocol", fontsize=9)
        ax_cost.legend(fontsize=8)
        ax_cost.grid(alpha=0.3)
        return
    if "position_error_m" in s:
        t, v = s["position_error_m"]
        ax_pos.plot(t, 1e3 * v, color=_rgb("trail"), lw=1.0, label="position error")
    if "cross_track_error_m" in s:
        t, v = s["cross_track_error_m"]
        ax_pos.plot(t, 1e3 * v, color=(0.31, 0.67, 1.0), lw=0.8, label="cross-track error (+ = left)")
    ax_pos.axhline(0.0, color="0.6", lw=0.5)
    ax_pos.set_ylabel("tracking error (mm)")
    ax_pos.legend(fontsize=8, loc="upper right")
    if "heading_error_rad" in s:
        t, v = s["heading_error_rad"]
        ax_head.plot(t, v, color=(0.9, 0.35, 0.9), lw=0.8)
    ax_head.axhline(0.0, color="0.6", lw=0.5)
    ax_head.set_ylabel("heading error (rad)")
    for key, color in (("J_plan", (0.45, 0.45, 0.45)), ("J_sim", _rgb("trail"))):
        if key in s:
            t, v = s[key]
            ax_cost.plot(t, v, color=color, lw=1.2, label=key)
    ax_cost.set_ylabel("accumulated cost J")
    ax_cost.set_xlabel("simulated time (s)")
    if any(k in s for k in ("J_sim", "J_plan")):
        ax_cost.legend(fontsize=8, loc="upper left")
    for ax in axes:
        ax.grid(alpha=0.3)


def plot_recording(path: str | Path, dpi: int = 130):
    """The figure (a :class:`matplotlib.figure.Figure`) of the recording at ``path``; save it with
    ``fig.savefig(...)``. Raises like :func:`read_run`."""
    from matplotlib.figure import Figure

    run = read_run(path)
    fig = Figure(figsize=(14.0, 7.6), dpi=dpi, layout="constrained")
    grid = fig.add_gridspec(3, 2, width_ratios=[1.15, 1.0])
    ax_map = fig.add_subplot(grid[:, 0])
    ax_pos = fig.add_subplot(grid[0, 1])
    ax_head = fig.add_subplot(grid[1, 1], sharex=ax_pos)
    ax_cost = fig.add_subplot(grid[2, 1], sharex=ax_pos)
    _draw_map(ax_map, fig, run)
    _draw_series((ax_pos, ax_head, ax_cost), run)
    fig.suptitle(_title(run), fontsize=11)
    return fig
