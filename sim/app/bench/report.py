"""`costaware bench report DIR`: the paper's tables and figures from a sweep's ``results.sqlite``.

Writes ``DIR/report.md`` and five small PNG figures (matplotlib, the ``bench`` extra). Definitions (Suh & Oh,
Sec. IV-D; a *trial* is one (scenario, planner, seed) run of the deadline protocol, a *run* one planner call
inside it; the *best* of a trial at deadline t is its successful run with the lowest J / T that ended by t):

- Tables I / II: average best J / T (and, as Ib / IIb, the J of those runs) per planner and deadline
  without / with obstacles, mean +- 1 std over the trials that have a success by that deadline, with the
  number of trials covered (``n / N``). A trial without a success yet drops out, so the covered set changes
  with the deadline; the *paired* variant averages, at every deadline, the same trials: those with a
  success by every deadline (by the shortest one), whose J / T curves can only fall.
- Table III, the paper's way: per scenario the best trajectory over all trials at the longest deadline (the
  trajectories of the paper's Fig. 3), then the average over scenarios of its J / T, J and length (m and
  control steps of t_s), and of its ratios to the reference and the lower bound. Table III-mean (named
  apart) averages every trial instead, as Table II's last column does.
- Table IV: per planner and scenario at the longest deadline, summed over trials: finished runs, successes
  among them, runs cut off by the deadline (the protocol starts a run whenever time is left, so the last run
  of every trial is cut off), and the success rate over finished runs. With obstacles (the paper's) and
  without.
- Ordering: per deadline and scenario, every planner's mean best J / T and mean lowest J (each metric its
  own best run) with its trial count, and whether CE-RRT < CA-RRT < B-RRT (and, without obstacles,
  CE-RRT < CEPP) holds, with each margin as a percentage of the larger mean and in standard errors of the
  difference of the two means.
- MuJoCo: J_sim / J_plan, tracking errors, goal and collisions of every trial's best plan; the reference per
  scenario, with the J / T floor alpha + min C_map over the free space.
- fig1 / fig3: each scenario's map with every planner's best trajectory (Table III's) and the reference;
  fig2 / fig5: average J / T against the deadline (solid: every covered trial, with 1-std bars; dotted: the
  paired trials); fig4: example failures of CEPP.

**What J / T measures.** J / T has no minimiser over trajectories of free duration: a trajectory that
detours to the cheapest reachable spot and circles there before heading for the goal drives J / T towards
alpha + min C_map (0.1 on the normalised built-in maps) as it circles longer. The paper's problem (8) is an
infimum no planner attains, and the J / T of a planner's best is set by where its trajectory spends its
time. The lattice reference minimises J (as any grid A*, the paper's included, minimises an additive cost),
so ``(J/T) / (J/T)_ref`` compares with the J / T of the J-optimal path and is no distance from a J / T
optimum; it can fall below 1. A J / T-optimal reference needs a bounded problem: min J / T subject to
T <= T_max (by Dinkelbach's iteration, J - lambda T = integral of (C - lambda) dt is a shortest-path problem
whose negative loops where C < lambda are exactly the circling, so it is well posed only with the bound on
T, on a time-expanded lattice, and its answer depends on T_max). ``J / J_ref`` and ``J / lower bound`` are
distances from the optimum of the problem the planners solve, min J.
"""

from __future__ import annotations

import io
import json
import math
import sqlite3
from pathlib import Path
from typing import Any

import numpy as np

from sim.app.bench.sweep import RESULTS_NAME

__all__ = ["bench_report", "jt_floor", "load_tables"]

COLORS = {"b-rrt": "black", "ca-rrt": "red", "cepp": "green", "ce-rrt": "blue", "lattice-astar": "magenta",
          "ompl-rrtstar": "orange", "ompl-informedrrtstar": "purple", "ompl-bitstar": "brown"}
PAPER_NAMES = {"b-rrt": "B-RRT", "ca-rrt": "CA-RRT", "cepp": "CEPP", "ce-rrt": "CE-RRT (proposed)",
               "lattice-astar": "reference (lattice A*)"}
SHORT_NAMES = {"b-rrt": "B", "ca-rrt": "CA", "cepp": "CEPP", "ce-rrt": "CE"}
# The paper's ordering claims, as (lower, higher) pairs: CE-RRT < CA-RRT < B-RRT, and CE-RRT < CEPP without
# obstacles (the paper leaves CEPP out of its obstacle tables: it rarely reached the goal there).
ORDER_CLAIMS = {"free": [[("ce-rrt", "ca-rrt"), ("ca-rrt", "b-rrt")], [("ce-rrt", "cepp")]],
                "obstacles": [[("ce-rrt", "ca-rrt"), ("ca-rrt", "b-rrt")]]}
# The paper's Table III (scenarios with obstacles, 600 s): J / T and trajectory length (control steps)
PAPER_TABLE3 = {"b-rrt": (0.0580, 661), "ca-rrt": (0.0443, 753), "ce-rrt": (0.0391, 703), "A*": (0.0354, 622)}
GROUPS = (("free", 0, "without obstacles"), ("obstacles", 1, "with obstacles"))


def _connect(d: Path) -> sqlite3.Connection:
    path = d / RESULTS_NAME if d.is_dir() else d
    if not path.exists():
        raise FileNotFoundError(f"bench report: no results file {path}")
    conn = sqlite3.connect(str(path))
    conn.row_factory = sqlite3.Row
    return conn


