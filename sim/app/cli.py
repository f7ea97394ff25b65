"""The ``costaware`` command line: parse, call, print. Every failure of the user's input is one line on
stderr and exit code 2; nothing is half-written (outputs go to a temporary name and are renamed).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

__all__ = ["main"]

EXIT_USAGE = 2
# The planner used when neither the command line nor the scenario names one: the one that measured best
# on our benchmark at the default 10 s budget (README, "The default planner").
DEFAULT_PLANNER = "lattice-astar-refined"


class UsageError(Exception):
    """A bad command line or input file; the message is one line."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2, no usage dump
        raise UsageError(f"{self.prog}: {message}")


def atomic_write(path: str | Path, write: Callable[[Any], None], mode: str = "w") -> Path:
    """Write a file through ``write(fh)`` to a temporary name in the same folder, then rename it.

    A failure or Ctrl-C leaves no file under the final name. Raises UsageError if the folder is unusable.
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise UsageError(f"{path}: the folder {folder} does not exist")
    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{path.name}.", suffix=".part")
    except OSError as exc:
        raise UsageError(f"{path}: cannot write in {folder}: {exc.strerror}") from None
    try:
        with os.fdopen(fd, mode) as fh:
            write(fh)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


# ------------------------------------------------------------------------------------------- scenario
def _load(name: str):
    from planner.scenario import load_scenario

    return load_scenario(name)


def cmd_scenario_list(args: argparse.Namespace) -> int:
    from planner.scenario import DEFAULT_SCENARIO, builtin_scenarios

    rows = []
    for name in builtin_scenarios():
        sc = _load(name)
        rows.append({"name": name, "set": builtin_scenarios()[name].parent.name, "default": name == DEFAULT_SCENARIO,
                     "obstacles": len(sc.world.obstacles), "start": list(sc.start), "goal": list(sc.goal),
                     "costmap": sc.costmap_spec.source, "length_scale2": sc.costmap_spec.length_scale2,
                     "description": sc.description})
    if args.set:
        rows = [r for r in rows if r["set"] == args.set]
        if not rows:
            raise UsageError(f"scenario list: --set: no built-in set named {args.set!r}")
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"{'name':<20} {'set':<8} {'obst':>4}  description")
    for r in rows:
        mark = " (default)" if r["default"] else ""
        print(f"{r['name']:<20} {r['set']:<8} {r['obstacles']:>4}  {r['description']}{mark}")
    return 0


def cmd_scenario_show(args: argparse.Namespace) -> int:
    print(_load(args.name).to_toml(), end="")
    return 0


def cmd_scenario_validate(args: argparse.Namespace) -> int:
    sc = _load(args.file)
    cmap = sc.costmap  # building the map checks the data files too
    lo, hi = cmap.value_range
    print(f"{args.file}: ok: {sc.name}, {len(sc.world.obstacles)} obstacles, cost map {cmap.nx} x {cmap.ny} "
          f"nodes at {cmap.hx:.3g} m, values [{lo:.3g}, {hi:.3g}]")
    return 0


def cmd_scenario_export(args: argparse.Namespace) -> int:
    import numpy as np

    from planner.world import RectObstacle

    sc = _load(args.name)
    if any(isinstance(o, RectObstacle) for o in sc.world.obstacles):
        raise UsageError(f"{sc.source}: obstacles: the .npz export holds circles only and this scenario has "
                         "rectangles; export a scenario with circular obstacles")
    circles = sc.world.circles.copy()
    circles[:, 2] += sc.world.zone_radius
    cmap = sc.costmap
    arrays = {
        "grid": cmap.grid, "extent": np.array(cmap.extent), "obstacles": circles.reshape(-1, 3),
        "start": np.array(sc.start), "goal": np.array(sc.goal), "goal_radius": np.array(sc.goal_radius),
        "turn_radius": np.array(sc.car.turn_radius), "alpha": np.array(sc.alpha),
        "speed": np.array(sc.car.speed), "indexing": np.array("xy"),
    }
    out = Path(args.out)
    atomic_write(out, lambda fh: np.savez(fh, **arrays), mode="wb")
    print(f"wrote {out}: grid {cmap.grid.shape[1]} x {cmap.grid.shape[0]} nodes, {len(circles)} obstacles")
    return 0



# ------------------------------------------------------------------------------------------- plan
def _parse_assignments(items: list[str] | None, flag: str) -> dict[str, Any]:
    """KEY=VALUE pairs; values parsed as JSON where possible (numbers, true/false), else strings."""
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise UsageError(f"{flag}: expected KEY=VALUE, got {item!r}")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def _make_planner(name: str, params: dict[str, Any]):
    from planner.planners import make_planner

    try:
        return make_planner(name, **params)
    except (ValueError, TypeError) as exc:
        raise UsageError(f"--planner/--param: {exc}") from None


def _budget_args(args: argparse.Namespace, sc) -> tuple[float | None, int | None]:
    deadline, runs = args.deadline, args.runs
    if deadline is not None and runs is not None:
        raise UsageError("--deadline and --runs are exclusive: give one budget")
    if deadline is None and runs is None:
        deadline = sc.planner.get("deadline_s")
        runs = sc.planner.get("runs")
        if runs is not None:
            deadline = None
    if deadline is not None and not (deadline > 0 and deadline < float("inf")):
        raise UsageError(f"--deadline: expected a positive number of seconds, got {deadline}")
    if runs is not None and runs < 1:
        raise UsageError(f"--runs: expected a positive number of runs, got {runs}")
    return deadline, runs


def _plan(args: argparse.Namespace, sc):
    """Run the deadline protocol for the chosen planner; returns (planner name, seed, protocol result)."""
    from planner.protocol import run_until

    name = args.planner or sc.planner.get("name") or DEFAULT_PLANNER
    seed = args.seed if args.seed is not None else int(sc.planner.get("seed", 0))
    planner = _make_planner(name, _parse_assignments(args.param, "--param"))
    deadline, runs = _budget_args(args, sc)
    return name, seed, run_until(planner, sc, seed, deadline_s=deadline, runs=runs)


def _protocol_json(proto) -> dict[str, Any]:
    """The protocol's record for the plan file: totals, every run, and the best-so-far curve."""
    return {"trial_seed": proto.trial_seed, "deadline_s": proto.deadline_s, "key": proto.key,
            "elapsed_s": proto.elapsed_s, "best_index": proto.best_index, **proto.totals,
            "runs": [{"index": r.index, "start_s": r.start_s, "end_s": r.end_s, "success": r.success,
                      "J": r.cost, "mean_cost": r.mean_cost, "unfinished": r.unfinished} for r in proto.runs],
            "best_so_far": [list(p) for p in proto.best_so_far]}


