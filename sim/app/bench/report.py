"""`costaware bench report DIR`: the paper's tables and figures from a sweep's ``results.sqlite``.

Writes ``DIR/report.md`` and PNG figures (matplotlib, the ``bench`` extra):

- Table I / Table II: average best J / T per planner and deadline without / with obstacles (mean +- one
  standard deviation over every (scenario, trial) pair of the group), and the same for the integral J.
- Table III: per planner at the largest deadline, average J / T, J and trajectory length, with the lattice A*
  reference and the fast-marching lower bound; ratios are averaged per scenario: mean over trials of the
  planner's J divided by the reference J (and by the bound), J / T likewise against the reference J / T.
- Table IV: runs started and successful runs per planner and scenario before the largest deadline (sum over
  trials; the per-trial mean in brackets).
- MuJoCo: J_sim / J_plan, RMS and max tracking error, goal reached and collisions of every trial's best plan.
- fig2 / fig5: average J / T vs deadline with 1-std error bars (without / with obstacles); fig1 / fig3: each
  scenario's cost map with every planner's best trajectory and the reference; fig4: example failures (CEPP).

A trial without a successful run by a deadline has no cost there: it is left out of the averages and the
count of such trials is shown beside the value.
"""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path
from typing import Any

import numpy as np

from sim.app.bench.sweep import RESULTS_NAME

__all__ = ["bench_report", "load_tables"]

COLORS = {"b-rrt": "black", "ca-rrt": "red", "cepp": "green", "ce-rrt": "blue", "lattice-astar": "magenta",
          "ompl-rrtstar": "orange", "ompl-informedrrtstar": "purple", "ompl-bitstar": "brown"}
PAPER_NAMES = {"ce-rrt": "CE-RRT (proposed)", "lattice-astar": "reference (lattice A*)"}


def _connect(d: Path) -> sqlite3.Connection:
    path = d / RESULTS_NAME if d.is_dir() else d
    if not path.exists():
        raise FileNotFoundError(f"bench report: no results file {path}")
    conn = sqlite3.connect(str(path))
    conn.row_factory = sqlite3.Row
    return conn