def _stats(vals: list[float]) -> dict[str, float]:
    a = np.asarray(vals, float)
    return {"mean": float(a.mean()) if len(a) else float("nan"),
            "std": float(a.std(ddof=1)) if len(a) > 1 else float("nan"), "n": int(len(a))}


def _finite(x: Any) -> bool:
    return x is not None and math.isfinite(x)


def _mean(vals: list[float]) -> float:
    return float(np.mean(vals)) if vals else float("nan")


# ------------------------------------------------------------------------------------------ scenarios
def _scenario_obj(cache: dict[str, Any], name: str, scen: dict[str, dict]) -> Any:
    """The scenario of a sweep: the built-in of that name, else the TOML the sweep stored; None if neither."""
    if name in cache:
        return cache[name]
    import tomllib

    from planner.scenario import ScenarioError, load_scenario, parse_scenario

    sc = None
    try:
        sc = load_scenario(name)
    except ScenarioError:
        toml = (scen.get(name) or {}).get("toml")
        if toml:
            try:
                sc = parse_scenario(tomllib.loads(toml), f"{name} (stored in the results file)")
            except (ScenarioError, tomllib.TOMLDecodeError):
                sc = None
    cache[name] = sc
    return sc


def jt_floor(scenario: Any) -> float:
    """alpha + the least C_map over the free space: no feasible trajectory has a lower J / T (a time average of
    C = alpha + C_map (+ w Phi >= 0)); circling near the minimum comes close where the map is flat there.

    The bilinear map's least value over a cell is at one of its corners, and a cell that holds a free point
    has a free corner (unless two zones almost touch across it), so the minimum is taken over the free
    nodes and their eight neighbours.
    """
    from planner.export import scenario_arrays

    z = scenario_arrays(scenario)
    free = z["free"]
    near = free.copy()
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            shifted = np.zeros_like(free)
            ys = slice(max(dy, 0), free.shape[0] + min(dy, 0))
            yd = slice(max(-dy, 0), free.shape[0] + min(-dy, 0))
            xs = slice(max(dx, 0), free.shape[1] + min(dx, 0))
            xd = slice(max(-dx, 0), free.shape[1] + min(-dx, 0))
            shifted[yd, xd] = free[ys, xs]
            near |= shifted
    if not near.any():
        return float("nan")
    return float(scenario.alpha + z["grid"][near].min())


LOOPS = 10  # loops the loitering check inserts into the reference


def loiter_check(scenario: Any, controls: np.ndarray, loops: int = LOOPS) -> dict[str, float]:
    """J / T of a plan with ``loops`` closed circles inserted at the cheapest feasible place on its route.

    A circle of n control periods at the constant turn rate 2 pi / (n t_s) (n the fewest periods within the
    turn-rate bound) returns to the same pose, so the rest of the plan is unchanged and still ends in the goal
    disk; every loop adds its J_loop and n t_s of time, so J / T falls towards J_loop / (n t_s) the more loops
    there are. The loops stay feasible and outside the goal disk, so the plan still first enters the disk
    at its end; the result is checked with the objective's own evaluation. Returns the plan's J / T, the
    J / T with the loops, and the limit.
    """
    obj, car = scenario.objective, scenario.car
    u = np.asarray(controls, dtype=float)
    start = np.array(scenario.start, dtype=float)
    states = car.rollout(start, u)[0]
    n = math.ceil(2 * math.pi / (car.max_turn_rate * car.ts) - 1e-9)
    w = 2 * math.pi / (n * car.ts)
    best = (math.inf, 0, 1.0)
    for sign in (1.0, -1.0):  # a loop at every state before the goal, left and right
        ev = obj.evaluate(states[:-1], np.full((len(states) - 1, n), sign * w))
        keep = ev.feasible & (ev.goal_distance.min(axis=1) >= scenario.goal_radius)  # and outside the goal disk
        cost = np.where(keep, ev.cost, np.inf)
        i = int(np.argmin(cost))
        best = min(best, (float(cost[i]), i, sign))
    j_loop, i, sign = best
    base = obj.plan_metrics(start, u)
    out = {"mean_cost": base.mean_cost, "loops": loops, "loop_s": n * car.ts, "mean_cost_loops": math.nan,
           "mean_cost_limit": j_loop / (n * car.ts) if math.isfinite(j_loop) else math.nan}
    if math.isfinite(j_loop):
        m = obj.plan_metrics(start, np.concatenate([u[:i], np.full(loops * n, sign * w), u[i:]]))
        if m.feasible and m.reached_goal:
            out["mean_cost_loops"] = m.mean_cost
    return out


# ------------------------------------------------------------------------------------------ tables
def _cost_tables(res: list[dict], planners: list[str], budgets: list[str], group: int, col: str) -> dict:
    """Tables I / II (col best_mean_cost) and Ib / IIb (best_cost): every covered trial, and the paired ones."""
    table: dict[str, Any] = {}
    paired: dict[str, Any] = {}
    for p in planners:
        rows = [r for r in res if r["planner"] == p and r["has_obstacles"] == group]
        by_trial: dict[tuple, dict[str, Any]] = {}
        for r in rows:
            by_trial.setdefault((r["scenario"], r["trial"]), {})[r["budget"]] = r[col]
        total = len(by_trial)
        table[p] = {}
        for b in budgets:
            vals = [v[b] for v in by_trial.values() if v.get(b) is not None]
            table[p][b] = _stats(vals) | {"of": total, "missing": total - len(vals)}
        keep = [k for k, v in by_trial.items() if all(v.get(b) is not None for b in budgets)]
        paired[p] = {"n": len(keep), "of": total, "trials": sorted(keep)}
        for b in budgets:
            paired[p][b] = _stats([by_trial[k][b] for k in keep])
    return {"all": table, "paired": paired}


