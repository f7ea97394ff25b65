"""The report's five figures (matplotlib, the ``bench`` extra), saved as small palette PNGs.

fig1 / fig3: each scenario's map with every planner's best trajectory (Table III's) and the reference;
fig2 / fig5: average best J / T against the deadline (solid: every covered trial, with 1-std bars; dotted:
the paired trials); fig4: example failures of CEPP. A figure with nothing to draw is not written.
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from sim.app.bench.report.names import COLORS, planner_name
from sim.app.bench.report.tables import stored_scenario

__all__ = ["FIGURES", "write_figures"]


def _save_png(fig, path: Path, dpi: int) -> None:
    """Save a figure as a small PNG: rendered at ``dpi``, then quantised to a 256-colour palette."""
    from PIL import Image

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    buf.seek(0)
    with Image.open(buf) as im:
        im.convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)


def _fig_cost_vs_deadline(tb: dict, group: str, path: Path, title: str) -> bool:
    import matplotlib.pyplot as plt

    if not tb["config"].get("deadlines"):
        return False
    t, paired = tb[f"table_best_mean_cost_{group}"], tb[f"table_best_mean_cost_{group}_paired"]
    deadlines = [float(b.rstrip("s")) for b in tb["budgets"]]
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    drawn = False
    for p, row in t.items():
        m = np.array([row[b]["mean"] for b in tb["budgets"]])
        s = np.array([row[b]["std"] for b in tb["budgets"]])
        if np.all(~np.isfinite(m)):
            continue
        ax.errorbar(
            deadlines, m, yerr=np.nan_to_num(s), marker="o", ms=4, capsize=3, color=COLORS.get(p), label=planner_name(p)
        )
        if paired[p]["n"]:
            ax.plot(deadlines, [paired[p][b]["mean"] for b in tb["budgets"]], ls=":", color=COLORS.get(p))
        drawn = True
    if not drawn:
        plt.close(fig)
        return False
    ax.plot([], [], ls=":", color="0.4", label="same trials at every deadline")
    ax.set_xlabel("deadline (s)")
    ax.set_ylabel("average best J / T")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    _save_png(fig, path, dpi=100)
    plt.close(fig)
    return True


def _draw_map(ax, scenario) -> None:
    from matplotlib.patches import Circle

    ws = scenario.workspace
    xs = np.linspace(ws.xmin, ws.xmax, 181)
    ys = np.linspace(ws.ymin, ws.ymax, 181)
    gx, gy = np.meshgrid(xs, ys)
    c = scenario.objective.running_cost_xy(gx, gy)
    # filled contours, as the paper draws its maps (and flat bands keep the PNG small)
    ax.contourf(gx, gy, c, levels=12, cmap="jet", alpha=0.75)
    if scenario.has_obstacles:
        free = scenario.world.is_free_xy(gx, gy).astype(float)
        ax.contourf(gx, gy, free, levels=[-0.5, 0.5], colors=["0.15"], alpha=0.9)
    ax.plot(*scenario.start[:2], "ko", ms=5)
    ax.add_patch(Circle(scenario.goal, scenario.goal_radius, fill=False, color="k", lw=1.5))
    ax.set_aspect("equal")
    ax.set_xlim(ws.xmin, ws.xmax)
    ax.set_ylim(ws.ymin, ws.ymax)
    ax.tick_params(labelsize=6)


def _states(scenario, controls_json: str | None) -> np.ndarray | None:
    if not controls_json:
        return None
    u = np.array(json.loads(controls_json), float)
    if u.size == 0:
        return None
    return scenario.car.rollout(np.array(scenario.start), u)[0]


def _fig_maps(tb: dict, group: int, path: Path, title: str, cache: dict) -> bool:
    import matplotlib.pyplot as plt

    names = sorted(
        {s for s, v in tb["scenarios"].items() if v["has_obstacles"] == group}
        | {t["scenario"] for t in tb["trials"] if t["has_obstacles"] == group}
    )
    scs = {s: stored_scenario(cache, s, tb["scenarios"]) for s in names}
    names = [s for s in names if scs[s] is not None]
    if not names:
        return False
    t3 = tb[f"table3_{'obstacles' if group else 'free'}"]
    n = len(names)
    cols = min(n, 3)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(3.3 * cols, 3.4 * rows), squeeze=False)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    trials = {(t["scenario"], t["planner"], t["trial"]): t for t in tb["trials"]}
    for ax, s in zip(axes.ravel(), names, strict=False):
        sc = scs[s]
        _draw_map(ax, sc)
        for p in tb["planners"]:
            best = t3.get(p, {}).get("per_scenario", {}).get(s)  # Table III's trajectory
            t = trials.get((s, p, best["trial"])) if best else None
            st = _states(sc, t["best_controls"]) if t else None
            if st is not None:
                ax.plot(st[:, 0], st[:, 1], color=COLORS.get(p), lw=1.2, label=planner_name(p))
        ref = tb["scenarios"].get(s)
        if ref and ref["ref_success"]:
            st = _states(sc, ref["ref_controls"])
            if st is not None:
                ax.plot(st[:, 0], st[:, 1], color="magenta", lw=1.2, ls="--", label="reference")
        ax.set_title(s, fontsize=8)
        ax.legend(fontsize=5, loc="lower right")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    _save_png(fig, path, dpi=90)
    plt.close(fig)
    return True


def _fig_failures(tb: dict, path: Path, cache: dict, planner: str = "cepp") -> bool:
    import matplotlib.pyplot as plt

    rows = [t for t in tb["trials"] if t["failure_controls"] and t["planner"] == planner]
    rows.sort(key=lambda t: (-t["has_obstacles"], t["scenario"]))
    rows = [t for t in rows if stored_scenario(cache, t["scenario"], tb["scenarios"]) is not None][:4]
    if not rows:
        return False
    fig, axes = plt.subplots(1, len(rows), figsize=(3.3 * len(rows), 3.5), squeeze=False)
    for ax, t in zip(axes.ravel(), rows, strict=True):
        sc = stored_scenario(cache, t["scenario"], tb["scenarios"])
        _draw_map(ax, sc)
        st = _states(sc, t["failure_controls"])
        if st is not None:
            ax.plot(st[:, 0], st[:, 1], color="lime", lw=1.6)
            ax.plot(st[-1, 0], st[-1, 1], "wx", ms=7, mew=2)
        ax.set_title(f"{t['scenario']}: run {t['failure_index']} (trial {t['trial']})", fontsize=8)
    fig.suptitle(f"{planner_name(planner)} failures (did not reach the goal)", fontsize=10)
    fig.tight_layout()
    _save_png(fig, path, dpi=90)
    plt.close(fig)
    return True


FIGURES = (
    "fig1_maps_free.png",
    "fig2_cost_vs_deadline_free.png",
    "fig3_maps_obstacles.png",
    "fig4_cepp_failures.png",
    "fig5_cost_vs_deadline_obstacles.png",
)


def write_figures(tb: dict[str, Any], folder: Path) -> list[str]:
    """Draw the figures of the tables ``tb`` into ``folder``; return the names of those written."""
    import matplotlib

    matplotlib.use("Agg")
    cache: dict[str, Any] = {}
    jobs = [
        lambda p: _fig_maps(tb, 0, p, "Fig. 1: best trajectories, no obstacles", cache),
        lambda p: _fig_cost_vs_deadline(tb, "free", p, "Fig. 2: scenarios without obstacles"),
        lambda p: _fig_maps(tb, 1, p, "Fig. 3: best trajectories, with obstacles", cache),
        lambda p: _fig_failures(tb, p, cache),
        lambda p: _fig_cost_vs_deadline(tb, "obstacles", p, "Fig. 5: scenarios with obstacles"),
    ]
    return [name for name, job in zip(FIGURES, jobs, strict=True) if job(folder / name)]