def load_tables(results_dir: str | Path) -> dict[str, Any]:
    """Every number the report shows, as plain dicts (for tests and for other tools)."""
    conn = _connect(Path(results_dir))
    meta = {r["key"]: r["value"] for r in conn.execute("SELECT key, value FROM meta")}
    config = json.loads(meta["config"])
    planners = [p for p in config["planners"]]
    budgets = [r[0] for r in conn.execute("SELECT DISTINCT budget, deadline_s FROM results "
                                          "ORDER BY deadline_s")]
    res = [dict(r) for r in conn.execute("SELECT * FROM results")]
    trials = [dict(r) for r in conn.execute("SELECT * FROM trials")]
    scen = {r["scenario"]: dict(r) for r in conn.execute("SELECT * FROM scenarios")}
    conn.close()
    last = budgets[-1] if budgets else None
    out: dict[str, Any] = {"meta": meta, "config": config, "planners": planners, "budgets": budgets,
                           "scenarios": scen, "trials": trials, "results": res}
    # Tables I / II (and the J version): group 0 = without obstacles, 1 = with
    for group in (0, 1):
        for col in ("best_mean_cost", "best_cost"):
            table: dict[str, dict[str, dict[str, float]]] = {}
            for p in planners:
                table[p] = {}
                for b in budgets:
                    rows = [r for r in res if r["planner"] == p and r["budget"] == b and r["has_obstacles"] == group]
                    vals = np.array([r[col] for r in rows if r[col] is not None], float)
                    table[p][b] = {"mean": float(vals.mean()) if len(vals) else float("nan"),
                                   "std": float(vals.std(ddof=1)) if len(vals) > 1 else float("nan"),
                                   "n": len(vals), "missing": len(rows) - len(vals)}
            out[f"table_{col}_{'obstacles' if group else 'free'}"] = table
    # Table III at the largest budget, per group
    for group in (0, 1):
        names = sorted(s for s, v in scen.items() if v["has_obstacles"] == group)
        t3: dict[str, dict[str, float]] = {}
        for p in planners:
            rows = [r for r in res if r["planner"] == p and r["budget"] == last and r["has_obstacles"] == group
                    and r["best_cost"] is not None]
            if not rows:
                t3[p] = {"n": 0}
                continue
            per_s = {}
            for s in {r["scenario"] for r in rows}:
                rs = [r for r in rows if r["scenario"] == s]
                per_s[s] = (np.mean([r["best_cost"] for r in rs]), np.mean([r["best_mean_cost"] for r in rs]))
            ratio_ref = [per_s[s][0] / scen[s]["ref_cost"] for s in per_s if s in scen and scen[s]["ref_success"]]
            ratio_ref_m = [per_s[s][1] / scen[s]["ref_mean_cost"] for s in per_s
                           if s in scen and scen[s]["ref_success"]]
            ratio_lb = [per_s[s][0] / scen[s]["lower_bound"] for s in per_s if s in scen]
            t3[p] = {"n": len(rows), "mean_cost": float(np.mean([r["best_mean_cost"] for r in rows])),
                     "cost": float(np.mean([r["best_cost"] for r in rows])),
                     "length": float(np.mean([r["best_length"] for r in rows])),
                     "J_over_ref": float(np.mean(ratio_ref)) if ratio_ref else float("nan"),
                     "JT_over_ref": float(np.mean(ratio_ref_m)) if ratio_ref_m else float("nan"),
                     "J_over_bound": float(np.mean(ratio_lb)) if ratio_lb else float("nan")}
        refs = [scen[s] for s in names if scen[s]["ref_success"]]
        if refs:
            t3["lattice-astar"] = {"n": len(refs), "mean_cost": float(np.mean([r["ref_mean_cost"] for r in refs])),
                                   "cost": float(np.mean([r["ref_cost"] for r in refs])),
                                   "length": float(np.mean([r["ref_length"] for r in refs])), "J_over_ref": 1.0,
                                   "JT_over_ref": 1.0,
                                   "J_over_bound": float(np.mean([r["ref_cost"] / r["lower_bound"] for r in refs]))}
        if names:
            t3["lower bound"] = {"n": len(names), "cost": float(np.mean([scen[s]["lower_bound"] for s in names])),
                                 "J_over_bound": 1.0}
        out[f"table3_{'obstacles' if group else 'free'}"] = t3
    # Table IV: runs and successes before the largest budget
    t4: dict[str, dict[str, dict[str, float]]] = {}
    for p in planners:
        t4[p] = {}
        for s in sorted({r["scenario"] for r in res}):
            rows = [r for r in res if r["planner"] == p and r["budget"] == last and r["scenario"] == s]
            if rows:
                t4[p][s] = {"runs": int(sum(r["n_runs"] for r in rows)),
                            "successes": int(sum(r["n_success"] for r in rows)), "trials": len(rows)}
    out["table4"] = t4
    # MuJoCo columns
    mj: dict[str, dict[str, float]] = {}
    for p in planners:
        rows = [t for t in trials if t["planner"] == p and t["J_sim"] is not None and t["J_plan"]]
        if rows:
            mj[p] = {"n": len(rows), "J_sim_over_J_plan": float(np.mean([t["J_sim"] / t["J_plan"] for t in rows])),
                     "rms_error_m": float(np.mean([t["sim_rms_error_m"] for t in rows])),
                     "max_error_m": float(np.max([t["sim_max_error_m"] for t in rows])),
                     "reached_goal": float(np.mean([t["sim_reached_goal"] for t in rows])),
                     "collisions": int(sum(t["sim_collided"] for t in rows))}
    refs = [v for v in scen.values() if v["ref_J_sim"] is not None]
    if refs:
        mj["lattice-astar"] = {"n": len(refs),
                               "J_sim_over_J_plan": float(np.mean([v["ref_J_sim"] / v["ref_cost"] for v in refs])),
                               "rms_error_m": float(np.mean([v["ref_sim_rms_error_m"] for v in refs])),
                               "max_error_m": float("nan"),
                               "reached_goal": float(np.mean([v["ref_sim_reached_goal"] for v in refs])),
                               "collisions": 0}
    out["mujoco"] = mj
    return out


