"""Planner figures for `costaware bench perf`: CE-RRT run time and throughput, and mean costs per planner
under the deadline protocol. Measured, never asserted.

Deadline costs come from one trial per (planner, scenario, seed) run to the longest deadline: run k of a
trial is the same whatever the deadline (planner.protocol), so the best cost at a shorter deadline t is
the best over the runs that ended by t (``ProtocolResult.best_at``), which is what a separate trial with
deadline t would return, up to timing noise at the boundary.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from planner.planners import make_planner
from planner.protocol import run_until
from planner.scenario import load_scenario, scenario_sets

__all__ = ["cerrt_timing", "deadline_costs", "planner_perf"]

PLANNERS = ("b-rrt", "ca-rrt", "cepp", "ce-rrt")


def cerrt_timing(scenarios: list[str], seeds: list[int]) -> list[dict[str, Any]]:
    """Wall time (s) of single CE-RRT runs (to the goal, 500-extension cap): median over seeds."""
    rows = []
    for name in scenarios:
        sc = load_scenario(name)
        sc.objective.evaluate(np.array(sc.start), np.zeros((1, 2)))  # warm the distance-grid cache
        times, exts, succ = [], [], 0
        for seed in seeds:
            t0 = time.perf_counter()
            r = make_planner("ce-rrt").plan(sc, np.random.default_rng(seed))
            times.append(time.perf_counter() - t0)
            exts.append(r.stats["extensions"])
            succ += bool(r.success)
        rows.append({"scenario": name, "seeds": len(seeds), "median_s": float(np.median(times)),
                     "max_s": float(np.max(times)), "median_extensions": float(np.median(exts)),
                     "extensions_per_s": float(np.sum(exts) / np.sum(times)), "successes": succ})
    return rows


def deadline_costs(scenarios: list[str], deadlines: list[float], seeds: list[int],
                   planners: tuple[str, ...] = PLANNERS) -> list[dict[str, Any]]:
    """Mean (over seeds) J and J/T of the best run (lowest J) per planner and scenario at each deadline (s),
    with run counts."""
    rows = []
    horizon = max(deadlines)
    for name in scenarios:
        sc = load_scenario(name)
        for planner in planners:
            trials = [run_until(planner, sc, seed, deadline_s=horizon) for seed in seeds]
            for d in deadlines:
                best = []
                for tr in trials:
                    done = [r for r in tr.runs if r.success and r.end_s <= d]
                    if done:
                        i = min(range(len(done)), key=lambda j: done[j].cost)  # the protocol's key: J
                        best.append((done[i].mean_cost, done[i].cost))
                runs = [sum(r.start_s < d for r in tr.runs) for tr in trials]
                succ = [sum(r.success and r.end_s <= d for r in tr.runs) for tr in trials]
                rows.append({"scenario": name, "planner": planner, "deadline_s": d,
                             "trials": len(seeds), "trials_with_success": len(best),
                             "mean_J_over_T": float(np.mean([b[0] for b in best])) if best else None,
                             "mean_J": float(np.mean([b[1] for b in best])) if best else None,
                             "runs": int(np.sum(runs)), "successes": int(np.sum(succ))})
    return rows


def planner_perf(quick: bool) -> dict[str, Any]:
    """quick: CE-RRT timing on paper-2 and paper-2-obstacles (3 seeds) and costs at 2 s on those two
    (1 seed). Full: timing on all ten paper scenarios (5 seeds), costs at 2 s and 10 s on all ten (2 seeds)."""
    paper = scenario_sets().get("paper", [])
    if quick:
        scen = [s for s in ("paper-2", "paper-2-obstacles") if s in paper]
        return {"cerrt_timing": cerrt_timing(scen, [0, 1, 2]),
                "deadline_costs": deadline_costs(scen, [2.0], [0])}
    return {"cerrt_timing": cerrt_timing(paper, [0, 1, 2, 3, 4]),
            "deadline_costs": deadline_costs(paper, [2.0, 10.0], [0, 1])}
