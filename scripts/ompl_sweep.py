"""Sweep OMPL peer settings on a few scenarios: J / lower bound at the reported budgets, callbacks/s and
conversion losses per run (docs/design/ompl-peers.md records the results and the commands).

One run per (planner, setting, scenario, seed) at the longest budget; an anytime peer's J at a shorter
budget is read from its best-so-far curve (``stats["anytime"]``), a "schedules" planner (the refined
peers) runs once per budget. One process, one run at a time (the machine is shared: run it under nice).

    python scripts/ompl_sweep.py --out sweep.jsonl \\
        --configs 'ompl-rrtstar:range_m=0,5' 'ompl-bitstar:batch_samples=50,100,200'
"""

from __future__ import annotations

import argparse
import itertools
import json
import statistics
import sys

import numpy as np

from planner.bounds import lower_bound_estimate
from planner.model.scenario import load_scenario
from planner.planners import Budget, make_planner
from planner.planners.base import budget_use

SCENARIOS = ("smooth-1", "paper-3-obstacles", "hard-forest-40")


def configs(specs: list[str]) -> list[tuple[str, dict]]:
    """'planner:key=v1,v2' (one run per value), 'planner:k1=v1&k2=v2' (one run with both) or 'planner'
    (defaults) -> [(planner, {key: value}), ...]; values are JSON."""
    out = []
    for spec in specs:
        name, _, rest = spec.partition(":")
        if not rest:
            out.append((name, {}))
            continue
        if "&" in rest:
            out.append((name, {k: json.loads(v) for k, _, v in (kv.partition("=") for kv in rest.split("&"))}))
            continue
        key, _, values = rest.partition("=")
        for v in values.split(","):
            out.append((name, {key: json.loads(v)}))
    return out


def at_budget(curve: list, budget: float) -> float | None:
    """The best J of an anytime curve ([t_s, J] pairs) found within ``budget`` s."""
    js = [j for t, j in curve if t <= budget]
    return min(js) if js else None


def run(name: str, params: dict, sc, seed: int, budgets: list[float]) -> list[dict]:
    planner = make_planner(name, **params)
    planner.warm_up(sc)
    runs = [max(budgets)] if budget_use(planner) == "anytime" else budgets
    rows = []
    for b in runs:
        r = planner.plan(sc, np.random.default_rng(seed), Budget(b))
        st = r.stats
        for rb in budgets if len(runs) == 1 else [b]:
            j = at_budget(st.get("anytime", []), rb) if len(runs) == 1 else (r.cost if r.success else None)
            rows.append(
                {
                    "planner": name,
                    "params": params,
                    "seed": seed,
                    "budget_s": rb,
                    "cost": j,
                    "error": st.get("error"),
                    "rates": st.get("callback_rates"),
                    "callbacks": st.get("callbacks"),
                    "callback_s": st.get("callback_s"),
                    "setup_s": st.get("setup_s"),
                    "solve_s": st.get("solve_s"),
                    "conversion": st.get("conversion"),
                    "unrefined_cost": st.get("unrefined_cost"),
                    "unsimplified_cost": st.get("unsimplified_cost"),
                    "simplify_s": st.get("simplify_s"),
                }
            )
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", nargs="+", required=True, help="planner[:param=v1,v2,...] ...")
    ap.add_argument("--scenarios", nargs="+", default=list(SCENARIOS))
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--budgets", type=float, nargs="+", default=[2.0, 10.0])
    ap.add_argument("--out", required=True, help="JSON lines, appended")
    args = ap.parse_args(argv)
    bounds = {s: float(lower_bound_estimate(load_scenario(s), check=False)[0].chosen) for s in args.scenarios}
    with open(args.out, "a") as f:
        for (name, params), s, seed in itertools.product(configs(args.configs), args.scenarios, range(args.seeds)):
            sc = load_scenario(s)
            for row in run(name, params, sc, seed, args.budgets):
                row.update(scenario=s, lower_bound=bounds[s])
                row["ratio"] = row["cost"] / bounds[s] if row["cost"] is not None else None
                f.write(json.dumps(row) + "\n")
                f.flush()
                print(name, params, s, seed, row["budget_s"], row["ratio"], row["error"], file=sys.stderr)
    return 0


def table(path: str) -> str:
    """Markdown: per (planner, params) and budget, the median J / lower bound per scenario and successes."""
    rows = [json.loads(line) for line in open(path)]
    keys = list(dict.fromkeys((r["planner"], json.dumps(r["params"])) for r in rows))
    scen = list(dict.fromkeys(r["scenario"] for r in rows))
    budgets = sorted({r["budget_s"] for r in rows})
    out = ["| planner | setting | budget | " + " | ".join(scen) + " |", "|---|---|---|" + "---|" * len(scen)]
    for (name, params), b in itertools.product(keys, budgets):
        cols = []
        for s in scen:
            rs = [
                r
                for r in rows
                if r["planner"] == name and json.dumps(r["params"]) == params and r["scenario"] == s
                if r["budget_s"] == b
            ]
            ok = [r["ratio"] for r in rs if r["ratio"] is not None]
            cols.append(f"{statistics.median(ok):.3f} ({len(ok)}/{len(rs)})" if ok else f"- (0/{len(rs)})")
        out.append(f"| {name} | {params} | {b:g} s | " + " | ".join(cols) + " |")
    return "\n".join(out)


if __name__ == "__main__":
    if sys.argv[1:2] == ["table"]:
        print(table(sys.argv[2]))
        sys.exit(0)
    sys.exit(main())