def _steps(duration_s: float | None, ts: float | None) -> float:
    if not (_finite(duration_s) and _finite(ts)) or ts <= 0:
        return float("nan")
    return float(round(duration_s / ts))


def _duration(r: dict) -> float:
    """T (s) of a result row's best run, J / (J / T)."""
    return r["best_cost"] / r["best_mean_cost"] if r["best_mean_cost"] else float("nan")


def _ratio(chosen: dict[str, list[dict]], scen: dict[str, dict], num: str, den: str) -> float:
    """Per scenario the mean over its chosen rows of row[num] / reference[den], then the mean over scenarios
    (a scenario without a successful reference, or without a bound, is left out)."""
    vals = []
    for s, rs in chosen.items():
        ref = scen.get(s)
        if ref is None or not ref[den] or (den != "lower_bound" and not ref["ref_success"]):
            continue
        vals.append(float(np.mean([r[num] / ref[den] for r in rs])))
    return _mean(vals)


def _table3(res: list[dict], scen: dict[str, dict], planners: list[str], last: str | None, group: int,
            ts: dict[str, float], paper_way: bool) -> dict[str, dict[str, float]]:
    """Table III at the last budget. paper_way: per scenario the best trial, then the mean over scenarios;
    otherwise (Table III-mean) the mean over every trial with a success, ratios per scenario then averaged."""
    names = sorted({r["scenario"] for r in res if r["has_obstacles"] == group} |
                   {s for s, v in scen.items() if v["has_obstacles"] == group})
    out: dict[str, dict[str, float]] = {}
    for p in planners:
        ok = [r for r in res if r["planner"] == p and r["budget"] == last and r["has_obstacles"] == group
              and r["best_cost"] is not None]
        per: dict[str, list[dict]] = {}
        for r in ok:
            per.setdefault(r["scenario"], []).append(r)
        if not per:
            out[p] = {"n": 0, "of": len(names)}
            continue
        chosen: dict[str, list[dict]] = {}
        for s, rs in per.items():
            chosen[s] = [min(rs, key=lambda r: (r["best_mean_cost"], r["trial"]))] if paper_way else rs
        pool = [r for rs in chosen.values() for r in rs]
        row = {"n": len(pool), "scenarios": len(chosen), "of": len(names),
               "mean_cost": _mean([r["best_mean_cost"] for r in pool]), "cost": _mean([r["best_cost"] for r in pool]),
               "length": _mean([r["best_length"] for r in pool]),
               "steps": _mean([_steps(_duration(r), ts.get(r["scenario"])) for r in pool]),
               "JT_over_ref": _ratio(chosen, scen, "best_mean_cost", "ref_mean_cost"),
               "J_over_ref": _ratio(chosen, scen, "best_cost", "ref_cost"),
               "J_over_bound": _ratio(chosen, scen, "best_cost", "lower_bound")}
        if paper_way:
            row["per_scenario"] = {s: {"trial": rs[0]["trial"], "mean_cost": rs[0]["best_mean_cost"],
                                       "cost": rs[0]["best_cost"], "length": rs[0]["best_length"]}
                                   for s, rs in sorted(chosen.items())}
        out[p] = row
    refs = [scen[s] for s in names if s in scen and scen[s]["ref_success"]]
    if refs:
        out["lattice-astar"] = {"n": len(refs), "scenarios": len(refs), "of": len(names),
                                "mean_cost": _mean([r["ref_mean_cost"] for r in refs]),
                                "cost": _mean([r["ref_cost"] for r in refs]),
                                "length": _mean([r["ref_length"] for r in refs]),
                                "steps": _mean([_steps(r["ref_duration"], ts.get(r["scenario"])) for r in refs]),
                                "JT_over_ref": 1.0, "J_over_ref": 1.0,
                                "J_over_bound": _mean([r["ref_cost"] / r["lower_bound"] for r in refs
                                                       if r["lower_bound"]])}
    bounds = [scen[s]["lower_bound"] for s in names if s in scen and scen[s]["lower_bound"]]
    if bounds:
        out["lower bound"] = {"n": len(bounds), "scenarios": len(bounds), "of": len(names), "cost": _mean(bounds),
                              "J_over_bound": 1.0}
    return out


def _table4(res: list[dict], planners: list[str], last: str | None, group: int) -> dict[str, dict[str, dict]]:
    """Runs at the last budget, summed over trials: finished, successes, cut off, success rate over finished."""
    out: dict[str, dict[str, dict]] = {}
    for p in planners:
        rows = [r for r in res if r["planner"] == p and r["budget"] == last and r["has_obstacles"] == group]
        if not rows:
            continue
        out[p] = {}
        for s in sorted({r["scenario"] for r in rows}) + ["all"]:
            rs = rows if s == "all" else [r for r in rows if r["scenario"] == s]
            started = sum(r["n_runs"] for r in rs)
            cut = sum(r["n_unfinished"] for r in rs)
            succ = sum(r["n_success"] for r in rs)
            fin = started - cut
            out[p][s] = {"trials": len(rs), "started": started, "finished": fin, "successes": succ, "cut_off": cut,
                         "success_rate": succ / fin if fin else float("nan")}
    return out


