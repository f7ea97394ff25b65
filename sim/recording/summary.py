"""The run as text: the inputs (scenario TOML, run parameters, planner), the map legend and the summary, as
documents under /info, and the summary's numbers as /summary (see docs/recording.md).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import rerun as rr

from planner.model.result import PlanResult
from planner.model.scenario import Scenario
from sim.recording.names import slug
from sim.recording.style import LEGEND

__all__ = ["json_text", "log_inputs", "log_legend", "log_summary", "summary_markdown"]


def log_inputs(rec: rr.RecordingStream, scenario: Scenario, plan: PlanResult | None, params: Mapping[str, Any]) -> None:
    """What the run started from: the scenario as TOML, the run parameters and the planner (static)."""
    try:
        toml = scenario.to_toml()
    except Exception as exc:  # noqa: BLE001 - a scenario without a raw table still records
        toml = f"# scenario {scenario.name}: TOML not available ({exc})"
    rec.log("/info/scenario", rr.TextDocument(toml, media_type="text/plain"), static=True)
    rec.log("/info/params", json_text(params), static=True)
    if plan is not None:
        rec.log("/info/planner", json_text(_plan_info(plan)), static=True)


def log_legend(rec: rr.RecordingStream, costmap_info: Mapping[str, Any]) -> None:
    """The map legend (static); ``costmap_info`` is what :func:`sim.recording.scene.log_scene` returns."""
    rec.log("/info/legend", rr.TextDocument(_legend_markdown(costmap_info), media_type="text/markdown"), static=True)


def log_summary(rec: rr.RecordingStream, summary: Mapping[str, Any]) -> None:
    """The summary dict as JSON and as a Markdown table, and its numbers as AnyValues (static)."""
    rec.log("/info/summary", json_text(summary), static=True)
    rec.log("/info/summary_text", rr.TextDocument(summary_markdown(summary), media_type="text/markdown"), static=True)
    nums = _flatten_numbers(summary)
    if nums:
        rec.log("/summary", rr.AnyValues(**nums), static=True)


def _jsonable(obj: Any) -> Any:
    """``obj`` as JSON takes it: dataclasses as dicts, small arrays as lists (large ones named by shape),
    non-finite floats as strings, anything else unknown as its ``str``."""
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


def json_text(obj: Any) -> rr.TextDocument:
    """``obj`` as an indented JSON text document."""
    return rr.TextDocument(json.dumps(_jsonable(obj), indent=2), media_type="text/plain")


def _plan_info(plan: PlanResult) -> dict[str, Any]:
    return {
        "planner": plan.planner,
        "params": plan.params,
        "success": plan.success,
        "cost": plan.cost,
        "mean_cost": plan.mean_cost,
        "length": plan.length,
        "duration": plan.duration,
        "feasible": plan.feasible,
        "stats": plan.stats,
        "tree_size": plan.tree.size if plan.tree is not None else None,
    }


def _legend_markdown(info: Mapping[str, Any]) -> str:
    """The map legend: the cost map's colour scale, what hovering shows, and each colour of the map view."""
    xmin, xmax, ymin, ymax = info["extent"]
    lo, hi = info["lo"], info["hi"]
    value = (
        "the cell value is C_map itself"
        if info["raw"]
        else f"the cell value is (C_map - {lo:.4g}) / ({hi:.4g} - {lo:.4g}); the scale is labelled in C_map"
    )
    rows = "\n".join(f"| {colour} | {text} |" for colour, text in LEGEND.values())
    detail = (
        f"Along the paths, {info['detail_tiles']} tiles (`/world/costmap/detail`) show the map at its own "
        "resolution, drawn over the coarse cells.\n\n"
        if info.get("detail_tiles")
        else ""
    )
    return (
        f"# Map legend\n\n"
        f"**Cost map** (Viridis, dark = cheap, yellow = expensive): C_map from {lo:.4g} to {hi:.4g}; the "
        f"scale strip right of the map is its colour bar. {info['nx']} x {info['ny']} cells of "
        f"{info['hx']:.4g} m, x [{xmin:g}, {xmax:g}] m, y [{ymin:g}, {ymax:g}] m, +x right, +y up.\n\n"
        f"**Hover** the map: {value}; *Position* is the cell's column, row (row 0 at y = {ymax:g} m): "
        f"x = {xmin:g} + column x {info['hx']:.4g} m, y = {ymax:g} - row x {info['hy']:.4g} m; *Hover "
        f"position* is the point under the pointer in m (x, y, z).\n\n"
        f"{detail}"
        f"| colour | item |\n|---|---|\n{rows}\n"
    )


def _flatten_numbers(d: Mapping[str, Any], prefix: str = "") -> dict[str, float]:
    """The finite numbers (and booleans, as 0 / 1) of a nested dict, keys joined with ``.``."""
    out: dict[str, float] = {}
    for k, v in d.items():
        key = f"{prefix}{slug(k)}"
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
            ", COLLISION" if summary.get("collided") else ", no collision"
        )
        head.append(outcome)
    if summary.get("J_plan") is not None and summary.get("J_sim") is not None:
        rel = summary.get("J_rel_diff")
        head.append(
            f"J_plan {_fmt_value(summary['J_plan'])}, J_sim {_fmt_value(summary['J_sim'])}"
            + (f" ({100 * rel:+.2f} %)" if isinstance(rel, int | float) else "")
        )
    if "max_position_error_m" in summary:
        head.append(
            f"tracking error max {1e3 * summary['max_position_error_m']:.1f} mm, "
            f"rms {1e3 * summary.get('rms_position_error_m', math.nan):.1f} mm"
        )
    text = "# Summary\n\n" + ("  \n".join(head) + "\n\n" if head else "")
    return text + "| key | value |\n|---|---|\n" + "\n".join(rows(summary)) + "\n"
