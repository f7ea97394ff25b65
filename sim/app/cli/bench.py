"""``costaware bench``: the throughput figures, the paper's sweep and its report (Markdown, figures, OMPL
benchmark files), and the anytime campaign (:mod:`sim.app.bench`). The flags are checked and the output
folder is probed before any task starts; a report is written whole or not at all."""

from __future__ import annotations

import argparse
import json
import os
import sqlite3
import sys
import tempfile
from pathlib import Path

from sim.app.cli.args import Parser, add_quiet, comma_list, load_scenario, nonneg_int, planner_list, pos_int, seconds
from sim.app.cli.errors import UsageError
from sim.app.cli.files import check_folder, check_input

__all__ = ["cmd_bench_anytime", "cmd_bench_paper", "cmd_bench_perf", "cmd_bench_report", "register"]

PAPER_SET = "paper"  # the scenario set bench paper sweeps by default


def register(sub: argparse._SubParsersAction) -> None:
    b = sub.add_parser("bench", help="benchmarks")
    bs = b.add_subparsers(dest="action", required=True, parser_class=Parser)
    a = bs.add_parser("perf", help="throughput and timing figures as JSON")
    a.add_argument("--quick", action="store_true", help="fewer repetitions (a smoke run)")
    a.set_defaults(func=cmd_bench_perf)
    a = bs.add_parser("paper", help="the paper's sweep: deadline protocol x planners x trials, reference, MuJoCo")
    a.add_argument("--set", help=f"scenario set (default: {PAPER_SET})")
    a.add_argument("--scenarios", help="comma-separated scenario names or TOML paths (instead of --set)")
    a.add_argument("--planners", help="comma-separated planner names (default: b-rrt,ca-rrt,cepp,ce-rrt)")
    a.add_argument("--deadlines", help="comma-separated deadlines in s (default: 1,2,5,10,20)")
    a.add_argument("--runs", type=pos_int, help="a fixed number of runs per trial instead of deadlines (reproducible)")
    a.add_argument("--trials", type=pos_int, default=10)
    a.add_argument("--seed", type=nonneg_int, default=0, help="base seed of the trial seeds (an integer >= 0)")
    a.add_argument("--workers", type=pos_int, help="local processes (default: the CPUs this process may run on)")
    a.add_argument("--scheduler", help="a Dask distributed scheduler, tcp://HOST:PORT")
    a.add_argument("--out", help="results folder (default: results/<set>)")
    a.add_argument("--resume", action="store_true", help="skip what the results file already holds")
    a.add_argument("--no-sim", action="store_true", help="do not execute the best plans in MuJoCo")
    a.add_argument("--no-reference", action="store_true", help="do not compute the lower bound and lattice")
    add_quiet(a)
    a.exclusive("--deadlines", "--runs", why="give one budget")
    a.exclusive("--workers", "--scheduler", why="the tasks run on local processes or on the cluster")
    a.exclusive("--set", "--scenarios", why="give a set or a list of scenarios")
    a.set_defaults(func=cmd_bench_paper)
    a = bs.add_parser("report", help="Markdown tables and PNG figures of a sweep, plus OMPL benchmark files")
    a.add_argument("dir")
    a.set_defaults(func=cmd_bench_report)
    a = bs.add_parser("anytime", help="J / lower bound per planner, scenario and budget over seeds (table, plots)")
    a.add_argument("--scenarios", help="comma-separated scenario names or TOML paths (default: every built-in)")
    a.add_argument("--set", help="a built-in scenario set instead of --scenarios")
    a.add_argument(
        "--planners",
        help="comma-separated registered planners (default: the anytime and refined planners and every OMPL peer)",
    )
    a.add_argument("--budgets", help="comma-separated budgets in s (default: 0.5,1,2,5,10)")
    a.add_argument("--seeds", type=pos_int, help="number of trial seeds (default: 5)")
    a.add_argument("--seed", type=nonneg_int, help="first trial seed (default: 0)")
    a.add_argument("--workers", type=pos_int, help="worker processes (default: 1)")
    a.add_argument(
        "--scheduler", help="a Dask distributed scheduler, tcp://HOST:PORT (workers with --nthreads 1 time fairly)"
    )
    a.add_argument("--out", default="results/anytime", help="results folder (default: results/anytime)")
    a.add_argument("--resume", action="store_true", help="skip the tasks the results file already holds")
    a.add_argument("--report-only", action="store_true", help="only rewrite the table and plots from --out")
    add_quiet(a)
    a.exclusive("--set", "--scenarios", why="give a set or a list of scenarios")
    a.exclusive("--workers", "--scheduler", why="the tasks run on local processes or on the cluster")
    a.exclusive(
        "--report-only",
        "--scenarios",
        "--set",
        "--planners",
        "--budgets",
        "--seeds",
        "--seed",
        "--workers",
        "--scheduler",
        "--resume",
        "--quiet",
        why="--report-only runs nothing",
    )
    a.set_defaults(func=cmd_bench_anytime)


def cmd_bench_perf(args: argparse.Namespace) -> int:
    from sim.app.bench.perf import run_perf

    print(json.dumps(run_perf(quick=args.quick), indent=2))
    return 0


