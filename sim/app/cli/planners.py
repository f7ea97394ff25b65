"""``costaware planners`` lists the registered planners (built-in and plug-in) and ``costaware check-planner``
puts one through the planner contract (:mod:`planner.planners.contract`), one line per check."""

from __future__ import annotations

import argparse
import json

from sim.app.cli.args import assignments, nonblank
from sim.app.cli.errors import UsageError

__all__ = ["cmd_check_planner", "cmd_planners", "register"]


def register(sub: argparse._SubParsersAction) -> None:
    a = sub.add_parser("planners", help="list the planners: built-in and plug-in, budget use, availability")
    a.add_argument("--json", action="store_true", help="print the list as JSON")
    a.set_defaults(func=cmd_planners)
    a = sub.add_parser("check-planner", help="check a planner (built-in or plug-in) against the planner contract")
    a.add_argument("name", type=nonblank, help="the planner's registered name")
    a.add_argument("--param", action="append", metavar="KEY=VALUE", help="planner parameter override")
    a.add_argument("--no-worker", action="store_true", help="skip the run in a spawned worker process")
    a.set_defaults(func=cmd_check_planner)


def cmd_planners(args: argparse.Namespace) -> int:
    from planner.planners import planner_names, planner_problem
    from planner.planners.base import REGISTRY, budget_use
    from planner.planners.plugins import plugin_origin

    rows = []
    for name in planner_names(available=False):  # a plug-in that cannot be used is warned about and left out
        origin = plugin_origin(name)
        problem = planner_problem(name, quick=True)
        rows.append(
            {
                "name": name,
                "budget_use": budget_use(REGISTRY[name][0]),
                "origin": f"plug-in {origin}" if origin else "built-in",
                "available": problem is None,
                "problem": problem,
            }
        )
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    width = max(len(r["name"]) for r in rows)
    print(f"{'name':<{width}}  {'budget use':<10}  origin")
    for r in rows:
        note = "" if r["available"] else f"  (unavailable: {r['problem']})"
        print(f"{r['name']:<{width}}  {r['budget_use']:<10}  {r['origin']}{note}")
    return 0


def cmd_check_planner(args: argparse.Namespace) -> int:
    from planner.planners import planner_problem
    from planner.planners.base import ParamError, build_planner
    from planner.planners.contract import check_planner

    problem = planner_problem(args.name)
    if problem:
        raise UsageError(f"check-planner: NAME: {problem}")
    params = assignments(args.param, "--param")
    try:
        build_planner(args.name, **params)
    except ParamError as exc:  # a value the user gave is bad input; a class that cannot build is a failed check
        if exc.param is not None and exc.param in params:
            raise UsageError(f"--param {exc.param}: planner {exc.planner}: {exc.problem}") from None
    checks = check_planner(args.name, params, worker=not args.no_worker, progress=lambda c: print(c.line(), flush=True))
    failed = [c for c in checks if not c.passed]
    print(f"{args.name}: {len(checks) - len(failed)} of {len(checks)} checks passed")
    return 1 if failed else 0
