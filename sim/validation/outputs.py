"""The files of a validation, each written whole or not at all (:func:`planner.util.files.atomic_output`):

- ``validation.sqlite``: ``trials`` (one row per trial: trial, seed, params as JSON, one ``param_<key>``
  column per varied key, and the measures), ``meta`` (key, value JSON: summary, intervals, vary, scenario,
  planner, seed, falsification and margin without their samples), ``falsify`` (one row per falsifier
  sample), ``margin`` (one row per bisection point).
- ``report.md`` with ``figures/trajectories.png`` (every path on the map, failures in red) and
  ``figures/hist_<measure>.png`` (max error, clearance, J ratio, energy); matplotlib is imported here only.
- ``ensemble.rrd`` (:func:`sim.recording.ensemble.write_ensemble_recording`): every path and the worst trial.
"""

from __future__ import annotations

import json
import math
import sqlite3
from pathlib import Path
from typing import Any

import numpy as np

from planner.util.files import PathError, atomic_output, check_output
from planner.util.jsonable import to_jsonable
from sim.validation.conditions import ConditionError
from sim.validation.montecarlo import MEASURES, ValidationResult, simulate_task

__all__ = ["DB_NAME", "REPORT_NAME", "RRD_NAME", "check_out", "worst_trial", "write_outputs"]

DB_NAME, REPORT_NAME, RRD_NAME = "validation.sqlite", "report.md", "ensemble.rrd"
HISTOGRAMS = ("max_error_m", "min_clearance_m", "J_ratio", "energy_j")
_COLUMNS = ("success", "reached_goal", "collided", "stalled", "diverged") + MEASURES + ("sim_time_s", "wall_s")


def check_out(out: str | Path, label: str = "--out") -> Path:
    """``out`` is a folder that exists or can be made, and is writable (checked before any work by
    :func:`planner.util.files.check_output`); ConditionError naming ``label`` otherwise."""
    try:
        return check_output(out, label, folder=True)
    except PathError as exc:
        raise ConditionError(str(exc)) from None


def worst_trial(result: ValidationResult) -> dict[str, Any]:
    """The failed trial with the largest max tracking error, else the trial with the largest one."""
    failed = [r for r in result.trials if not r["success"]]
    return max(failed or result.trials, key=lambda r: r["max_error_m"])


def _meta(result: ValidationResult) -> dict[str, Any]:
    fal = {k: v for k, v in (result.falsification or {}).items() if k != "samples"} or None
    return {
        "scenario": result.scenario,
        "planner": result.planner,
        "seed": result.seed,
        "sensing": result.sensing,
        "trials": len(result.trials),
        "vary": result.vary,
        "intervals": result.intervals,
        "summary": result.summary,
        "falsification": fal,
        "margin": result.margin,
        "wall_s": result.wall_s,
    }


def write_db(path: Path, result: ValidationResult) -> Path:
    keys = sorted({k for r in result.trials for k in r["params"]})
    cols = ["trial INTEGER PRIMARY KEY", "seed INTEGER", "params TEXT"]
    cols += [f'"param_{k}" REAL' for k in keys] + [f'"{c}" REAL' for c in _COLUMNS]
    with atomic_output(path) as out:
        out.tmp.unlink()
        conn = sqlite3.connect(str(out.tmp))
        try:
            with conn:
                conn.execute(f"CREATE TABLE trials ({', '.join(cols)})")
                conn.execute("CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT)")
                conn.execute("CREATE TABLE falsify (sample INTEGER PRIMARY KEY, seed INTEGER, params TEXT, row TEXT)")
                conn.execute(
                    "CREATE TABLE margin (step INTEGER PRIMARY KEY, x REAL, k INTEGER, n INTEGER, p REAL, lo REAL, "
                    "hi REAL)"
                )
                marks = ", ".join("?" * (3 + len(keys) + len(_COLUMNS)))
                conn.executemany(
                    f"INSERT INTO trials VALUES ({marks})",
                    [
                        (r["trial"], r["seed"], json.dumps(r["params"]))
                        + tuple(r["params"].get(k) for k in keys)
                        + tuple(to_jsonable(float(r[c])) for c in _COLUMNS)
                        for r in result.trials
                    ],
                )
                conn.executemany(
                    "INSERT INTO meta VALUES (?, ?)",
                    [(k, json.dumps(to_jsonable(v))) for k, v in _meta(result).items()],
                )
                for j, s in enumerate((result.falsification or {}).get("samples", [])):
                    conn.execute(
                        "INSERT INTO falsify VALUES (?, ?, ?, ?)",
                        (j, s["seed"], json.dumps(s["params"]), json.dumps(to_jsonable(s))),
                    )
                for j, p in enumerate((result.margin or {}).get("points", [])):
                    conn.execute(
                        "INSERT INTO margin VALUES (?, ?, ?, ?, ?, ?, ?)",
                        (j, p["x"], p["k"], p["n"], p["p"], p["lo"], p["hi"]),
                    )
        finally:
            conn.close()
    return out.path


