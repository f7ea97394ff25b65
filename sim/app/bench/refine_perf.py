"""Refinement benchmark: J and J / lower bound per planner, scenario and deadline, all scored by
our own evaluator, and how often restarts find the best route.

How a planner is run follows its declared ``budget_use`` (:data:`planner.planners.base.BUDGET_USES`):
"stops" -- one trial per (planner, scenario, seed) run to the longest budget, the best J at a shorter
budget t being the best over the runs that ended by t (``ProtocolResult.best_at``: run k of a trial is the
same whatever the deadline); "schedules" (the refined planners) -- one trial per budget; "anytime" (the OMPL
peers) -- one run with ``Budget(t)`` per budget, rescored by our evaluator. The campaign benchmark over
every scenario, many seeds and workers is :mod:`sim.app.bench.anytime`.

Run: ``python -m sim.app.bench.refine_perf --budgets 2 5 10 --json out.json`` (see ``--help``). Measured,
never asserted.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import Any

import numpy as np

from planner.bounds import lower_bound_estimate
from planner.model.routes import route_signature
from planner.model.scenario import load_scenario, scenario_sets
from planner.planners import Budget, make_planner, planner_names
from planner.planners.base import budget_use
from planner.protocol import run_generator, run_until

__all__ = ["PLANNERS", "refinement_benchmark", "route_statistics"]

PLANNERS = ("ce-rrt", "ce-rrt-refined", "lattice-astar", "lattice-astar-refined", "ompl-bitstar", "ompl-rrtstar")


def _default_scenarios() -> list[str]:
    sets = scenario_sets()
    return sets.get("smooth", []) + sets.get("paper", [])


def refinement_benchmark(
    budgets: tuple[float, ...] = (2, 5, 20),
    scenarios: list[str] | None = None,
    planners: tuple[str, ...] = PLANNERS,
    seeds: tuple[int, ...] = (0,),
    progress=None,
) -> list[dict[str, Any]]:
    """One row per (scenario, planner, seed, budget): best J (cost x s) by the budget (s), J / lower bound,
    runs and successes by then. Planners not registered are skipped; the lower bound
    (``lower_bound_estimate(...).chosen``) is computed once per scenario. ``progress``: called with each row.
    """
    names = set(planner_names())
    planners = tuple(p for p in planners if p in names)
    rows: list[dict[str, Any]] = []
    for name in scenarios if scenarios is not None else _default_scenarios():
        sc = load_scenario(name).prepare()  # the map and distance caches, outside every budget
        t0 = time.perf_counter()
        bound = float(lower_bound_estimate(sc, check=False)[0].chosen)
        bound_s = time.perf_counter() - t0
        for planner in planners:
            use = budget_use(make_planner(planner))
            if use == "anytime":
                for seed in seeds:
                    for b in budgets:
                        rows.append(_anytime_row(sc, planner, int(seed), float(b), bound, bound_s))
                        if progress is not None:
                            progress(rows[-1])
                continue
            for seed in seeds:
                trials: dict[float, Any] = {}
                error = None
                try:
                    if use == "schedules":
                        for b in budgets:
                            trials[b] = run_until(make_planner(planner), sc, int(seed), deadline_s=float(b))
                    else:
                        res = run_until(make_planner(planner), sc, int(seed), deadline_s=float(max(budgets)))
                        trials = {b: res for b in budgets}
                except Exception as exc:  # a peer planner failing must not stop the table
                    trials, error = {}, f"{type(exc).__name__}: {exc}"
                for b in budgets:
                    res = trials.get(b)
                    row: dict[str, Any] = {
                        "scenario": name,
                        "planner": planner,
                        "seed": int(seed),
                        "budget_s": float(b),
                        "lower_bound": bound,
                        "lower_bound_time_s": bound_s,
                    }
                    if res is None:
                        row.update(cost=None, ratio=None, runs=0, successes=0, error=error)
                    else:
                        cost = res.best_at(float(b))
                        done = [r for r in res.runs if r.end_s <= b]
                        row.update(
                            cost=None if math.isnan(cost) else cost,
                            ratio=None if math.isnan(cost) else cost / bound,
                            runs=len(done),
                            successes=sum(r.success for r in done),
                        )
                    rows.append(row)
                    if progress is not None:
                        progress(row)
    return rows


def _anytime_row(sc, planner: str, seed: int, budget: float, bound: float, bound_s: float) -> dict[str, Any]:
    """An anytime peer (it plans until its budget): one run with Budget(budget), rescored by our evaluator;
    its wall time is reported (it may overrun the budget slightly)."""
    row: dict[str, Any] = {
        "scenario": sc.name,
        "planner": planner,
        "seed": seed,
        "budget_s": budget,
        "lower_bound": bound,
        "lower_bound_time_s": bound_s,
    }
    try:
        t0 = time.perf_counter()
        r = make_planner(planner).plan(sc, run_generator(seed, 0), Budget(budget))
        wall = time.perf_counter() - t0
        m = sc.objective.plan_metrics(np.array(sc.start), r.controls) if len(r.controls) else None
        ok = bool(m is not None and m.feasible and m.reached_goal)
        cost = float(m.cost) if ok else None
        row.update(
            cost=cost,
            ratio=None if cost is None else cost / bound,
            runs=1,
            successes=int(ok),
            wall_time_s=wall,
            returned_plan=bool(len(r.controls)),
            note=r.stats.get("error")
            or ("infeasible after conversion" if r.stats.get("infeasible_after_conversion") else None),
        )
    except Exception as exc:  # a peer failing must not stop the table
        row.update(cost=None, ratio=None, runs=0, successes=0, error=f"{type(exc).__name__}: {exc}")
    return row


def route_statistics(
    scenario_name: str,
    planner: str = "ce-rrt-refined",
    n_runs: int = 12,
    trial_seed: int = 0,
    budget_s: float | None = None,
) -> dict[str, Any]:
    """Run ``n_runs`` independent runs (the protocol's run generators), each with ``budget_s`` (s; None: no
    budget, as the planner's own stopping rule decides) and count distinct routes, how often the best
    run's route is found, and the costs per route. Any registered planner."""
    sc = load_scenario(scenario_name)
    pl = make_planner(planner)
    runs = []
    for k in range(n_runs):
        r = pl.plan(sc, run_generator(trial_seed, k), Budget(budget_s))
        if r.success:
            runs.append((route_signature(sc, r.states), float(r.cost), float(r.stats.get("wall_time_s", 0))))
    if not runs:
        return {"scenario": scenario_name, "planner": planner, "budget_s": budget_s, "runs": n_runs, "successes": 0}
    best_sig = min(runs, key=lambda t: t[1])[0]
    routes: dict[str, dict[str, Any]] = {}
    for sig, cost, _ in runs:
        d = routes.setdefault(str(sig), {"count": 0, "best_cost": math.inf})
        d["count"] += 1
        d["best_cost"] = min(d["best_cost"], cost)
    return {
        "scenario": scenario_name,
        "planner": planner,
        "budget_s": budget_s,
        "runs": n_runs,
        "successes": len(runs),
        "distinct_routes": len(routes),
        "best_route": str(best_sig),
        "best_route_hits": sum(s == best_sig for s, _, _ in runs),
        "mean_run_time_s": float(np.mean([t for _, _, t in runs])),
        "routes": routes,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budgets", type=float, nargs="+", default=[2, 5, 20])
    ap.add_argument("--scenarios", nargs="+", default=None)
    ap.add_argument("--planners", nargs="+", default=list(PLANNERS))
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--json", default=None, help="write the rows to this file")
    ap.add_argument("--routes", type=int, default=0, help="also run route statistics with this many runs")
    ap.add_argument("--route-planners", nargs="+", default=["ce-rrt-refined"], help="planners of --routes")
    ap.add_argument("--route-budget", type=float, default=None, help="budget (s) of each --routes run")
    args = ap.parse_args(argv)

    def show(row: dict[str, Any]) -> None:
        ratio = "   -   " if row["ratio"] is None else f"{row['ratio']:.4f}"
        cost = "   -   " if row["cost"] is None else f"{row['cost']:.3f}"
        print(
            f"{row['scenario']:18s} {row['planner']:22s} {row['budget_s']:5.1f}s J={cost} "
            f"ratio={ratio} runs={row['runs']} succ={row['successes']}"
            + (f" ERROR {row['error']}" if row.get("error") else "")
            + (f" ({row['note']})" if row.get("note") else ""),
            flush=True,
        )

    rows = refinement_benchmark(
        tuple(args.budgets), args.scenarios, tuple(args.planners), tuple(args.seeds), progress=show
    )
    out: dict[str, Any] = {"rows": rows}
    if args.routes:
        out["routes"] = [
            route_statistics(s, planner, n_runs=args.routes, budget_s=args.route_budget)
            for s in (args.scenarios or ["paper-2-obstacles"])
            if load_scenario(s).has_obstacles
            for planner in args.route_planners
        ]
        print(json.dumps(out["routes"], indent=1), flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