# ------------------------------------------------------------------------------------------- markdown
def _f(x: float, digits: int = 4) -> str:
    return "–" if x is None or not np.isfinite(x) else f"{x:.{digits}f}"


def _name(p: str) -> str:
    return PAPER_NAMES.get(p, p)


def _cost_table(t: dict, budgets: list[str], unit: str) -> list[str]:
    lines = ["| planner | " + " | ".join(budgets) + " |", "|---" * (len(budgets) + 1) + "|"]
    for p, row in t.items():
        cells = []
        for b in budgets:
            c = row[b]
            cell = f"{_f(c['mean'])} ± {_f(c['std'])}" if c["n"] else "–"
            if c["missing"]:
                cell += f" ({c['missing']} w/o success)"
            cells.append(cell)
        lines.append(f"| {_name(p)} | " + " | ".join(cells) + " |")
    lines.append(f"\n{unit}; mean ± 1 std over every (scenario, trial) of the group.")
    return lines


def _markdown(tb: dict[str, Any], figures: list[str]) -> str:
    cfg, budgets = tb["config"], tb["budgets"]
    meta = tb["meta"]
    machine = json.loads(meta.get("machine", "{}"))
    versions = json.loads(meta.get("versions", "{}"))
    L = ["# Benchmark report (Suh & Oh, Sec. IV-D)", ""]
    budget_txt = (f"deadlines {', '.join(f'{d:g}' for d in cfg['deadlines'])} s (one trial run to the longest "
                  f"deadline serves every shorter one)" if cfg.get("deadlines") else f"{cfg['runs']} runs per trial")
    L += [f"- scenarios: {', '.join(cfg['scenarios'])}", f"- planners: {', '.join(cfg['planners'])}",
          f"- {cfg['trials']} trial(s) per (scenario, planner), {budget_txt}; best = lowest J / T",
          f"- machine: {machine.get('hostname')} ({machine.get('cpu')}, {machine.get('cpu_count')} CPUs, load at "
          f"start {machine.get('loadavg_at_start')}); versions: "
          + ", ".join(f"{k} {v}" for k, v in versions.items()), f"- created {meta.get('created')}", ""]
    for group, label, num in (("free", "without obstacles", "I"), ("obstacles", "with obstacles", "II")):
        t = tb[f"table_best_mean_cost_{group}"]
        if not any(c["n"] or c["missing"] for row in t.values() for c in row.values()):
            continue
        L += [f"## Table {num}: average cost J / T, scenarios {label}", ""]
        L += _cost_table(t, budgets, "J / T (cost units per s)")
        L += ["", f"### Table {num}b: average integral cost J, scenarios {label}", ""]
        L += _cost_table(tb[f"table_best_cost_{group}"], budgets, "J (cost units x s)")
        L.append("")
    for group, label in (("obstacles", "with obstacles"), ("free", "without obstacles")):
        t3 = tb[f"table3_{group}"]
        if not any(v.get("n") for v in t3.values()):
            continue
        L += [f"## Table III: average cost and trajectory length at the largest budget, scenarios {label}", "",
              "| planner | J / T | J | length (m) | J / J_ref | (J/T) / (J/T)_ref | J / lower bound |",
              "|---|---|---|---|---|---|---|"]
        for p, v in t3.items():
            if not v.get("n"):
                L.append(f"| {_name(p)} | – | – | – | – | – | – |")
                continue
            L.append(f"| {_name(p)} | {_f(v.get('mean_cost'))} | {_f(v.get('cost'), 2)} "
                     f"| {_f(v.get('length'), 1)} | {_f(v.get('J_over_ref'), 3)} | {_f(v.get('JT_over_ref'), 3)} "
                     f"| {_f(v.get('J_over_bound'), 3)} |")
        L += ["", "Ratios: per scenario (mean over trials) then averaged over scenarios. The paper reports CE-RRT "
              "about 10 % above A* (0.0391 vs 0.0354 J / T).", ""]
    t4 = tb["table4"]
    scen_names = sorted({s for row in t4.values() for s in row})
    if scen_names:
        L += [f"## Table IV: runs and successful runs before the largest budget ({budgets[-1] if budgets else ''})",
              "", "| planner | | " + " | ".join(scen_names) + " |", "|---" * (len(scen_names) + 2) + "|"]
        for p, row in t4.items():
            for what in ("runs", "successes"):
                cells = [f"{row[s][what]} ({row[s][what] / row[s]['trials']:.1f})" if s in row else "–"
                         for s in scen_names]
                L.append(f"| {_name(p) if what == 'runs' else ''} | {what} | " + " | ".join(cells) + " |")
        L += ["", "Sum over trials (mean per trial).", ""]
    mj = tb["mujoco"]
    if mj:
        L += ["## MuJoCo closed loop: every trial's best plan executed", "",
              "| planner | plans | J_sim / J_plan | RMS tracking error (m) | max error (m) | reached goal "
              "| collisions |",
              "|---|---|---|---|---|---|---|"]
        for p, v in mj.items():
            L.append(f"| {_name(p)} | {v['n']} | {_f(v['J_sim_over_J_plan'], 4)} | {_f(v['rms_error_m'], 4)} | "
                     f"{_f(v['max_error_m'], 4)} | {v['reached_goal'] * 100:.0f} % | {v['collisions']} |")
        L.append("")
    sc = tb["scenarios"]
    if sc:
        L += ["## Reference per scenario", "", "| scenario | lower bound J | rule | lattice J | lattice J / T | "
              "length (m) | gap % | wall s |", "|---|---|---|---|---|---|---|---|"]
        for s, v in sorted(sc.items()):
            L.append(f"| {s} | {_f(v['lower_bound'], 3)} | {v['lower_bound_rule']} | {_f(v['ref_cost'], 3)} | "
                     f"{_f(v['ref_mean_cost'])} | {_f(v['ref_length'], 1)} | {_f(v['ref_gap_percent'], 2)} | "
                     f"{_f((v['ref_wall_s'] or 0) + (v['bound_wall_s'] or 0), 1)} |")
        L.append("")
    if figures:
        L += ["## Figures", ""] + [f"![{f}]({f})" for f in figures]
    return "\n".join(L) + "\n"