def _plan_table(sc, name: str, seed: int, best, proto) -> str:
    lines = [f"scenario   {sc.name}", f"planner    {name}   seed {seed}"]
    if proto is not None:
        tot = proto.totals
        lines.append(f"runs       {tot['runs']} ({tot['successes']} successful, {tot['unfinished']} unfinished) "
                     f"in {proto.elapsed_s:.2f} s")
    if best is None:
        lines.append("result     no successful run")
    else:
        lines += [f"result     {'success' if best.success else 'FAILURE'}",
                  f"J          {best.cost:.4f}   (mean cost J/T {best.mean_cost:.5f})",
                  f"length     {best.length:.2f} m   duration {best.duration:.1f} s   {len(best.controls)} controls"]
    return "\n".join(lines)


def cmd_plan(args: argparse.Namespace) -> int:
    from planner.planfile import plan_to_json

    sc = _load(args.scenario)
    name, seed, proto = _plan(args, sc)
    best = proto.best
    doc = plan_to_json(sc, best, seed, _protocol_json(proto)) if best is not None else None
    if args.out:
        if doc is None:
            raise NoPlanError(f"{sc.name}: {name} found no successful run in {proto.totals['runs']} runs; "
                              f"{args.out} not written")
        atomic_write(args.out, lambda fh: json.dump(doc, fh))
    rrd = None
    if args.rrd:
        rrd = _record(args.rrd, sc, plan=best, protocol=proto, summary=_plan_summary(sc, name, seed, best, proto),
                      params=vars_jsonable(args) | {"planner": name, "seed": seed, "scenario": sc.name})
    if args.json:
        extra = {"out": args.out, "rrd": str(rrd) if rrd else None}
        print(json.dumps(_plan_summary(sc, name, seed, best, proto) | extra))
    else:
        print(_plan_table(sc, name, seed, best, proto))
        if args.out:
            print(f"plan       {args.out}")
        if rrd:
            print(f"recording  {rrd}")
    return 0 if best is not None else 1


