"""``costaware plan``: plan on a scenario with the deadline protocol (:func:`planner.api.setup`, then its
``run``); print a summary, and write the plan file and a recording of the planning run if asked. Everything
that can be checked (the planner, its parameters, the budget, the sizes, the outputs) is checked before the
planning starts. Also the planning flags ``sim`` shares."""

from __future__ import annotations

import argparse
import json
from typing import Any

from planner import DEFAULT_PLANNER
from sim.app.cli.args import add_quiet, assignments, jsonable, load_scenario, nonblank, nonneg_int, pos_int, seconds
from sim.app.cli.errors import NoPlanError, UsageError
from sim.app.cli.files import atomic_write, check_output, record

__all__ = ["add_plan_options", "cmd_plan", "plan_setup", "plan_summary", "register"]


def add_plan_options(a: argparse.ArgumentParser) -> None:
    """The flags that choose the planner, its budget, seed and parameters (``plan`` and ``sim``)."""
    a.add_argument(
        "--planner",
        type=nonblank,
        help=f"planner name, built-in or plug-in (costaware planners lists them; default: the scenario's, else "
        f"{DEFAULT_PLANNER})",
    )
    a.add_argument("--deadline", type=seconds, help="deadline protocol: restart runs until this many seconds")
    a.add_argument("--runs", type=pos_int, help="reproducible budget: exactly this many runs")
    a.add_argument("--seed", type=nonneg_int, help="trial seed, an integer >= 0 (default: the scenario's, else 0)")
    a.add_argument("--param", action="append", metavar="KEY=VALUE", help="planner parameter override")
    a.exclusive("--deadline", "--runs", why="give one budget")


def register(sub: argparse._SubParsersAction) -> None:
    a = sub.add_parser("plan", help="plan on a scenario with the deadline protocol; write a plan file")
    a.add_argument("scenario", help="built-in name or path to a TOML file")
    add_plan_options(a)
    a.add_argument("--out", help="plan file to write (JSON)")
    a.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    a.add_argument("--rrd", help="also write a Rerun recording of the planning run to this path")
    add_quiet(a)
    a.set_defaults(func=cmd_plan)


def plan_setup(args: argparse.Namespace, sc):
    """The planning the flags ask for on ``sc``, checked whole (:func:`planner.api.setup`) but not started;
    the flags' budget, else the scenario's. A bad planner or parameter is a UsageError naming the flag."""
    from planner.api import setup
    from planner.planners.base import ParamError

    params = assignments(args.param, "--param")
    try:
        return setup(sc, args.planner, deadline=args.deadline, runs=args.runs, seed=args.seed, params=params)
    except ParamError as exc:
        if exc.param is None:
            raise UsageError(f"--planner: {exc}" if args.planner is not None else str(exc)) from None
        raise UsageError(f"--param {exc.param}: planner {exc.planner}: {exc.problem}") from None


def protocol_json(proto) -> dict[str, Any]:
    """The protocol's record for the plan file: totals, every run, and the best-so-far curve."""
    return {
        "trial_seed": proto.trial_seed,
        "deadline_s": proto.deadline_s,
        "key": proto.key,
        "elapsed_s": proto.elapsed_s,
        "best_index": proto.best_index,
        **proto.totals,
        "runs": [
            {
                "index": r.index,
                "start_s": r.start_s,
                "end_s": r.end_s,
                "success": r.success,
                "J": r.cost,
                "mean_cost": r.mean_cost,
                "unfinished": r.unfinished,
            }
            for r in proto.runs
        ],
        "best_so_far": [list(p) for p in proto.best_so_far],
    }


def plan_table(sc, name: str, seed: int, best, proto) -> str:
    lines = [f"scenario   {sc.name}", f"planner    {name}   seed {seed}"]
    if proto is not None:
        tot = proto.totals
        lines.append(
            f"runs       {tot['runs']} ({tot['successes']} successful, {tot['unfinished']} unfinished) "
            f"in {proto.elapsed_s:.2f} s"
        )
    if best is None:
        lines.append("result     no successful run")
    else:
        lines += [
            f"result     {'success' if best.success else 'FAILURE'}",
            f"J          {best.cost:.4f}   (mean cost J/T {best.mean_cost:.5f})",
            f"length     {best.length:.2f} m   duration {best.duration:.1f} s   {len(best.controls)} controls",
        ]
    return "\n".join(lines)


def plan_summary(sc, name: str, seed: int, best, proto) -> dict[str, Any]:
    """The summary ``plan --json`` prints and the recording keeps."""
    out: dict[str, Any] = {"scenario": sc.name, "planner": name, "seed": seed, "success": best is not None}
    if proto is not None:
        tot = proto.totals
        out |= {
            "runs": tot["runs"],
            "successful_runs": tot["successes"],
            "unfinished_runs": tot["unfinished"],
            "wall_time_s": proto.elapsed_s,
        }
    if best is not None:
        out |= {
            "J": best.cost,
            "mean_cost": best.mean_cost,
            "length_m": best.length,
            "duration_s": best.duration,
            "n_controls": len(best.controls),
        }
    return out


def cmd_plan(args: argparse.Namespace) -> int:
    from planner.planfile import plan_to_json

    sc = load_scenario(args.scenario)
    setup = plan_setup(args, sc)
    for flag, path in (("--out", args.out), ("--rrd", args.rrd)):  # before the planning deadline, not after
        if path:
            check_output(path, flag)
    name, seed = setup.name, setup.seed
    proto = setup.run()
    best = proto.best
    doc = plan_to_json(sc, best, seed, protocol_json(proto)) if best is not None else None
    if args.out:
        if doc is None:
            raise NoPlanError(
                f"{sc.name}: {name} found no successful run in {proto.totals['runs']} runs; {args.out} not written"
            )
        atomic_write(args.out, lambda fh: json.dump(doc, fh))
    rrd = None
    if args.rrd:
        rrd = record(
            args.rrd,
            sc,
            plan=best,
            protocol=proto,
            summary=plan_summary(sc, name, seed, best, proto),
            params=jsonable(args) | {"planner": name, "seed": seed, "scenario": sc.name},
        )
    if args.json:
        extra = {"out": args.out, "rrd": str(rrd) if rrd else None}
        print(json.dumps(plan_summary(sc, name, seed, best, proto) | extra))
    else:
        print(plan_table(sc, name, seed, best, proto))
        if args.out:
            print(f"plan       {args.out}")
        if rrd:
            print(f"recording  {rrd}")
    return 0 if best is not None else 1