MIN_TRIALS_FOR_SE = 3  # below this a sample std is too rough to quote a margin in standard errors


def _margin(lo: dict, hi: dict) -> dict[str, float]:
    """hi - lo as a fraction of hi, and in standard errors of the difference of the two means (NaN unless
    both means cover at least MIN_TRIALS_FOR_SE trials)."""
    diff = hi["mean"] - lo["mean"]
    enough = min(lo["n"], hi["n"]) >= MIN_TRIALS_FOR_SE
    se = math.sqrt(lo["std"] ** 2 / lo["n"] + hi["std"] ** 2 / hi["n"]) if enough else math.nan
    return {"diff": diff, "rel": diff / hi["mean"] if hi["mean"] else math.nan,
            "z": diff / se if se and math.isfinite(se) and se > 0 else math.nan, "holds": bool(diff > 0)}


def _ordering(res: list[dict], planners: list[str], budgets: list[str], group_name: str, group: int) -> dict:
    """Per budget and scenario: each planner's mean best J / T (best_mean_cost) and mean lowest J (min_cost:
    each metric its own best run), with counts, and the paper's claims."""
    names = sorted({r["scenario"] for r in res if r["has_obstacles"] == group})
    claims = [c for c in ORDER_CLAIMS[group_name] if all(p in planners for pair in c for p in pair)]
    out: dict[str, Any] = {"claims": claims, "cells": {}, "summary": {}}
    for col in ("best_mean_cost", "min_cost"):
        cells: dict[str, dict[str, Any]] = {}
        tally = {i: [0, 0] for i in range(len(claims))}
        for b in budgets:
            cells[b] = {}
            for s in names:
                rows = [r for r in res if r["scenario"] == s and r["budget"] == b]
                stats = {}
                for p in planners:
                    rp = [r for r in rows if r["planner"] == p]
                    stats[p] = _stats([r[col] for r in rp if r[col] is not None]) | {"of": len(rp)}
                verdicts = []
                for i, claim in enumerate(claims):
                    if any(stats[p]["n"] == 0 for pair in claim for p in pair):
                        verdicts.append(None)
                        continue
                    margins = [_margin(stats[lo], stats[hi]) for lo, hi in claim]
                    holds = all(m["holds"] for m in margins)
                    verdicts.append({"holds": holds, "margins": margins})
                    tally[i][0] += holds
                    tally[i][1] += 1
                cells[b][s] = {"planners": stats, "claims": verdicts}
        out["cells"][col] = cells
        out["summary"][col] = [{"claim": claims[i], "holds": t[0], "evaluated": t[1]} for i, t in tally.items()]
    return out


def load_tables(results_dir: str | Path, floors: bool = True) -> dict[str, Any]:
    """Every number the report shows, as plain dicts (for tests and for other tools).

    ``floors``: also compute each scenario's J / T floor (:func:`jt_floor`; builds the scenario's cost map).
    """
    conn = _connect(Path(results_dir))
    meta = {r["key"]: r["value"] for r in conn.execute("SELECT key, value FROM meta")}
    config = json.loads(meta["config"])
    planners = list(config["planners"])
    budgets = [r[0] for r in conn.execute("SELECT budget, min(deadline_s) AS d FROM results GROUP BY budget "
                                          "ORDER BY d")]
    res = [dict(r) for r in conn.execute("SELECT * FROM results ORDER BY scenario, planner, trial")]
    trials = [dict(r) for r in conn.execute("SELECT * FROM trials ORDER BY scenario, planner, trial")]
    scen = {r["scenario"]: dict(r) for r in conn.execute("SELECT * FROM scenarios")}
    runs: dict[tuple, list[tuple]] = {}
    for r in conn.execute("SELECT scenario, planner, trial, end_s, success, unfinished, cost FROM runs"):
        runs.setdefault(tuple(r[:3]), []).append(tuple(r[3:]))
    conn.close()
    for r in res:  # each trial's lowest J by the deadline (the best run by J, not the best by J / T)
        d = r["deadline_s"]
        js = [j for end, ok, unf, j in runs.get((r["scenario"], r["planner"], r["trial"]), [])
              if ok and not unf and (d is None or end <= d)]
        r["min_cost"] = min(js) if js else None
    last = budgets[-1] if budgets else None
    cache: dict[str, Any] = {}
    names = sorted({r["scenario"] for r in res} | set(scen))
    ts: dict[str, float] = {}
    for s in names:
        sc = _scenario_obj(cache, s, scen)
        if sc is not None:
            ts[s] = sc.car.ts
    out: dict[str, Any] = {"meta": meta, "config": config, "planners": planners, "budgets": budgets,
                           "scenarios": scen, "trials": trials, "results": res, "ts": ts}
    for gname, group, _label in GROUPS:
        for col in ("best_mean_cost", "best_cost"):
            t = _cost_tables(res, planners, budgets, group, col)
            out[f"table_{col}_{gname}"] = t["all"]
            out[f"table_{col}_{gname}_paired"] = t["paired"]
        out[f"table3_{gname}"] = _table3(res, scen, planners, last, group, ts, paper_way=True)
        out[f"table3_mean_{gname}"] = _table3(res, scen, planners, last, group, ts, paper_way=False)
        out[f"table4_{gname}"] = _table4(res, planners, last, group)
        out[f"ordering_{gname}"] = _ordering(res, planners, budgets, gname, group)
    out["jt_floor"], out["loiter"] = {}, {}
    if floors:
        for s in names:
            sc = _scenario_obj(cache, s, scen)
            if sc is None:
                continue
            out["jt_floor"][s] = jt_floor(sc)
            ref = scen.get(s)
            if ref and ref["ref_success"] and ref["ref_controls"]:
                lo = loiter_check(sc, np.array(json.loads(ref["ref_controls"]), float))
                group = "obstacles" if ref["has_obstacles"] else "free"
                bests = [v["per_scenario"][s]["mean_cost"] for v in out[f"table3_{group}"].values()
                         if s in v.get("per_scenario", {})]
                # does the looping reference beat every planner's best trajectory (Table III's) in J / T?
                lo["beats_planners"] = bool(bests) and _finite(lo["mean_cost_loops"]) and \
                    lo["mean_cost_loops"] < min(bests)
                out["loiter"][s] = lo
    mj: dict[str, dict[str, float]] = {}
    for p in planners:
        rows = [t for t in trials if t["planner"] == p and t["J_sim"] is not None and t["J_plan"]]
        if rows:
            mj[p] = {"n": len(rows), "J_sim_over_J_plan": _mean([t["J_sim"] / t["J_plan"] for t in rows]),
                     "rms_error_m": _mean([t["sim_rms_error_m"] for t in rows]),
                     "max_error_m": float(np.max([t["sim_max_error_m"] for t in rows])),
                     "reached_goal": _mean([t["sim_reached_goal"] for t in rows]),
                     "collisions": int(sum(t["sim_collided"] for t in rows))}
    refs = [v for v in scen.values() if v["ref_J_sim"] is not None]
    if refs:
        mj["lattice-astar"] = {"n": len(refs),
                               "J_sim_over_J_plan": _mean([v["ref_J_sim"] / v["ref_cost"] for v in refs]),
                               "rms_error_m": _mean([v["ref_sim_rms_error_m"] for v in refs]),
                               "max_error_m": float("nan"),
                               "reached_goal": _mean([v["ref_sim_reached_goal"] for v in refs]), "collisions": 0}
    out["mujoco"] = mj
    return out


