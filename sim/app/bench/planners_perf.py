"""Planner figures for `costaware bench perf`: single-run wall times of the paper's planners per scenario
(B-RRT, CA-RRT, CEPP and CE-RRT side by side), and mean costs per planner under the deadline protocol.
Measured, never asserted.

Single runs are what the deadline protocol repeats, so a planner's runs per deadline (and, with it, its
best cost at a short deadline) follow from its median run time. Every figure is taken after a warm-up
run on the same scenario (compiled kernel loaded, distance and cost caches built).

Deadline costs come from one trial per (planner, scenario, seed) run to the longest deadline: run k of a
trial is the same whatever the deadline (planner.protocol), so the best cost at a shorter deadline t is
the best over the runs that ended by t (``ProtocolResult.best_at``), which is what a separate trial with
deadline t would return, up to timing noise at the boundary. The paper's full ordering (20 trials,
deadlines 2, 5, 10 s) is ``costaware bench paper``; these are the quick version of it.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from planner.model.scenario import load_scenario, scenario_sets
from planner.planners import make_planner
from planner.protocol import run_until

__all__ = ["deadline_costs", "planner_perf", "planner_timing"]

PLANNERS = ("b-rrt", "ca-rrt", "cepp", "ce-rrt")


def planner_timing(planners: tuple[str, ...], scenarios: list[str], seeds: list[int]) -> list[dict[str, Any]]:
    """Wall time (s) of single runs (each planner to the goal or its own cap: 500 extensions for the RRTs,
    100 iterations for CEPP), median and max over seeds, with extensions, rollouts and successes. The
    median CPU time (s) beside it is what a quiet machine's wall time would be: on a loaded machine the
    wall time also counts the time the process waited for a core."""
    rows = []
    for name in scenarios:
        sc = load_scenario(name)
        for planner in planners:
            make_planner(planner).plan(sc, np.random.default_rng(10_000))  # warm-up: kernel, caches
            times, cpu, exts, rolls, succ = [], [], [], [], 0
            for seed in seeds:
                t0, c0 = time.perf_counter(), time.process_time()
                r = make_planner(planner).plan(sc, np.random.default_rng(seed))
                times.append(time.perf_counter() - t0)
                cpu.append(time.process_time() - c0)
                exts.append(r.stats.get("extensions", 0))
                rolls.append(r.stats.get("rollouts", 0))
                succ += bool(r.success)
            rows.append(
                {
                    "scenario": name,
                    "planner": planner,
                    "seeds": len(seeds),
                    "median_s": float(np.median(times)),
                    "max_s": float(np.max(times)),
                    "median_cpu_s": float(np.median(cpu)),
                    "median_extensions": float(np.median(exts)),
                    "rollouts_per_s": float(np.sum(rolls) / np.sum(times)),
                    "successes": succ,
                }
            )
    return rows


def deadline_costs(
    scenarios: list[str], deadlines: list[float], seeds: list[int], planners: tuple[str, ...] = PLANNERS
) -> list[dict[str, Any]]:
    """Mean (over seeds) J and J/T of the best run (lowest J) per planner and scenario at each deadline (s),
    with run counts."""
    rows = []
    horizon = max(deadlines)
    for name in scenarios:
        sc = load_scenario(name)
        for planner in planners:
            make_planner(planner).plan(sc, np.random.default_rng(10_000))  # warm-up outside the deadline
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
                rows.append(
                    {
                        "scenario": name,
                        "planner": planner,
                        "deadline_s": d,
                        "trials": len(seeds),
                        "trials_with_success": len(best),
                        "mean_J_over_T": float(np.mean([b[0] for b in best])) if best else None,
                        "mean_J": float(np.mean([b[1] for b in best])) if best else None,
                        "runs": int(np.sum(runs)),
                        "successes": int(np.sum(succ)),
                    }
                )
    return rows


def planner_perf(quick: bool) -> dict[str, Any]:
    """quick: single-run times on paper-2 and paper-2-obstacles (3 seeds) and costs at 2 s on those two
    (1 seed). Full: single-run times on all ten paper scenarios (5 seeds), costs at 2 s and 5 s on all ten
    (1 seed; about 200 s)."""
    paper = scenario_sets().get("paper", [])
    if quick:
        scen = [s for s in ("paper-2", "paper-2-obstacles") if s in paper]
        return {
            "single_runs": planner_timing(PLANNERS, scen, [0, 1, 2]),
            "deadline_costs": deadline_costs(scen, [2.0], [0]),
        }
    return {
        "single_runs": planner_timing(PLANNERS, paper, [0, 1, 2, 3, 4]),
        "deadline_costs": deadline_costs(paper, [2.0, 5.0], [0]),
    }
