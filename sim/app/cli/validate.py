"""``costaware validate``: Monte Carlo validation of a plan on the MuJoCo robot under varied conditions, with
the falsifier and the margin to failure when asked; writes OUT/validation.sqlite, OUT/report.md (+ figures)
and OUT/ensemble.rrd, and prints the success rate and P(collision) with their Clopper-Pearson 95 % intervals
and the quantiles. Every input (the specs, the plan, the flags, the folder) is checked before any run; a bad
one is one line and exit 2, and nothing is written."""

from __future__ import annotations

import argparse
import math

from sim.app.cli.args import add_quiet, assignments, load_scenario, nonblank, nonneg_int, pos_int, seconds
from sim.app.cli.errors import NoPlanError, UsageError

__all__ = ["cmd_validate", "register"]

CONFIRM_RUNS = 20  # re-runs of each worst condition (sim.validation.validate.CONFIRM_RUNS)
LEVEL = 0.01  # the margin's failure probability


def register(sub: argparse._SubParsersAction) -> None:
    text = "Monte Carlo validation of a plan on the MuJoCo robot under varied conditions"
    a = sub.add_parser("validate", help=text, description=text + ".")
    a.add_argument("scenario", help="built-in name or TOML path")
    a.add_argument("--plan", help="validate this plan file (else plan with --planner)")
    a.add_argument("--planner", type=nonblank, help="planner name (default: the scenario's)")
    a.add_argument("--runs", type=pos_int, help="planning budget: exactly this many runs (default 1)")
    a.add_argument("--deadline", type=seconds, help="planning budget: restart runs until this many seconds")
    a.add_argument("--param", action="append", metavar="KEY=VALUE", help="planner parameter override")
    a.add_argument("--plan-seed", type=nonneg_int, help="the planner's trial seed (default: --seed)")
    a.add_argument("--trials", type=pos_int, default=200, help="Monte Carlo trials (default 200)")
    a.add_argument(
        "--vary",
        action="append",
        metavar="KEY=SPEC",
        help="KEY=LO:HI (uniform), KEY=N(MU,SIGMA) (normal, truncated at 3 sigma) or KEY=VALUE; keys: the "
        "fields of Perturbation and Sensing",
    )
    a.add_argument(
        "--sensing",
        choices=("ekf", "ideal"),
        default="ekf",
        help="how the controller knows the pose: ekf (default; its fields varied by --vary) or ideal (the true pose)",
    )
    a.add_argument("--seed", type=nonneg_int, default=0, help="validation seed (default 0)")
    a.add_argument("--workers", type=pos_int, help="local worker processes (default: the CPUs this process may run on)")
    a.add_argument("--scheduler", help="a Dask distributed scheduler, tcp://HOST:PORT")
    a.add_argument("--out", required=True, help="folder for validation.sqlite, report.md, ensemble.rrd")
    a.add_argument("--falsify", metavar="MEASURE", help="max_error_m, rms_error_m, min_clearance_m, energy_j, J_ratio")
    a.add_argument(
        "--confirm",
        type=nonneg_int,
        metavar="N",
        help=f"with --falsify: re-run both worst conditions on N shared noise seeds (default {CONFIRM_RUNS}; 0: none)",
    )
    a.add_argument("--margin", metavar="KEY", help="margin to failure in this varied key")
    a.add_argument("--level", type=float, help=f"failure probability level for --margin ({LEVEL})")
    add_quiet(a)
    a.exclusive("--workers", "--scheduler", why="the trials run on local processes or on the cluster")
    a.exclusive("--deadline", "--runs", why="give one budget")
    a.exclusive(
        "--plan",
        "--planner",
        "--runs",
        "--deadline",
        "--param",
        "--plan-seed",
        why="the plan file is validated as it is",
    )
    a.needs("--confirm", "--falsify", why="it re-runs the falsifier's worst condition")
    a.needs("--level", "--margin", why="it is the failure level of the margin")
    a.set_defaults(func=cmd_validate)