def _save_figure(fig, path: Path) -> Path:
    with atomic_output(path) as out:
        fig.savefig(out.tmp, format="png", dpi=110)
    return out.path


def write_figures(folder: Path, scenario, result: ValidationResult) -> dict[str, Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Rectangle
    from matplotlib.transforms import Affine2D

    from planner.model.world import CircleObstacle, RectObstacle

    folder.mkdir(parents=True, exist_ok=True)
    out: dict[str, Path] = {}
    ws = scenario.workspace
    fig, ax = plt.subplots(figsize=(7, 7))
    n = 200
    xs, ys = np.linspace(ws.xmin, ws.xmax, n), np.linspace(ws.ymin, ws.ymax, n)
    gx, gy = np.meshgrid(xs, ys)
    c = scenario.costmap(np.column_stack([gx.ravel(), gy.ravel()])).reshape(gx.shape)
    ax.imshow(c, origin="lower", extent=(ws.xmin, ws.xmax, ws.ymin, ws.ymax), cmap="viridis", alpha=0.8)
    for ob in scenario.world.obstacles:
        if isinstance(ob, CircleObstacle):
            ax.add_patch(Circle((ob.cx, ob.cy), ob.radius, color="0.25"))
        elif isinstance(ob, RectObstacle):
            r = Rectangle((ob.cx - ob.half_x, ob.cy - ob.half_y), 2 * ob.half_x, 2 * ob.half_y, color="0.25")
            r.set_transform(Affine2D().rotate_around(ob.cx, ob.cy, ob.angle) + ax.transData)
            ax.add_patch(r)
    for path, row in zip(result.trajectories, result.trials, strict=True):
        if row["success"]:
            ax.plot(path[:, 0], path[:, 1], color="white", lw=0.5, alpha=0.35)
    for path, row in zip(result.trajectories, result.trials, strict=True):
        if not row["success"]:
            ax.plot(path[:, 0], path[:, 1], color="red", lw=1.2)
    ax.plot(*scenario.start[:2], "o", color="white")
    ax.add_patch(Circle(scenario.goal, scenario.goal_radius, fill=False, color="white"))
    fails = sum(not r["success"] for r in result.trials)
    ax.set_title(f"{result.scenario}: {len(result.trials)} trials, {fails} failures (red)")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_xlim(ws.xmin, ws.xmax)
    ax.set_ylim(ws.ymin, ws.ymax)
    out["trajectories"] = _save_figure(fig, folder / "trajectories.png")
    plt.close(fig)
    for m in HISTOGRAMS:
        v = np.array([r[m] for r in result.trials], dtype=float)
        v = v[np.isfinite(v)]
        fig, ax = plt.subplots(figsize=(5, 3.2))
        if v.size:
            ax.hist(v, bins=30, color="tab:blue")
            ax.axvline(np.quantile(v, 0.95), color="tab:red", ls="--", label="95th percentile")
            ax.legend()
        else:
            ax.text(0.5, 0.5, "not measured", ha="center", va="center", transform=ax.transAxes)
        ax.set_xlabel(m)
        ax.set_ylabel("trials")
        fig.tight_layout()
        out[f"hist_{m}"] = _save_figure(fig, folder / f"hist_{m}.png")
        plt.close(fig)
    return out


def _fmt(x: Any) -> str:
    return f"{x:.4g}" if isinstance(x, float) and math.isfinite(x) else "n/a"


def report_text(result: ValidationResult, figures: dict[str, Path], folder: Path) -> str:
    iv = result.intervals
    lines = [
        f"# Validation of {result.planner} on {result.scenario}",
        "",
        f"{len(result.trials)} closed-loop MuJoCo trials, seed {result.seed}, varied: "
        + (", ".join(f"`{v}`" for v in result.vary) or "nothing")
        + f"; {result.wall_s:.1f} s.",
        "",
        "| rate | k / n | estimate | 95 % Clopper-Pearson |",
        "|---|---|---|---|",
    ]
    for name in ("success", "collision", "stall"):
        p = iv[name]
        lines.append(f"| {name} | {p['k']} / {p['n']} | {_fmt(p['p'])} | [{_fmt(p['lo'])}, {_fmt(p['hi'])}] |")
    lines += ["", "| measure | min | q05 | q50 | q95 | max |", "|---|---|---|---|---|---|"]
    for m, q in result.summary.items():
        lines.append(f"| {m} | " + " | ".join(_fmt(q[c]) for c in ("min", "q05", "q50", "q95", "max")) + " |")
    if result.falsification:
        f = result.falsification
        mc = f["montecarlo_worst"] or {}
        lines += [
            "",
            f"## Falsification of {f['measure']} ({f['direction']}imised, {f['simulations']} simulations)",
            "",
            f"- falsifier worst: {_fmt(f['falsifier_worst']['value'])} "
            f"at `{json.dumps(f['falsifier_worst']['params'])}`",
            f"- Monte Carlo worst: {_fmt(mc.get('value'))} at `{json.dumps(mc.get('params'))}`",
            f"- failures among the falsifier's samples: {f['falsifier_failures']}",
        ]
        fc = f.get("falsifier_condition")
        if fc:
            lines.append(
                f"- falsifier's worst condition (worst mean over its {fc['neighbours']} nearest samples, "
                f"{_fmt(fc['local_mean'])}): `{json.dumps(fc['params'])}`"
            )
        c = f.get("confirmation")
        if c:
            lo, hi = c["worse_by_ci95"]
            lines.append(
                f"- that condition and the Monte Carlo's worst re-run on the same {c['runs']} fresh noise seeds: mean "
                f"{_fmt(c['falsifier_mean'])} (falsifier) against {_fmt(c['montecarlo_mean'])} (Monte Carlo); "
                f"the falsifier's condition is worse by {_fmt(c['worse_by'])}, 95 % interval [{_fmt(lo)}, {_fmt(hi)}]"
            )
    if result.margin:
        mg = result.margin
        lines += [
            "",
            f"## Margin to failure in {mg['key']} (level {mg['level']}, rule: {mg['rule']}, "
            f"{mg['trials']} trials a point)",
            "",
            f"margin: {_fmt(mg['margin']) if mg['margin'] is not None else 'none in the range'}"
            + (" (the low end already fails)" if mg["below_range"] else ""),
            "",
            "| x | failures | p | 95 % CI |",
            "|---|---|---|---|",
        ]
        lines += [
            f"| {_fmt(p['x'])} | {p['k']}/{p['n']} | {_fmt(p['p'])} | [{_fmt(p['lo'])}, {_fmt(p['hi'])}] |"
            for p in mg["points"]
        ]
    lines += [""]
    for name, path in figures.items():
        lines += [f"![{name}]({path.relative_to(folder).as_posix()})", ""]
    return "\n".join(lines)


def write_outputs(out, scenario, plan, controls, plan_cost, result: ValidationResult, tasks) -> dict[str, str]:
    """Write the three outputs into ``out`` (made if needed); returns {name: path}."""
    from planner.model.result import PlanResult
    from planner.protocol import ProtocolResult
    from sim.execution.simulate import sim_summary
    from sim.recording.ensemble import write_ensemble_recording

    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    paths = {"sqlite": str(write_db(folder / DB_NAME, result))}
    figures = write_figures(folder / "figures", scenario, result)
    with atomic_output(folder / REPORT_NAME) as o:
        o.tmp.write_text(report_text(result, figures, folder))
    paths["report"] = str(o.path)
    worst = worst_trial(result)
    sim = simulate_task(tasks[worst["trial"]], scenario)
    best = plan.best if isinstance(plan, ProtocolResult) else plan if isinstance(plan, PlanResult) else None
    summary = sim_summary(scenario, result.planner, worst["seed"], plan_cost, sim) | {"trial": worst["trial"]}
    ensemble = to_jsonable(_meta(result) | {"worst_trial": worst["trial"]})
    paths["recording"] = str(
        write_ensemble_recording(
            folder / RRD_NAME,
            scenario,
            best,
            sim,
            result.trajectories,
            [not r["success"] for r in result.trials],
            ensemble,
            summary=summary,
            params={"planner": result.planner, "seed": result.seed, "trial": worst["trial"]},
        )
    )
    paths["figures"] = str(folder / "figures")
    return paths