# ------------------------------------------------------------------------------------------- markdown
def _f(x: Any, digits: int = 4) -> str:
    return "–" if not _finite(x) else f"{x:.{digits}f}"


def _name(p: str) -> str:
    return PAPER_NAMES.get(p, p)


def _pct(x: float) -> str:
    return "–" if not _finite(x) else f"{x * 100:+.1f} %"


def _cost_table(t: dict, budgets: list[str], digits: int) -> list[str]:
    lines = ["| planner | " + " | ".join(budgets) + " |", "|---" * (len(budgets) + 1) + "|"]
    for p, row in t.items():
        cells = []
        for b in budgets:
            c = row[b]
            cells.append((f"{_f(c['mean'], digits)} ± {_f(c['std'], digits)}" if c["n"] else "–")
                         + f" ({c['n']}/{c['of']})")
        lines.append(f"| {_name(p)} | " + " | ".join(cells) + " |")
    return lines


def _paired_table(t: dict, budgets: list[str], digits: int) -> list[str]:
    lines = ["| planner | trials | " + " | ".join(budgets) + " |", "|---" * (len(budgets) + 2) + "|"]
    for p, row in t.items():
        cells = [f"{_f(row[b]['mean'], digits)} ± {_f(row[b]['std'], digits)}" if row["n"] else "–" for b in budgets]
        lines.append(f"| {_name(p)} | {row['n']}/{row['of']} | " + " | ".join(cells) + " |")
    return lines


def _command(cfg: dict[str, Any]) -> str:
    from planner.scenario import scenario_sets

    scen = list(cfg["scenarios"])
    sets = [k for k, v in scenario_sets().items() if sorted(v) == sorted(scen)]
    parts = ["costaware bench paper", f"--set {sets[0]}" if sets else f"--scenarios {','.join(scen)}",
             f"--planners {','.join(cfg['planners'])}"]
    if cfg.get("deadlines"):
        parts.append(f"--deadlines {','.join(f'{d:g}' for d in cfg['deadlines'])}")
    else:
        parts.append(f"--runs {cfg['runs']}")
    parts += [f"--trials {cfg['trials']}", f"--seed {cfg.get('base_seed', 0)}"]
    if not cfg.get("simulate", True):
        parts.append("--no-sim")
    if not cfg.get("reference", True):
        parts.append("--no-reference")
    return " ".join(parts)


