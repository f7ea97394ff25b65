"""Every number of the report, computed from a sweep's results file (:func:`load_tables`), as plain dicts.

A *trial* is one (scenario, planner, seed) run of the deadline protocol, a *run* one planner call inside
it; the *best* of a trial at deadline t is its successful run with the lowest J / T that ended by t.

- Tables I / II: average best J / T (and, as Ib / IIb, the J of those runs) per planner and deadline
  without / with obstacles, mean +- 1 std over the trials with a success by that deadline, with the number
  of trials covered (``n / N``). The covered set changes with the deadline; the *paired* variant averages,
  at every deadline, the trials with a success by every deadline, whose curves can only fall.
- Table III, the paper's way: per scenario the best trajectory over all trials at the longest deadline,
  then the average over scenarios of its J / T, J, length (m and control steps of t_s) and of its ratios to
  the reference and the lower bound. Table III-mean averages every trial instead.
- Table IV: per planner and scenario at the longest deadline, summed over trials: finished runs, successes
  among them, runs cut off by the deadline (the last run of every trial is), and the success rate over
  finished runs; with and without obstacles.
- Ordering: per deadline and scenario, every planner's mean best J / T and mean lowest J (each metric its
  own best run), and whether the paper's claims (:data:`ORDER_CLAIMS`) hold, with each margin as a
  fraction of the larger mean and in standard errors of the difference (:func:`margin`).
- MuJoCo: J_sim / J_plan, tracking errors, goal and collisions of every trial's best plan; per scenario the
  reference, the J / T floor and the loitering check (:mod:`.floor`).
"""

from __future__ import annotations

import json
import math
import sqlite3
from pathlib import Path
from typing import Any

import numpy as np

from planner.model.scenario import ScenarioError, load_scenario, parse_scenario
from sim.app.bench.report.floor import jt_floor, loiter_check
from sim.app.bench.sweep import RESULTS_NAME

__all__ = ["GROUPS", "MIN_TRIALS_FOR_SE", "ORDER_CLAIMS", "finite", "load_tables", "margin", "stored_scenario"]


# The paper's ordering claims, as (lower, higher) pairs: CE-RRT < CA-RRT < B-RRT, and CE-RRT < CEPP without
# obstacles (the paper leaves CEPP out of its obstacle tables: it rarely reached the goal there).
ORDER_CLAIMS = {
    "free": [[("ce-rrt", "ca-rrt"), ("ca-rrt", "b-rrt")], [("ce-rrt", "cepp")]],
    "obstacles": [[("ce-rrt", "ca-rrt"), ("ca-rrt", "b-rrt")]],
}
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
    return {
        "mean": float(a.mean()) if len(a) else float("nan"),
        "std": float(a.std(ddof=1)) if len(a) > 1 else float("nan"),
        "n": int(len(a)),
    }


def finite(x: Any) -> bool:
    return x is not None and math.isfinite(x)


def _mean(vals: list[float]) -> float:
    return float(np.mean(vals)) if vals else float("nan")


def stored_scenario(cache: dict[str, Any], name: str, scen: dict[str, dict]) -> Any:
    """The scenario of a sweep: the built-in of that name, else the TOML the sweep stored; None if neither."""
    if name in cache:
        return cache[name]
    import tomllib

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
    if not (finite(duration_s) and finite(ts)) or ts <= 0:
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


def _table3(
    res: list[dict],
    scen: dict[str, dict],
    planners: list[str],
    last: str | None,
    group: int,
    ts: dict[str, float],
    paper_way: bool,
) -> dict[str, dict[str, float]]:
    """Table III at the last budget. paper_way: per scenario the best trial, then the mean over scenarios;
    otherwise (Table III-mean) the mean over every trial with a success, ratios per scenario then averaged."""
    names = sorted(
        {r["scenario"] for r in res if r["has_obstacles"] == group}
        | {s for s, v in scen.items() if v["has_obstacles"] == group}
    )
    out: dict[str, dict[str, float]] = {}
    for p in planners:
        ok = [
            r
            for r in res
            if r["planner"] == p and r["budget"] == last and r["has_obstacles"] == group and r["best_cost"] is not None
        ]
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
        row = {
            "n": len(pool),
            "scenarios": len(chosen),
            "of": len(names),
            "mean_cost": _mean([r["best_mean_cost"] for r in pool]),
            "cost": _mean([r["best_cost"] for r in pool]),
            "length": _mean([r["best_length"] for r in pool]),
            "steps": _mean([_steps(_duration(r), ts.get(r["scenario"])) for r in pool]),
            "JT_over_ref": _ratio(chosen, scen, "best_mean_cost", "ref_mean_cost"),
            "J_over_ref": _ratio(chosen, scen, "best_cost", "ref_cost"),
            "J_over_bound": _ratio(chosen, scen, "best_cost", "lower_bound"),
        }
        if paper_way:
            row["per_scenario"] = {
                s: {
                    "trial": rs[0]["trial"],
                    "mean_cost": rs[0]["best_mean_cost"],
                    "cost": rs[0]["best_cost"],
                    "length": rs[0]["best_length"],
                }
                for s, rs in sorted(chosen.items())
            }
        out[p] = row
    refs = [scen[s] for s in names if s in scen and scen[s]["ref_success"]]
    if refs:
        out["lattice-astar"] = {
            "n": len(refs),
            "scenarios": len(refs),
            "of": len(names),
            "mean_cost": _mean([r["ref_mean_cost"] for r in refs]),
            "cost": _mean([r["ref_cost"] for r in refs]),
            "length": _mean([r["ref_length"] for r in refs]),
            "steps": _mean([_steps(r["ref_duration"], ts.get(r["scenario"])) for r in refs]),
            "JT_over_ref": 1.0,
            "J_over_ref": 1.0,
            "J_over_bound": _mean([r["ref_cost"] / r["lower_bound"] for r in refs if r["lower_bound"]]),
        }
    bounds = [scen[s]["lower_bound"] for s in names if s in scen and scen[s]["lower_bound"]]
    if bounds:
        out["lower bound"] = {
            "n": len(bounds),
            "scenarios": len(bounds),
            "of": len(names),
            "cost": _mean(bounds),
            "J_over_bound": 1.0,
        }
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
            out[p][s] = {
                "trials": len(rs),
                "started": started,
                "finished": fin,
                "successes": succ,
                "cut_off": cut,
                "success_rate": succ / fin if fin else float("nan"),
            }
    return out