def _plan_summary(sc, name: str, seed: int, best, proto) -> dict[str, Any]:
    out: dict[str, Any] = {"scenario": sc.name, "planner": name, "seed": seed, "success": best is not None}
    if proto is not None:
        tot = proto.totals
        out |= {"runs": tot["runs"], "successful_runs": tot["successes"], "unfinished_runs": tot["unfinished"],
                "wall_time_s": proto.elapsed_s}
    if best is not None:
        out |= {"J": best.cost, "mean_cost": best.mean_cost, "length_m": best.length, "duration_s": best.duration,
                "n_controls": len(best.controls)}
    return out


def vars_jsonable(args: argparse.Namespace) -> dict[str, Any]:
    plain = str | int | float | bool | list | None
    return {k: v for k, v in vars(args).items() if k != "func" and isinstance(v, plain)}


# ------------------------------------------------------------------------------------------- sim
def _perturbation(items: list[str] | None, seed: int):
    import dataclasses

    import numpy as np

    from sim.execution.execute import Perturbation

    values = _parse_assignments(items, "--perturb")
    fields = {f.name for f in dataclasses.fields(Perturbation) if f.name != "rng"}
    for key, value in values.items():
        if key not in fields:
            raise UsageError(f"--perturb: unknown perturbation {key!r} (known: {', '.join(sorted(fields))})")
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise UsageError(f"--perturb: {key}: expected a number, got {value!r}")
    if not values:
        return None
    return Perturbation(**{k: float(v) for k, v in values.items()}, rng=np.random.default_rng(seed))


def _plan_from_file(path: str, sc):
    """Load a plan file, check it belongs to the scenario, and re-score it with the scenario's objective."""
    from planner.planfile import PlanFileError, check_plan_matches, load_plan
    from planner.planners.base import result_from_controls

    try:
        plan = load_plan(path)
        check_plan_matches(plan, sc)
    except PlanFileError as exc:
        raise UsageError(str(exc)) from None
    result = result_from_controls(plan.planner, plan.params, sc, plan.u, stats=plan.stats)
    if abs(result.cost - plan.cost) > 1e-6 * max(1.0, abs(plan.cost)):
        raise UsageError(f"{path}: J: the file says {plan.cost:.6g} but the controls cost {result.cost:.6g} on "
                         f"{sc.name}: the plan was made for another cost map")
    return plan.planner, plan.seed, result, None


def _sim_one(args: argparse.Namespace, scenario_name: str) -> dict[str, Any]:
    from sim.execution.run import sim_summary, simulate

    sc = _load(scenario_name)
    if args.plan:
        name, seed, best, proto = _plan_from_file(args.plan, sc)
    else:
        name, seed, proto = _plan(args, sc)
        best = proto.best
        if best is None:
            raise NoPlanError(f"{sc.name}: {name} found no successful run in {proto.totals['runs']} runs; "
                              "nothing to simulate")
    seed_for_noise = seed if seed is not None else 0
    sim = simulate(sc, best.controls, mode="open" if args.open_loop else "closed",
                   perturbation=_perturbation(args.perturb, seed_for_noise))
    summary = sim_summary(sc, name, seed, best.cost, sim)
    if not args.no_rrd:
        from sim.recording.record import default_recording_path

        if args.rrd and not getattr(args, "all", False):
            path = Path(args.rrd)
        else:
            folder = Path(args.rrd) if args.rrd and getattr(args, "all", False) else Path(args.logs_dir)
            try:
                folder.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise UsageError(f"{folder}: cannot create the log folder: {exc.strerror}") from None
            path = default_recording_path(sc.name, name, seed_for_noise, folder)
        t0 = time.perf_counter()
        params = vars_jsonable(args) | {"planner": name, "seed": seed, "scenario": sc.name}
        summary["recording"] = str(_record(path, sc, plan=best, protocol=proto, sim=sim, summary=summary,
                                           running_cost=sc.objective.running_cost, params=params))
        summary["recording_write_s"] = time.perf_counter() - t0
    return summary