def _header(tb: dict[str, Any]) -> list[str]:
    cfg, meta = tb["config"], tb["meta"]
    machine = json.loads(meta.get("machine", "{}"))
    versions = json.loads(meta.get("versions", "{}"))
    budget_txt = (f"deadlines {', '.join(f'{d:g}' for d in cfg['deadlines'])} s (one trial run to the longest "
                  f"deadline serves every shorter one)" if cfg.get("deadlines") else f"{cfg['runs']} runs per trial")
    task_s = sum((t["wall_s"] or 0.0) for t in tb["trials"])
    wall = meta.get("wall_s_last")
    L = ["# Benchmark report (Suh & Oh, Sec. IV-D)", "",
         f"- command: `{_command(cfg)}`",
         f"- scenarios: {', '.join(cfg['scenarios'])}", f"- planners: {', '.join(cfg['planners'])}",
         f"- {cfg['trials']} trial(s) per (scenario, planner), {budget_txt}; a trial's best = its successful "
         "run with the lowest J / T (eq. 8)",
         f"- machine: {machine.get('hostname')} ({machine.get('cpu')}, {machine.get('cpu_count')} CPUs, load "
         f"average at start {machine.get('loadavg_at_start')}); versions: "
         + ", ".join(f"{k} {v}" for k, v in versions.items()),
         f"- created {meta.get('created')}; wall time of the last `bench paper` call "
         f"{float(wall):.0f} s" if wall else f"- created {meta.get('created')}",
         f"- resumed {meta.get('resumed', '0')} time(s); {len(tb['trials'])} trials took {task_s:.0f} s of "
         "worker time in all", ""]
    lo = tb.get("loiter", {})
    loiter_txt = ""
    if lo:
        k = sum(v.get("beats_planners", False) for v in lo.values())
        loiter_txt = (f": the J-optimal reference route with {LOOPS} loops added has a lower J / T than every "
                      f"planner's best trajectory in {k} of {len(lo)} scenarios (reference table)")
    L += ["A *trial* is one run of the deadline protocol (Sec. IV-D): the planner restarted with independent "
          "seeds until the deadline; its *best* at deadline t is the successful run with the lowest J / T that "
          "ended by t. J = integral of C dt (cost x s), C = alpha + C_map; J / T is the paper's mean cost. "
          "Costs are on this project's maps (C_map normalised to [0, 1], alpha = 0.1), not the paper's scale: "
          "compare orderings and ratios, not values.", "",
          "**J / T has no minimiser.** Over trajectories of free duration, one that detours to the cheapest "
          "reachable spot and circles there before heading for the goal drives J / T towards alpha + min C_map "
          "(the *J / T floor*, 0.1 on most of these maps) as it circles longer, so the J / T of a best run "
          "reflects where its trajectory spends its time" + loiter_txt + ". The lattice reference minimises J (as "
          "a grid A*, the paper's included, minimises an additive cost): **(J/T) / (J/T)_ref compares with the "
          "J / T of the J-optimal path, not with a J / T optimum**, and can fall below 1. A J / T-optimal "
          "reference would need a bound T <= T_max (Dinkelbach's iteration turns min J / T into shortest "
          "paths under C - lambda, whose negative loops where C < lambda are the circling; with the bound, a "
          "time-expanded lattice) and would depend on T_max. J / J_ref and J / lower bound measure the "
          "distance from the optimum of the problem the planners solve, min J.", ""]
    return L


def _table3_lines(t3: dict, label: str, paper_way: bool) -> list[str]:
    if paper_way:
        title = f"## Table III: the best trajectory per scenario at the longest deadline, scenarios {label}"
        how = ("Per scenario the best (lowest J / T) trajectory over all trials at the longest deadline (those "
               "of Fig. 1 / Fig. 3), then the mean over scenarios; ratios per scenario, then averaged. "
               "Length in m and in control steps of t_s (the paper's unit).")
    else:
        title = f"### Table III-mean: every trial at the longest deadline, scenarios {label}"
        how = ("The mean over every trial with a success at the longest deadline (as Table II's last column); "
               "ratios: per scenario the mean over its trials, then averaged over scenarios.")
    L = [title, "", "| planner | scenarios | J / T | J | length (m) | length (steps) | (J/T) / (J/T)_ref | "
         "J / J_ref | J / lower bound |", "|---|---|---|---|---|---|---|---|---|"]
    for p, v in t3.items():
        count = f"{v.get('scenarios', 0)}/{v.get('of', 0)}"
        if not v.get("n"):
            L.append(f"| {_name(p)} | {count} | – | – | – | – | – | – | – |")
            continue
        L.append(f"| {_name(p)} | {count} | {_f(v.get('mean_cost'))} | {_f(v.get('cost'), 2)} "
                 f"| {_f(v.get('length'), 1)} | {_f(v.get('steps'), 0)} | {_f(v.get('JT_over_ref'), 3)} "
                 f"| {_f(v.get('J_over_ref'), 3)} | {_f(v.get('J_over_bound'), 3)} |")
    L += ["", how + " (J/T) / (J/T)_ref divides by the J / T of the J-optimal lattice path (see above)."]
    if paper_way and label == "with obstacles":
        pa = PAPER_TABLE3
        L.append("The paper's Table III (600 s, its own cost scale): (J/T) / (J/T)_A* = "
                 + ", ".join(f"{pa[p][0] / pa['A*'][0]:.3f} ({_name(p)})" for p in ("b-rrt", "ca-rrt", "ce-rrt"))
                 + "; lengths " + ", ".join(f"{pa[p][1]}" for p in ("b-rrt", "ca-rrt", "ce-rrt", "A*"))
                 + " steps (B-RRT, CA-RRT, proposed, A*).")
    return L + [""]