def _fmt(x: float) -> str:
    return f"{x:.4g}" if isinstance(x, float) and math.isfinite(x) else "n/a"


def cmd_validate(args: argparse.Namespace) -> int:
    from sim.validation.conditions import ConditionError, parse_vary
    from sim.validation.outputs import check_out
    from sim.validation.validate import check_request, check_start, validate

    args.confirm = CONFIRM_RUNS if args.confirm is None else args.confirm
    args.level = LEVEL if args.level is None else args.level
    try:
        specs = parse_vary(args.vary)
        check_request(specs, args.trials, args.falsify, args.margin, args.level, args.sensing, args.confirm)
        check_out(args.out)
    except ConditionError as exc:
        raise UsageError(str(exc)) from None
    sc = load_scenario(args.scenario)
    try:
        check_start(sc, specs)
    except ConditionError as exc:
        raise UsageError(str(exc)) from None
    if args.plan:
        from sim.app.cli.simulate import _plan_from_file

        _name, _seed, plan = _plan_from_file(args.plan, sc)
    else:
        from sim.app.cli.plan import plan_setup

        ns = argparse.Namespace(
            planner=args.planner,
            deadline=args.deadline,
            runs=args.runs if args.runs or args.deadline else 1,
            seed=args.plan_seed if args.plan_seed is not None else args.seed,
            param=args.param,
        )
        assignments(args.param, "--param")
        proto = plan_setup(ns, sc).run()
        if proto.best is None:
            raise NoPlanError(f"{sc.name}: {proto.planner} found no successful run; nothing to validate")
        plan = proto.best
    res = validate(
        sc,
        plan,
        trials=args.trials,
        vary=args.vary,
        seed=args.seed,
        workers=args.workers,
        scheduler=args.scheduler,
        falsify=args.falsify,
        margin=args.margin,
        level=args.level,
        sensing=args.sensing,
        confirm_runs=args.confirm,
        out=args.out,
    )
    iv = res.intervals
    print(
        f"validate  {res.scenario}  {res.planner}  {len(res.trials)} trials  seed {res.seed}  sensing {res.sensing}"
        f"  {res.wall_s:.1f} s"
    )
    for name in ("success", "collision", "stall"):
        p = iv[name]
        print(f"  {name:<10} {p['k']:>4}/{p['n']:<4} {_fmt(p['p']):>7}  95% CI [{_fmt(p['lo'])}, {_fmt(p['hi'])}]")
    print(f"  {'measure':<16} {'min':>9} {'q05':>9} {'q50':>9} {'q95':>9} {'max':>9}")
    for m, q in res.summary.items():
        cells = " ".join(f"{_fmt(q[c]):>9}" for c in ("min", "q05", "q50", "q95", "max"))
        print(f"  {m:<16} {cells}")
    if res.falsification:
        f = res.falsification
        mc = f["montecarlo_worst"] or {}
        print(
            f"  falsify {f['measure']} ({f['direction']}, {f['simulations']} sims): falsifier "
            f"{_fmt(f['falsifier_worst']['value'])}  Monte Carlo {_fmt(mc.get('value', math.nan))}"
        )
        c = f.get("confirmation")
        if c:
            lo, hi = c["worse_by_ci95"]
            print(
                f"  worst conditions re-run on {c['runs']} shared noise seeds: mean falsifier "
                f"{_fmt(c['falsifier_mean'])}  Monte Carlo {_fmt(c['montecarlo_mean'])}  falsifier's worse by "
                f"{_fmt(c['worse_by'])}, 95% CI [{_fmt(lo)}, {_fmt(hi)}]"
            )
    if res.margin:
        mg = res.margin
        m = "none in the range" if mg["margin"] is None else _fmt(mg["margin"])
        print(f"  margin {mg['key']} at level {mg['level']} ({mg['rule']}): {m}")
    for name, path in res.paths.items():
        print(f"  {name:<10} {path}")
    return 0