def _record(path, scenario, **kwargs) -> Path:
    from sim.recording.record import RecordingWriteError, write_recording

    try:
        return write_recording(path, scenario, **kwargs)
    except RecordingWriteError as exc:
        raise UsageError(str(exc)) from None


class NoPlanError(Exception):
    """The planner found nothing to execute (exit 1, not a usage error)."""


def _sim_table(rows: list[dict[str, Any]]) -> str:
    head = (f"{'scenario':<20} {'planner':<22} {'goal':>4} {'coll':>4} {'J_plan':>9} {'J_sim':>9} {'dJ %':>6} "
            f"{'max err m':>9} {'rms m':>7} {'RTF':>5}")
    lines = [head]
    for r in rows:
        if "error" in r:
            lines.append(f"{r['scenario']:<20} {r.get('planner', ''):<22} {r['error']}")
            continue
        dj = 100 * r["J_rel_diff"] if r["J_rel_diff"] is not None else float("nan")
        lines.append(f"{r['scenario']:<20} {r['planner']:<22} {'yes' if r['reached_goal'] else 'NO':>4} "
                     f"{'YES' if r['collided'] else 'no':>4} {r['J_plan']:>9.3f} {r['J_sim']:>9.3f} {dj:>6.2f} "
                     f"{r['max_position_error_m']:>9.4f} {r['rms_position_error_m']:>7.4f} "
                     f"{r['real_time_factor']:>5.0f}")
    return "\n".join(lines)


def cmd_sim(args: argparse.Namespace) -> int:
    from planner.scenario import DEFAULT_SCENARIO, scenario_sets

    if args.all:
        if args.scenario:
            raise UsageError("sim --all runs a whole set: give --set, not a scenario")
        if args.plan:
            raise UsageError("sim --all plans every scenario itself: --plan does not apply")
        sets = scenario_sets()
        if args.set not in sets:
            raise UsageError(f"--set: no built-in set named {args.set!r} (known: {', '.join(sets)})")
        names = sets[args.set]
    else:
        names = [args.scenario or DEFAULT_SCENARIO]
    rows = []
    progress = _Progress(len(names), enabled=args.all and not args.json)
    for i, name in enumerate(names):
        progress.update(i, name)
        try:
            rows.append(_sim_one(args, name))
        except NoPlanError as exc:
            if not args.all:
                print(f"costaware: {exc}", file=sys.stderr)
                return 1
            rows.append({"scenario": name, "error": str(exc)})
    progress.update(len(names), "done")
    if args.json:
        print(json.dumps(rows if args.all else rows[0]))
    elif args.all:
        print(_sim_table(rows))
    else:
        r = rows[0]
        print(_sim_table(rows))
        if r.get("collision"):
            c = r["collision"]
            print(f"collision  t = {c['time_s']:.2f} s at ({c['position_m'][0]:.2f}, {c['position_m'][1]:.2f}) m "
                  f"with {c['geom']}")
        if "recording" in r:
            print(f"recording  {r['recording']}")
    ok = all("error" not in r and r["reached_goal"] and not r["collided"] for r in rows)
    return 0 if ok else 1