def _table4_lines(t4: dict, label: str, last: str | None, paper: bool) -> list[str]:
    names = sorted({s for row in t4.values() for s in row if s != "all"})
    if not names:
        return []
    cols = names + ["all"]
    trials = {r["trials"] for row in t4.values() for s, r in row.items() if s != "all"}
    when = f"before the longest deadline ({last})" if last != "all" else "of every trial (a fixed number of runs)"
    L = [f"## Table IV: runs {when}, scenarios {label}" + ("" if paper else " (not in the paper)"), "",
         "| planner | | " + " | ".join(cols) + " |", "|---" * (len(cols) + 2) + "|"]
    for p, row in t4.items():
        for i, (what, key) in enumerate((("finished runs", "finished"), ("successes", "successes"),
                                         ("cut off", "cut_off"), ("success rate", "success_rate"))):
            cells = []
            for s in cols:
                if s not in row:
                    cells.append("–")
                elif key == "success_rate":
                    cells.append("–" if not _finite(row[s][key]) else f"{row[s][key] * 100:.0f} %")
                else:
                    cells.append(str(row[s][key]))
            L.append(f"| {_name(p) if i == 0 else ''} | {what} | " + " | ".join(cells) + " |")
    per = f"{min(trials)}" if len(trials) == 1 else f"{min(trials)}–{max(trials)}"
    L += ["", f"Sums over {per} trials per scenario. A run is *finished* when it returned before the deadline "
          "(success or failure); the run still going at the deadline is *cut off*, one per trial and deadline, "
          "and is neither. Success rate = successes / finished runs."]
    if paper:
        L.append("The paper (600 s, 10 trials, with obstacles): CA-RRT 321 of 492 runs succeeded (65 %), CEPP 4 "
                 "of 358 (1 %), the proposed 117 of 124 (94 %).")
    return L + [""]


def _ordering_lines(od: dict, budgets: list[str], planners: list[str], label: str) -> list[str]:
    claims = od["claims"]
    if not claims:
        return []
    shown = [p for p in ("b-rrt", "ca-rrt", "cepp", "ce-rrt") if p in planners] + \
        [p for p in planners if p not in ("b-rrt", "ca-rrt", "cepp", "ce-rrt")]

    def claim_txt(c) -> str:
        return " < ".join([SHORT_NAMES.get(c[0][0], c[0][0])] + [SHORT_NAMES.get(hi, hi) for _, hi in c])

    L = [f"### Scenarios {label}", ""]
    for col, what, digits in (("best_mean_cost", "J / T", 4), ("min_cost", "J", 2)):
        summ = od["summary"][col]
        L.append(f"**{what}**: " + "; ".join(f"{claim_txt(s['claim'])} holds in {s['holds']} of {s['evaluated']} "
                                             "(scenario, deadline) cells" for s in summ) + ".")
        L.append("")
        L += ["| deadline | scenario | " + " | ".join(SHORT_NAMES.get(p, p) for p in shown) + " | "
              + " | ".join(claim_txt(c) for c in claims) + " |", "|---" * (2 + len(shown) + len(claims)) + "|"]
        for b in budgets:
            for s, cell in od["cells"][col][b].items():
                vals = [f"{_f(cell['planners'][p]['mean'], digits)} ({cell['planners'][p]['n']}/"
                        f"{cell['planners'][p]['of']})" for p in shown]
                verdicts = []
                for v in cell["claims"]:
                    if v is None:
                        verdicts.append("n/a")
                        continue
                    ms = ", ".join(f"{_pct(m['rel'])}" + (f" ({m['z']:.1f} se)" if _finite(m["z"]) else "")
                                   for m in v["margins"])
                    verdicts.append(f"{'yes' if v['holds'] else '**no**'}: {ms}")
                L.append(f"| {b} | {s} | " + " | ".join(vals) + " | " + " | ".join(verdicts) + " |")
        L.append("")
    return L