def cmd_bench_paper(args: argparse.Namespace) -> int:
    from sim.app.bench.sweep import PAPER_DEADLINES, PAPER_PLANNERS, ResultsFileError, bench_paper

    args.set = args.set or PAPER_SET
    deadlines = comma_list(args.deadlines, "--deadlines", seconds) or list(PAPER_DEADLINES)
    out = args.out or f"results/{args.set}"
    check_folder(out, "--out")
    try:
        summary = bench_paper(
            out,
            scenarios=comma_list(args.scenarios, "--scenarios"),
            scenario_set=args.set,
            planners=planner_list(args.planners, "--planners", PAPER_PLANNERS),
            deadlines=deadlines,
            runs=args.runs,
            trials=args.trials,
            workers=args.workers,
            scheduler=args.scheduler,
            resume=args.resume,
            base_seed=args.seed,
            simulate=not args.no_sim,
            reference=not args.no_reference,
        )
    except (ValueError, FileExistsError, ResultsFileError) as exc:
        raise UsageError(str(exc)) from None
    print(
        f"sweep: {summary['ran']} tasks run, {summary['skipped']} already done, {len(summary['errors'])} errors, "
        f"{summary['wall_s']:.1f} s; results in {Path(out) / 'results.sqlite'}"
    )
    code = _errors(summary)
    print(f"next: costaware bench report {out}")
    return code


def cmd_bench_report(args: argparse.Namespace) -> int:
    import shutil

    from planner.util.files import user_mode
    from sim.app.bench.ompl_export import export_ompl
    from sim.app.bench.report import bench_report
    from sim.app.bench.sweep import RESULTS_NAME, ResultsFileError, check_results

    folder = check_input(args.dir, folder=True)
    if not (folder / RESULTS_NAME).is_file():
        raise UsageError(f"{folder}: no {RESULTS_NAME} here (run costaware bench paper --out {folder} first)")
    try:
        check_results(folder / RESULTS_NAME)
    except ResultsFileError as exc:
        raise UsageError(str(exc)) from None
    check_folder(folder, "bench report")
    # The report is made in a staging folder beside the results and each file is then renamed into place:
    # an interrupted or failed report leaves the previous one (or nothing), never a half-written file.
    stage = Path(tempfile.mkdtemp(dir=folder, prefix=".report-"))
    try:
        os.symlink(os.path.abspath(folder / RESULTS_NAME), stage / RESULTS_NAME)
        try:
            made = bench_report(stage)
            ompl = export_ompl(stage)
        except sqlite3.DatabaseError as exc:
            raise UsageError(f"{folder / RESULTS_NAME}: cannot read the results: {exc}") from None
        (stage / RESULTS_NAME).unlink()
        for src in sorted(stage.rglob("*")):
            dst = folder / src.relative_to(stage)
            if src.is_dir():
                dst.mkdir(exist_ok=True)
            else:
                user_mode(src)
                os.replace(src, dst)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    print(
        f"wrote {folder / 'report.md'} and {len(made.get('figures', []))} figures; OMPL benchmark files in "
        f"{folder / 'ompl'} ({len(ompl.get('logs', []))} logs + benchmark.db)"
    )
    return 0


def cmd_bench_anytime(args: argparse.Namespace) -> int:
    from planner.model.scenario import builtin_scenarios, scenario_sets
    from sim.app.bench.anytime import BUDGETS, DEFAULT_PLANNERS, bench_anytime, make_report

    if args.report_only:
        check_input(args.out, "--out", folder=True)
        if not (Path(args.out) / "results.jsonl").is_file():
            raise UsageError(f"--out {args.out}: no results.jsonl to report")
        check_folder(args.out, "--out")
        made = make_report(args.out)
        print(f"wrote {made['table']} and {len(made['plots'])} plots ({made['rows']} rows)")
        return 0
    budgets = comma_list(args.budgets, "--budgets", float) or list(BUDGETS)
    if any(not (0 < b < 3600) for b in budgets):
        raise UsageError(f"--budgets: expected seconds in (0, 3600), got {args.budgets}")
    check_folder(args.out, "--out")
    if args.scenarios:
        scenarios = comma_list(args.scenarios, "--scenarios")
    elif args.set:
        scenarios = scenario_sets().get(args.set)
        if not scenarios:
            raise UsageError(f"--set: no built-in set named {args.set!r}")
    else:
        scenarios = list(builtin_scenarios())
    for name in scenarios:
        load_scenario(name)  # a bad name or file: one line, exit 2
    planners = planner_list(args.planners, "--planners", DEFAULT_PLANNERS)
    try:
        summary = bench_anytime(
            args.out,
            scenarios,
            planners,
            budgets,
            range(args.seed or 0, (args.seed or 0) + (args.seeds or 5)),
            workers=args.workers or 1,
            scheduler=args.scheduler,
            resume=args.resume,
        )
    except (ValueError, FileExistsError) as exc:
        raise UsageError(str(exc)) from None
    print(
        f"anytime: {summary['ran']} tasks run, {summary['skipped']} already done, {len(summary['errors'])} "
        f"errors, {summary['wall_s']:.1f} s; {summary.get('table')}"
    )
    return _errors(summary)


def _errors(summary: dict) -> int:
    """Print a campaign's failed tasks on stderr; the exit code: 1 if any failed."""
    for err in summary["errors"]:
        print(f"  error: {err}", file=sys.stderr)
    return 0 if not summary["errors"] else 1