MIN_TRIALS_FOR_SE = 3  # below this a sample std is too rough to quote a margin in standard errors


def margin(lo: dict, hi: dict) -> dict[str, float]:
    """hi - lo as a fraction of hi, and in standard errors of the difference of the two means (NaN unless
    both means cover at least MIN_TRIALS_FOR_SE trials)."""
    diff = hi["mean"] - lo["mean"]
    enough = min(lo["n"], hi["n"]) >= MIN_TRIALS_FOR_SE
    se = math.sqrt(lo["std"] ** 2 / lo["n"] + hi["std"] ** 2 / hi["n"]) if enough else math.nan
    return {
        "diff": diff,
        "rel": diff / hi["mean"] if hi["mean"] else math.nan,
        "z": diff / se if se and math.isfinite(se) and se > 0 else math.nan,
        "holds": bool(diff > 0),
    }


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
                    margins = [margin(stats[lo], stats[hi]) for lo, hi in claim]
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
    budgets = [
        r[0] for r in conn.execute("SELECT budget, min(deadline_s) AS d FROM results GROUP BY budget ORDER BY d")
    ]
    res = [dict(r) for r in conn.execute("SELECT * FROM results ORDER BY scenario, planner, trial")]
    trials = [dict(r) for r in conn.execute("SELECT * FROM trials ORDER BY scenario, planner, trial")]
    scen = {r["scenario"]: dict(r) for r in conn.execute("SELECT * FROM scenarios")}
    runs: dict[tuple, list[tuple]] = {}
    for r in conn.execute("SELECT scenario, planner, trial, end_s, success, unfinished, cost FROM runs"):
        runs.setdefault(tuple(r[:3]), []).append(tuple(r[3:]))
    conn.close()
    for r in res:  # each trial's lowest J by the deadline (the best run by J, not the best by J / T)
        d = r["deadline_s"]
        js = [
            j
            for end, ok, unf, j in runs.get((r["scenario"], r["planner"], r["trial"]), [])
            if ok and not unf and (d is None or end <= d)
        ]
        r["min_cost"] = min(js) if js else None
    last = budgets[-1] if budgets else None
    cache: dict[str, Any] = {}
    names = sorted({r["scenario"] for r in res} | set(scen))
    ts: dict[str, float] = {}
    for s in names:
        sc = stored_scenario(cache, s, scen)
        if sc is not None:
            ts[s] = sc.car.ts
    out: dict[str, Any] = {
        "meta": meta,
        "config": config,
        "planners": planners,
        "budgets": budgets,
        "scenarios": scen,
        "trials": trials,
        "results": res,
        "ts": ts,
    }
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
            sc = stored_scenario(cache, s, scen)
            if sc is None:
                continue
            out["jt_floor"][s] = jt_floor(sc)
            ref = scen.get(s)
            if ref and ref["ref_success"] and ref["ref_controls"]:
                lo = loiter_check(sc, np.array(json.loads(ref["ref_controls"]), float))
                group = "obstacles" if ref["has_obstacles"] else "free"
                bests = [
                    v["per_scenario"][s]["mean_cost"]
                    for v in out[f"table3_{group}"].values()
                    if s in v.get("per_scenario", {})
                ]
                # does the looping reference beat every planner's best trajectory (Table III's) in J / T?
                lo["beats_planners"] = (
                    bool(bests) and finite(lo["mean_cost_loops"]) and lo["mean_cost_loops"] < min(bests)
                )
                out["loiter"][s] = lo
    mj: dict[str, dict[str, float]] = {}
    for p in planners:
        rows = [t for t in trials if t["planner"] == p and t["J_sim"] is not None and t["J_plan"]]
        if rows:
            mj[p] = {
                "n": len(rows),
                "J_sim_over_J_plan": _mean([t["J_sim"] / t["J_plan"] for t in rows]),
                "rms_error_m": _mean([t["sim_rms_error_m"] for t in rows]),
                "max_error_m": float(np.max([t["sim_max_error_m"] for t in rows])),
                "reached_goal": _mean([t["sim_reached_goal"] for t in rows]),
                "collisions": int(sum(t["sim_collided"] for t in rows)),
            }
    refs = [v for v in scen.values() if v["ref_J_sim"] is not None]
    if refs:
        mj["lattice-astar"] = {
            "n": len(refs),
            "J_sim_over_J_plan": _mean([v["ref_J_sim"] / v["ref_cost"] for v in refs]),
            "rms_error_m": _mean([v["ref_sim_rms_error_m"] for v in refs]),
            "max_error_m": float("nan"),
            "reached_goal": _mean([v["ref_sim_reached_goal"] for v in refs]),
            "collisions": 0,
        }
    out["mujoco"] = mj
    return out