def _markdown(tb: dict[str, Any], figures: list[str]) -> str:
    budgets = tb["budgets"]
    last = budgets[-1] if budgets else None
    L = _header(tb)
    for (gname, _g, label), num in zip(GROUPS, ("I", "II"), strict=True):
        t = tb[f"table_best_mean_cost_{gname}"]
        if not any(c["of"] for row in t.values() for c in row.values()):
            continue
        L += [f"## Table {num}: average best J / T, scenarios {label}", ""]
        L += _cost_table(t, budgets, 4)
        L += ["", "J / T (cost units per s), mean ± 1 std over the trials with a success by the deadline; "
              "(n/N): trials covered of all trials of the group.", "",
              f"### Table {num}-paired: the same trials at every deadline", ""]
        L += _paired_table(tb[f"table_best_mean_cost_{gname}_paired"], budgets, 4)
        L += ["", "Only the trials with a success by every deadline (each planner its own; trials: how many).", "",
              f"### Table {num}b: average J of the same best runs (cost units x s), scenarios {label}", ""]
        L += _cost_table(tb[f"table_best_cost_{gname}"], budgets, 2)
        L += ["", f"### Table {num}b-paired", ""]
        L += _paired_table(tb[f"table_best_cost_{gname}_paired"], budgets, 2)
        L.append("")
    for gname, _g, label in reversed(GROUPS):
        if not any(v.get("n") for v in tb[f"table3_{gname}"].values()):
            continue
        L += _table3_lines(tb[f"table3_{gname}"], label, True)
        L += _table3_lines(tb[f"table3_mean_{gname}"], label, False)
    for gname, _g, label in reversed(GROUPS):
        L += _table4_lines(tb[f"table4_{gname}"], label, last, paper=gname == "obstacles")
    orders = [_ordering_lines(tb[f"ordering_{g}"], budgets, tb["planners"], label) for g, _n, label in GROUPS]
    if any(orders):
        L += ["## Ordering per scenario: CE-RRT < CA-RRT < B-RRT (and CE-RRT < CEPP without obstacles)", "",
              "Per deadline and scenario: each planner's mean best value (trials with a success / all trials), "
              "and whether the claim holds. Each metric takes its own best run: J / T the run with the lowest "
              "J / T (as Tables I–II), J the run with the lowest J. Margins: (higher − lower) / higher for each "
              "step of the claim, and that difference in standard errors of the difference of the two means "
              f"(se; shown when both cover at least {MIN_TRIALS_FOR_SE} trials). n/a: a planner has no success "
              "there.", ""]
        for lines in orders:
            L += lines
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
              f"J / T, {LOOPS} loops added | loop limit | J / T floor | length (m) | gap % | wall s |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
        for s, v in sorted(sc.items()):
            lo = tb["loiter"].get(s, {})
            L.append(f"| {s} | {_f(v['lower_bound'], 3)} | {v['lower_bound_rule']} | {_f(v['ref_cost'], 3)} | "
                     f"{_f(v['ref_mean_cost'])} | {_f(lo.get('mean_cost_loops'))} | {_f(lo.get('mean_cost_limit'))} "
                     f"| {_f(tb['jt_floor'].get(s))} | {_f(v['ref_length'], 1)} | {_f(v['ref_gap_percent'], 2)} | "
                     f"{_f((v['ref_wall_s'] or 0) + (v['bound_wall_s'] or 0), 1)} |")
        loop_s = next((lo["loop_s"] for lo in tb["loiter"].values()), None)
        L += ["", "Lower bound: fast marching on the eikonal equation (no turning limit), a bound on every "
              "planner's J. Gap: lattice J over the bound. Loops added: the lattice plan with "
              f"{LOOPS} closed circles" + (f" of {loop_s:.1f} s" if loop_s else "") + " inserted where a circle "
              "costs least on its route (still feasible, still ending in the goal disk); loop limit: its J / T "
              "with ever more loops. J / T floor: alpha + min C_map over the free space, below every feasible "
              "trajectory's J / T. Each loop raises J; where a loop's mean cost is below the plan's J / T, it lowers "
              "J / T.", ""]
    if figures:
        L += ["## Figures", ""] + [f"![{f}]({f})" for f in figures]
    return "\n".join(L) + "\n"


# ------------------------------------------------------------------------------------------- figures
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
        ax.errorbar(deadlines, m, yerr=np.nan_to_num(s), marker="o", ms=4, capsize=3, color=COLORS.get(p),
                    label=_name(p))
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

    names = sorted({s for s, v in tb["scenarios"].items() if v["has_obstacles"] == group}
                   | {t["scenario"] for t in tb["trials"] if t["has_obstacles"] == group})
    scs = {s: _scenario_obj(cache, s, tb["scenarios"]) for s in names}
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
                ax.plot(st[:, 0], st[:, 1], color=COLORS.get(p), lw=1.2, label=_name(p))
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
    rows = [t for t in rows if _scenario_obj(cache, t["scenario"], tb["scenarios"]) is not None][:4]
    if not rows:
        return False
    fig, axes = plt.subplots(1, len(rows), figsize=(3.3 * len(rows), 3.5), squeeze=False)
    for ax, t in zip(axes.ravel(), rows, strict=True):
        sc = _scenario_obj(cache, t["scenario"], tb["scenarios"])
        _draw_map(ax, sc)
        st = _states(sc, t["failure_controls"])
        if st is not None:
            ax.plot(st[:, 0], st[:, 1], color="lime", lw=1.6)
            ax.plot(st[-1, 0], st[-1, 1], "wx", ms=7, mew=2)
        ax.set_title(f"{t['scenario']}: run {t['failure_index']} (trial {t['trial']})", fontsize=8)
    fig.suptitle(f"{_name(planner)} failures (did not reach the goal)", fontsize=10)
    fig.tight_layout()
    _save_png(fig, path, dpi=90)
    plt.close(fig)
    return True


FIGURES = ("fig1_maps_free.png", "fig2_cost_vs_deadline_free.png", "fig3_maps_obstacles.png",
           "fig4_cepp_failures.png", "fig5_cost_vs_deadline_obstacles.png")


def bench_report(results_dir: str | Path, figures: bool = True) -> dict[str, Any]:
    """Write ``report.md`` and the PNG figures into ``results_dir``; return the paths and the tables."""
    d = Path(results_dir)
    tb = load_tables(d)
    made: list[str] = []
    if figures:
        import matplotlib

        matplotlib.use("Agg")
        cache: dict[str, Any] = {}
        jobs = [lambda p: _fig_maps(tb, 0, p, "Fig. 1: best trajectories, no obstacles", cache),
                lambda p: _fig_cost_vs_deadline(tb, "free", p, "Fig. 2: scenarios without obstacles"),
                lambda p: _fig_maps(tb, 1, p, "Fig. 3: best trajectories, with obstacles", cache),
                lambda p: _fig_failures(tb, p, cache),
                lambda p: _fig_cost_vs_deadline(tb, "obstacles", p, "Fig. 5: scenarios with obstacles")]
        for name, job in zip(FIGURES, jobs, strict=True):
            if job(d / name):
                made.append(name)
    md = d / "report.md"
    md.write_text(_markdown(tb, made))
    return {"report": str(md), "figures": [str(d / f) for f in made], "tables": tb}