# ------------------------------------------------------------------------------------------- figures
def _fig_cost_vs_deadline(tb: dict, group: str, path: Path, title: str) -> bool:
    import matplotlib.pyplot as plt

    cfg = tb["config"]
    if not cfg.get("deadlines"):
        return False
    t = tb[f"table_best_mean_cost_{group}"]
    deadlines = [float(b.rstrip("s")) for b in tb["budgets"]]
    fig, ax = plt.subplots(figsize=(6, 4))
    drawn = False
    for p, row in t.items():
        m = np.array([row[b]["mean"] for b in tb["budgets"]])
        s = np.array([row[b]["std"] for b in tb["budgets"]])
        if np.all(~np.isfinite(m)):
            continue
        ax.errorbar(deadlines, m, yerr=np.nan_to_num(s), marker="o", capsize=3, color=COLORS.get(p), label=_name(p))
        drawn = True
    if not drawn:
        plt.close(fig)
        return False
    ax.set_xlabel("deadline (s)")
    ax.set_ylabel("average cost J / T")
    ax.set_title(title)
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def _draw_map(ax, scenario) -> None:
    ws = scenario.workspace
    xs = np.linspace(ws.xmin, ws.xmax, 240)
    ys = np.linspace(ws.ymin, ws.ymax, 240)
    gx, gy = np.meshgrid(xs, ys)
    c = scenario.objective.running_cost_xy(gx, gy)
    ax.imshow(c, origin="lower", extent=(ws.xmin, ws.xmax, ws.ymin, ws.ymax), cmap="jet", alpha=0.75)
    if scenario.has_obstacles:
        free = scenario.world.is_free_xy(gx, gy).astype(float)
        ax.contourf(gx, gy, free, levels=[-0.5, 0.5], colors=["0.15"], alpha=0.9)
    ax.plot(*scenario.start[:2], "ko", ms=7)
    ax.add_patch(__import__("matplotlib.patches", fromlist=["Circle"]).Circle(
        scenario.goal, scenario.goal_radius, fill=False, color="k", lw=2))
    ax.set_aspect("equal")
    ax.set_xlim(ws.xmin, ws.xmax)
    ax.set_ylim(ws.ymin, ws.ymax)