class _Progress:
    """A one-line progress bar on stderr (a terminal only); silent otherwise."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.total = total
        self.enabled = enabled and sys.stderr.isatty()
        self.t0 = time.perf_counter()

    def update(self, done: int, label: str) -> None:
        if not self.enabled:
            return
        elapsed = time.perf_counter() - self.t0
        eta = elapsed / done * (self.total - done) if done else float("nan")
        bar = "#" * int(30 * done / max(self.total, 1))
        end = "\n" if done >= self.total else ""
        sys.stderr.write(f"\r[{bar:<30}] {done}/{self.total}  {elapsed:6.1f} s  eta {eta:6.1f} s  {label:<24}{end}")
        sys.stderr.flush()


def cmd_sim_model(args: argparse.Namespace) -> int:
    from sim.execution.arena import arena_xml

    sc = _load(args.scenario)
    try:
        xml = arena_xml(sc.world)
    except ValueError as exc:
        raise UsageError(f"{sc.source}: zone.radius: {exc}") from None
    atomic_write(args.out, lambda fh: fh.write(xml))
    print(f"wrote {args.out}: arena for {sc.name} ({len(sc.world.obstacles)} obstacle geoms)")
    return 0


# ------------------------------------------------------------------------------------------- logs
def cmd_logs_list(args: argparse.Namespace) -> int:
    from sim.recording.logs import format_list, list_recordings

    folder = Path(args.dir)
    if not folder.is_dir():
        raise UsageError(f"{folder}: no such folder")
    rows = list_recordings(folder)
    print(json.dumps(rows) if args.json else format_list(rows))
    return 0


def cmd_logs_show(args: argparse.Namespace) -> int:
    from sim.recording.logs import RecordingReadError, format_show, show_recording

    try:
        info = show_recording(args.file)
    except RecordingReadError as exc:
        raise UsageError(str(exc)) from None
    print(json.dumps(info) if args.json else format_show(info))
    return 0

# ------------------------------------------------------------------------------------------- reference
def cmd_reference(args: argparse.Namespace) -> int:
    from planner.reference import reference_report

    sc = _load(args.scenario)
    if not args.json and sys.stderr.isatty():
        sys.stderr.write(f"{sc.name}: fast-marching lower bound at 0.1 and 0.05 m, then the lattice A* reference ...\n")
    rep = reference_report(sc, quiet=not args.verbose)
    if args.json:
        print(json.dumps(rep))
        return 0
    lb, ref = rep["lower_bound"], rep["reference"]
    values = ", ".join(f"{v:.4f} at {r:g} m" for v, r in zip(lb["values"], lb["resolutions_m"], strict=True))
    print(f"scenario       {rep['scenario']}")
    print(f"lower bound    {values}  ->  {lb['chosen']:.4f} ({lb['rule']}), {lb['wall_time_s']:.2f} s")
    if ref["success"]:
        print(f"reference J    {ref['cost']:.4f}   mean cost {ref['mean_cost']:.5f}   length {ref['length_m']:.2f} m   "
              f"{ref['wall_time_s']:.2f} s")
        print(f"gap            {rep['gap_percent']:.3f} % above the lower bound")
        hf = rep.get("heading_free")
        if hf:
            print(f"start heading  {hf['heading_share_percent']:.3f} % of the gap is the forced start heading")
    else:
        print("reference      the lattice search found no path")
    return 0 if ref["success"] else 1


# ------------------------------------------------------------------------------------------- bench
def cmd_bench_perf(args: argparse.Namespace) -> int:
    from sim.app.bench.perf import run_perf

    print(json.dumps(run_perf(quick=args.quick), indent=2))
    return 0


def _csv(text: str | None, flag: str, cast=str) -> list | None:
    if text is None:
        return None
    try:
        items = [cast(x.strip()) for x in text.split(",") if x.strip()]
    except ValueError:
        raise UsageError(f"{flag}: expected a comma-separated list, got {text!r}") from None
    if not items:
        raise UsageError(f"{flag}: the list is empty")
    return items


def cmd_bench_paper(args: argparse.Namespace) -> int:
    from sim.app.bench.sweep import PAPER_DEADLINES, PAPER_PLANNERS, bench_paper

    if args.deadlines is not None and args.runs is not None:
        raise UsageError("--deadlines and --runs are exclusive")
    if args.workers is not None and args.scheduler is not None:
        raise UsageError("--workers and --scheduler are exclusive")
    deadlines = _csv(args.deadlines, "--deadlines", float) or list(PAPER_DEADLINES)
    if any(not (d > 0) for d in deadlines):
        raise UsageError(f"--deadlines: expected positive seconds, got {args.deadlines}")
    for flag, value in (("--runs", args.runs), ("--trials", args.trials), ("--workers", args.workers)):
        if value is not None and value < 1:
            raise UsageError(f"{flag}: expected a positive integer, got {value}")
    out = args.out or f"results/{args.set}"
    try:
        summary = bench_paper(out, scenarios=_csv(args.scenarios, "--scenarios"), scenario_set=args.set,
                              planners=_csv(args.planners, "--planners") or list(PAPER_PLANNERS),
                              deadlines=deadlines, runs=args.runs, trials=args.trials, workers=args.workers,
                              scheduler=args.scheduler, resume=args.resume, base_seed=args.seed,
                              simulate=not args.no_sim, reference=not args.no_reference,
                              progress=sys.stderr.isatty())
    except (ValueError, FileExistsError) as exc:
        raise UsageError(str(exc)) from None
    print(f"sweep: {summary['ran']} tasks run, {summary['skipped']} already done, {len(summary['errors'])} errors, "
          f"{summary['wall_s']:.1f} s; results in {Path(out) / 'results.sqlite'}")
    for err in summary["errors"]:
        print(f"  error: {err}", file=sys.stderr)
    print(f"next: costaware bench report {out}")
    return 0 if not summary["errors"] else 1


def cmd_bench_report(args: argparse.Namespace) -> int:
    from sim.app.bench.ompl_export import export_ompl
    from sim.app.bench.report import bench_report

    folder = Path(args.dir)
    if not (folder / "results.sqlite").is_file():
        raise UsageError(f"{folder}: no results.sqlite here (run costaware bench paper --out {folder} first)")
    made = bench_report(folder)
    ompl = export_ompl(folder)
    print(f"wrote {folder / 'report.md'} and {len(made.get('figures', []))} figures; OMPL benchmark files in "
          f"{folder / 'ompl'} ({len(ompl.get('logs', []))} logs + benchmark.db)")
    return 0


# ------------------------------------------------------------------------------------------- main
def _add_plan_options(a: argparse.ArgumentParser) -> None:
    a.add_argument("--planner", help=f"planner name (default: the scenario's, else {DEFAULT_PLANNER})")
    a.add_argument("--deadline", type=float, help="deadline protocol: restart runs until this many seconds")
    a.add_argument("--runs", type=int, help="reproducible budget: exactly this many runs")
    a.add_argument("--seed", type=int, help="trial seed (default: the scenario's, else 0)")
    a.add_argument("--param", action="append", metavar="KEY=VALUE", help="planner parameter override")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="costaware", description="Cost-aware motion planning (Suh & Oh), MuJoCo execution, "
                "Rerun recordings.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    sc = sub.add_parser("scenario", help="list, show, validate and export scenarios")
    scs = sc.add_subparsers(dest="action", required=True, parser_class=_Parser)
    a = scs.add_parser("list", help="list the built-in scenarios")
    a.add_argument("--json", action="store_true")
    a.add_argument("--set", help="only this set (paper, smooth, terrain)")
    a.set_defaults(func=cmd_scenario_list)
    a = scs.add_parser("show", help="print a scenario as a complete TOML file")
    a.add_argument("name", help="built-in name or path to a TOML file")
    a.set_defaults(func=cmd_scenario_show)
    a = scs.add_parser("validate", help="validate a scenario file (and build its cost map)")
    a.add_argument("file")
    a.set_defaults(func=cmd_scenario_validate)
    a = scs.add_parser("export", help="export the raster form (.npz) other planners can read")
    a.add_argument("name")
    a.add_argument("--out", required=True)
    a.set_defaults(func=cmd_scenario_export)

    a = sub.add_parser("plan", help="plan on a scenario with the deadline protocol; write a plan file")
    a.add_argument("scenario", help="built-in name or path to a TOML file")
    _add_plan_options(a)
    a.add_argument("--out", help="plan file to write (JSON)")
    a.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    a.add_argument("--rrd", help="also write a Rerun recording of the planning run to this path")
    a.set_defaults(func=cmd_plan)

    a = sub.add_parser("sim", help="plan (or read a plan) and execute it on the MuJoCo robot, headless; "
                       "'costaware sim model SCENARIO --out arena.xml' writes the arena MJCF")
    a.add_argument("scenario", nargs="?", help="built-in name or TOML path (default: the default scenario)")
    a.add_argument("--plan", help="execute this plan file instead of planning")
    _add_plan_options(a)
    a.add_argument("--open-loop", action="store_true", help="feed-forward wheel speeds only (no tracking)")
    a.add_argument("--perturb", action="append", metavar="KEY=VALUE",
                   help="perturbation: offset_x_m, offset_y_m, offset_theta_rad, wheel_radius_mismatch, "
                        "floor_friction_scale, actuator_noise_rad_s, payload_kg")
    a.add_argument("--json", action="store_true", help="print the summary as JSON")
    a.add_argument("--rrd", help="recording path (with --all: the folder for the recordings)")
    a.add_argument("--no-rrd", action="store_true", help="do not write a recording")
    a.add_argument("--logs-dir", default="logs", help="folder for recordings with default names (default: logs)")
    a.add_argument("--all", action="store_true", help="run every scenario of --set in sequence")
    a.add_argument("--set", default="paper", help="scenario set for --all (default: paper)")
    a.set_defaults(func=cmd_sim)

    a = sub.add_parser("sim-model", help=argparse.SUPPRESS)
    a.add_argument("scenario")
    a.add_argument("--out", required=True)
    a.set_defaults(func=cmd_sim_model)

    lg = sub.add_parser("logs", help="inspect recordings headless")
    lgs = lg.add_subparsers(dest="action", required=True, parser_class=_Parser)
    a = lgs.add_parser("list", help="recordings in a folder")
    a.add_argument("dir", nargs="?", default="logs")
    a.add_argument("--json", action="store_true")
    a.set_defaults(func=cmd_logs_list)
    a = lgs.add_parser("show", help="entities, time ranges and summary of one recording")
    a.add_argument("file")
    a.add_argument("--json", action="store_true")
    a.set_defaults(func=cmd_logs_show)

    a = sub.add_parser("reference", help="fast-marching lower bound and lattice A* near-optimal reference")
    a.add_argument("scenario")
    a.add_argument("--json", action="store_true")
    a.add_argument("--verbose", action="store_true", help="with --json: include the controls and search counters")
    a.set_defaults(func=cmd_reference)

    b = sub.add_parser("bench", help="benchmarks")
    bs = b.add_subparsers(dest="action", required=True, parser_class=_Parser)
    a = bs.add_parser("perf", help="throughput and timing figures as JSON")
    a.add_argument("--quick", action="store_true", help="fewer repetitions (a smoke run)")
    a.set_defaults(func=cmd_bench_perf)
    a = bs.add_parser("paper", help="the paper's sweep: deadline protocol x planners x trials, reference, MuJoCo")
    a.add_argument("--set", default="paper", help="scenario set (default: paper)")
    a.add_argument("--scenarios", help="comma-separated scenario names or TOML paths (instead of --set)")
    a.add_argument("--planners", help="comma-separated planner names (default: b-rrt,ca-rrt,cepp,ce-rrt)")
    a.add_argument("--deadlines", help="comma-separated deadlines in s (default: 2,4,6,8,10)")
    a.add_argument("--runs", type=int, help="a fixed number of runs per trial instead of deadlines (reproducible)")
    a.add_argument("--trials", type=int, default=10)
    a.add_argument("--seed", type=int, default=0, help="base seed of the trial seeds")
    a.add_argument("--workers", type=int, help="local processes (default: the number of cores)")
    a.add_argument("--scheduler", help="a Dask distributed scheduler, tcp://HOST:PORT")
    a.add_argument("--out", help="results folder (default: results/<set>)")
    a.add_argument("--resume", action="store_true", help="skip what the results file already holds")
    a.add_argument("--no-sim", action="store_true", help="do not execute the best plans in MuJoCo")
    a.add_argument("--no-reference", action="store_true", help="do not compute the lower bound and lattice")
    a.set_defaults(func=cmd_bench_paper)
    a = bs.add_parser("report", help="Markdown tables and PNG figures of a sweep, plus OMPL benchmark files")
    a.add_argument("dir")
    a.set_defaults(func=cmd_bench_report)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    from planner.scenario import ScenarioError

    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:2] == ["sim", "model"]:  # "sim model" is a sub-action of "sim", whose first positional is free
        argv = ["sim-model", *argv[2:]]
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except (UsageError, ScenarioError) as exc:
        print(f"costaware: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except NoPlanError as exc:
        print(f"costaware: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("costaware: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