def _states(scenario, controls_json: str | None) -> np.ndarray | None:
    if not controls_json:
        return None
    u = np.array(json.loads(controls_json), float)
    if u.size == 0:
        return None
    return scenario.car.rollout(np.array(scenario.start), u)[0]


def _fig_maps(tb: dict, group: int, path: Path, title: str) -> bool:
    import matplotlib.pyplot as plt

    from planner.scenario import load_scenario

    names = sorted(s for s, v in tb["scenarios"].items() if v["has_obstacles"] == group)
    names = names or sorted({t["scenario"] for t in tb["trials"] if t["has_obstacles"] == group})
    if not names:
        return False
    n = len(names)
    cols = min(n, 3)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 4.6 * rows), squeeze=False)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    for ax, s in zip(axes.ravel(), names, strict=False):
        sc = load_scenario(s)
        _draw_map(ax, sc)
        for p in tb["planners"]:
            rows_p = [t for t in tb["trials"] if t["scenario"] == s and t["planner"] == p
                      and t["best_mean_cost"] is not None]
            if not rows_p:
                continue
            best = min(rows_p, key=lambda t: t["best_mean_cost"])
            st = _states(sc, best["best_controls"])
            if st is not None:
                ax.plot(st[:, 0], st[:, 1], color=COLORS.get(p), lw=1.6, label=_name(p))
        ref = tb["scenarios"].get(s)
        if ref and ref["ref_success"]:
            st = _states(sc, ref["ref_controls"])
            if st is not None:
                ax.plot(st[:, 0], st[:, 1], color="magenta", lw=1.6, ls="--", label="reference")
        ax.set_title(s, fontsize=9)
        ax.legend(fontsize=6, loc="lower right")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return True


def _fig_failures(tb: dict, path: Path, planner: str = "cepp") -> bool:
    import matplotlib.pyplot as plt

    from planner.scenario import load_scenario

    rows = [t for t in tb["trials"] if t["failure_controls"] and t["planner"] == planner]
    rows.sort(key=lambda t: (-t["has_obstacles"], t["scenario"]))
    rows = rows[:4]
    if not rows:
        return False
    fig, axes = plt.subplots(1, len(rows), figsize=(4.6 * len(rows), 4.6), squeeze=False)
    for ax, t in zip(axes.ravel(), rows, strict=True):
        sc = load_scenario(t["scenario"])
        _draw_map(ax, sc)
        st = _states(sc, t["failure_controls"])
        if st is not None:
            ax.plot(st[:, 0], st[:, 1], color="lime", lw=2)
            ax.plot(st[-1, 0], st[-1, 1], "wx", ms=9, mew=2)
        ax.set_title(f"{t['scenario']}: {planner} run {t['failure_index']} (trial {t['trial']})", fontsize=8)
    fig.suptitle(f"Examples of failure from {planner.upper()} (did not reach the goal)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return True


def bench_report(results_dir: str | Path, figures: bool = True) -> dict[str, Any]:
    """Write ``report.md`` and the PNG figures into ``results_dir``; return the paths and the tables."""
    d = Path(results_dir)
    tb = load_tables(d)
    made: list[str] = []
    if figures:
        import matplotlib

        matplotlib.use("Agg")
        jobs = [("fig1_maps_free.png", lambda p: _fig_maps(tb, 0, p, "Fig. 1: best trajectories, no obstacles")),
                ("fig2_cost_vs_deadline_free.png",
                 lambda p: _fig_cost_vs_deadline(tb, "free", p, "Fig. 2: scenarios without obstacles")),
                ("fig3_maps_obstacles.png",
                 lambda p: _fig_maps(tb, 1, p, "Fig. 3: best trajectories, with obstacles")),
                ("fig4_cepp_failures.png", lambda p: _fig_failures(tb, p)),
                ("fig5_cost_vs_deadline_obstacles.png",
                 lambda p: _fig_cost_vs_deadline(tb, "obstacles", p, "Fig. 5: scenarios with obstacles"))]
        for name, job in jobs:
            if job(d / name):
                made.append(name)
    md = d / "report.md"
    md.write_text(_markdown(tb, made))
    return {"report": str(md), "figures": [str(d / f) for f in made], "tables": tb}
