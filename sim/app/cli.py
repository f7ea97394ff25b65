"""The ``costaware`` command line: parse, call, print. Every failure of the user's input is one line on
stderr and exit code 2; nothing is half-written (outputs go to a temporary name and are renamed), and every
output is checked (its folder exists and is writable, the name is not a directory) before any planning.
Files the command writes get the user's umask. Ctrl-C ends a command with exit code 130, SIGTERM with 143,
both after the same cleanup.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sqlite3
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from planner.defaults import DEFAULT_PLANNER

__all__ = ["main"]

EXIT_USAGE = 2


class UsageError(Exception):
    """A bad command line or input file; the message is one line."""


class Terminated(KeyboardInterrupt):
    """SIGTERM (``timeout``, ``kill``), handled like Ctrl-C so that nothing is left half-written."""


def _on_sigterm(signum, frame) -> None:
    raise Terminated


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2, no usage dump
        command = self.prog.partition(" ")[2]  # "plan" for "costaware plan"; "" for the top level
        raise UsageError(f"{command}: {message}" if command else message)


# ------------------------------------------------------------------------------------------- argument types
def _int_at_least(low: int) -> Callable[[str], int]:
    """An argparse type: an integer >= ``low``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {value}")
        return value

    return parse


_nonneg_int, _pos_int = _int_at_least(0), _int_at_least(1)


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"expected a positive finite number of seconds, got {text!r}")
    return value


def _name(text: str) -> str:
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a name, got an empty string")
    return text


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def check_output(path: str | Path, flag: str) -> Path:
    """Check, before any work, that ``path`` can be written: not a directory, in an existing writable folder.

    Raises UsageError (one line naming the flag and the path)."""
    path = Path(path)
    if path.is_dir():
        raise UsageError(f"{flag} {path}: is a directory; give a file name")
    if path.exists() and not path.is_file():
        raise UsageError(f"{flag} {path}: exists and is not a regular file")
    folder = path.parent if str(path.parent) else Path(".")
    check_folder(folder, flag, create=False, label=str(path))
    return path


def check_folder(folder: str | Path, flag: str, create: bool = True, label: str | None = None) -> Path:
    """Check that ``folder`` is a writable folder, or (if ``create``) that it can be made (its nearest
    existing parent is a writable folder; it is made when written to). Raises UsageError naming ``flag``
    and ``label`` (default: the folder)."""
    folder = Path(folder)
    flag = f"{flag} {label or folder}"
    if folder.exists() and not folder.is_dir():
        raise UsageError(f"{flag}: {folder} is not a folder")
    probe_in = folder
    if not folder.exists():
        if not create:
            raise UsageError(f"{flag}: the folder {folder} does not exist")
        probe_in = folder.absolute().parent
        while not probe_in.exists():
            probe_in = probe_in.parent
        if not probe_in.is_dir():
            raise UsageError(f"{flag}: cannot create the folder: {probe_in} is not a folder")
    try:  # the real test (permissions, read-only file systems, root): create and remove a file
        fd, probe = tempfile.mkstemp(dir=probe_in, prefix=".costaware-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        what = f"write in the folder {folder}" if probe_in == folder else f"create the folder in {probe_in}"
        raise UsageError(f"{flag}: cannot {what}: {exc.strerror}") from None
    return folder


def atomic_write(path: str | Path, write: Callable[[Any], None], mode: str = "w", flag: str = "--out") -> Path:
    """Write a file through ``write(fh)`` to a temporary name in the same folder, then rename it.

    A failure or Ctrl-C leaves no file under the final name and no temporary file. The file gets the user's
    umask (as if created by ``open``). Raises UsageError if the path or its folder is unusable.
    """
    path = check_output(path, flag)
    folder = path.parent if str(path.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{path.name}.", suffix=".part")
    except OSError as exc:
        raise UsageError(f"{flag} {path}: cannot write in {folder}: {exc.strerror}") from None
    try:
        with os.fdopen(fd, mode) as fh:
            write(fh)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp creates 0600
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise UsageError(f"{flag} {path}: cannot write: {exc.strerror}") from None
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

    from planner.export import scenario_arrays

    sc = _load(args.name)
    check_output(args.out, "--out")
    arrays = scenario_arrays(sc)
    out = Path(args.out)
    atomic_write(out, lambda fh: np.savez(fh, **arrays), mode="wb")
    ny, nx = arrays["grid"].shape
    print(f"wrote {out}: grid {nx} x {ny} nodes ({int(arrays['free'].sum())} free), "
          f"{len(arrays['obstacles'])} circles, {len(arrays['rectangles'])} rectangles")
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


def _make_planner(name: str, params: dict[str, Any], from_flag: bool = True):
    from planner.planners import make_planner
    from planner.planners.base import ParamError

    try:
        return make_planner(name, **params)
    except ParamError as exc:
        if exc.param is None:
            raise UsageError(f"--planner: {exc}" if from_flag else str(exc)) from None
        raise UsageError(f"--param {exc.param}: planner {name}: {exc.problem}") from None


def _budget_args(args: argparse.Namespace, sc) -> tuple[float | None, int | None]:
    """The budget: the flags (validated by their argparse types), else the scenario's (validated on load)."""
    deadline, runs = args.deadline, args.runs
    if deadline is not None and runs is not None:
        raise UsageError("--deadline and --runs are exclusive: give one budget")
    if deadline is None and runs is None:
        deadline = sc.planner.get("deadline_s")
        runs = sc.planner.get("runs")
        if runs is not None:
            deadline = None
    return deadline, runs


def _prepare_plan(args: argparse.Namespace, sc):
    """Everything about planning that can be checked before it starts: the planner and its parameters, the
    budget, and the sizes the planner implies on this scenario. Returns (name, seed, planner, budget)."""
    from planner.limits import planner_estimates

    from_flag = args.planner is not None
    name = args.planner if from_flag else (sc.planner.get("name") or DEFAULT_PLANNER)
    seed = args.seed if args.seed is not None else int(sc.planner.get("seed", 0))
    planner = _make_planner(name, _parse_assignments(args.param, "--param"), from_flag)
    budget = _budget_args(args, sc)
    sc.check_sizes(planner_estimates(planner, sc.workspace.extent, sc.car))
    return name, seed, planner, budget


def _plan(args: argparse.Namespace, sc, prepared=None):
    """Run the deadline protocol for the chosen planner; returns (planner name, seed, protocol result)."""
    import numpy as np

    from planner.protocol import run_until

    name, seed, planner, (deadline, runs) = prepared or _prepare_plan(args, sc)
    # The problem's inputs are built before the deadline's clock starts: the cost map and the feasibility
    # grid (built on first use) can take long on a large workspace, and are not planning time.
    sc.world.is_free_xy(np.array([sc.start[0]]), np.array([sc.start[1]]))
    sc.objective.running_cost_xy(np.array([sc.start[0]]), np.array([sc.start[1]]))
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
    prepared = _prepare_plan(args, sc)
    for flag, path in (("--out", args.out), ("--rrd", args.rrd)):  # before the planning deadline, not after
        if path:
            check_output(path, flag)
    name, seed, proto = _plan(args, sc, prepared)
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
            raise UsageError(f"--perturb {key}: expected a number, got {value!r}")
    if not values:
        return None
    try:
        return Perturbation(**{k: float(v) for k, v in values.items()}, rng=np.random.default_rng(seed))
    except ValueError as exc:
        raise UsageError(f"--perturb {exc}") from None


def _check_robot_fits(sc, perturbation) -> None:
    """The (perturbed) robot must start inside the workspace and fit in the soft-obstacle zone (the arena
    refuses a footprint wider than the zone); checked before planning."""
    from sim.execution.arena import check_zone_radius, robot_params, robot_spec

    if perturbation is not None:
        x, y = sc.start[0] + perturbation.offset_x_m, sc.start[1] + perturbation.offset_y_m
        if not sc.workspace.contains_xy(x, y):
            raise UsageError(f"--perturb offset_x_m/offset_y_m: the robot would start at ({x:g}, {y:g}), outside "
                             f"the workspace {sc.workspace.extent}")
    scale = 1.0 + (perturbation.wheel_radius_mismatch if perturbation else 0.0)
    payload = perturbation.payload_kg if perturbation else 0.0
    footprint = robot_params(robot_spec(wheel_radius_scale=scale, payload_kg=payload).compile()).footprint_radius_m
    try:
        check_zone_radius(sc.world, footprint)
    except ValueError as exc:
        where = "--perturb wheel_radius_mismatch" if scale != 1.0 else f"{sc.source}: zone.radius"
        raise UsageError(f"{where}: {exc}") from None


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
        cause = ("the file was edited after planning" if plan.scenario_digest else
                 "the plan was made for another cost map, or the file was edited after planning")
        raise UsageError(f"{path}: J: the file says {plan.cost:.6g} but its controls cost {result.cost:.6g} on "
                         f"{sc.name}: {cause}")
    return plan.planner, plan.seed, result, None


def _sim_outputs(args: argparse.Namespace) -> None:
    """Check where the recordings go, before any planning."""
    if args.no_rrd:
        return
    if args.rrd and not args.all:
        check_output(args.rrd, "--rrd")
    elif args.rrd:
        check_folder(args.rrd, "--rrd")
    else:
        check_folder(args.logs_dir, "--logs-dir")


def _sim_one(args: argparse.Namespace, scenario_name: str) -> dict[str, Any]:
    from sim.execution.run import sim_summary, simulate

    sc = _load(scenario_name)
    if args.plan:
        name, seed, best, proto = _plan_from_file(args.plan, sc)
    else:
        prepared = _prepare_plan(args, sc)
    seed_for_noise = (prepared[1] if not args.plan else seed) or 0
    perturbation = _perturbation(args.perturb, seed_for_noise)  # checked before planning
    _check_robot_fits(sc, perturbation)
    if not args.plan:
        name, seed, proto = _plan(args, sc, prepared)
        best = proto.best
        if best is None:
            raise NoPlanError(f"{sc.name}: {name} found no successful run in {proto.totals['runs']} runs; "
                              "nothing to simulate")
    sim = simulate(sc, best.controls, mode="open" if args.open_loop else "closed", perturbation=perturbation)
    summary = sim_summary(sc, name, seed, best.cost, sim)
    if not args.no_rrd:
        from sim.recording.record import default_recording_path

        explicit = bool(args.rrd and not args.all)
        if explicit:
            path = Path(args.rrd)
        else:
            folder = Path(args.rrd) if args.rrd else Path(args.logs_dir)
            try:
                folder.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise UsageError(f"{folder}: cannot create the log folder: {exc.strerror}") from None
            path = default_recording_path(sc.name, name, seed_for_noise, folder)
        t0 = time.perf_counter()
        params = vars_jsonable(args) | {"planner": name, "seed": seed, "scenario": sc.name}
        # a generated name never replaces an existing recording (two runs started together get two files)
        summary["recording"] = str(_record(path, sc, plan=best, protocol=proto, sim=sim, summary=summary,
                                           running_cost=sc.objective.running_cost, params=params,
                                           exclusive=not explicit))
        summary["recording_write_s"] = time.perf_counter() - t0
    return summary


def _record(path, scenario, **kwargs) -> Path:
    from sim.recording.record import RecordingWriteError, write_recording

    try:
        return write_recording(path, scenario, **kwargs)
    except RecordingWriteError as exc:
        raise UsageError(str(exc)) from None
    except (OSError, RuntimeError) as exc:  # e.g. a full disk stops rerun's file writer (nothing is left)
        reason = getattr(exc, "strerror", None) or (str(exc).splitlines() or [type(exc).__name__])[0]
        raise UsageError(f"{path}: cannot write the recording: {reason} (disk full?)") from None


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
    _sim_outputs(args)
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
    check_output(args.out, "--out")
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
        raise UsageError(f"{folder}: {'not a folder' if folder.exists() else 'no such folder'}")
    rows = list_recordings(folder)
    print(json.dumps(rows) if args.json else format_list(rows))
    return 0


def cmd_logs_show(args: argparse.Namespace) -> int:
    from planner.scenario import file_problem
    from sim.recording.logs import RecordingReadError, format_show, show_recording

    problem = file_problem(args.file)
    if problem:
        raise UsageError(f"{args.file}: {problem}")
    try:
        info = show_recording(args.file)
    except RecordingReadError as exc:
        raise UsageError(str(exc)) from None
    print(json.dumps(info) if args.json else format_show(info))
    return 0


def cmd_logs_plot(args: argparse.Namespace) -> int:
    from sim.recording.logs import RecordingReadError
    from sim.recording.plot import PLOT_FORMATS, PlotError, plot_recording

    out = Path(args.out)
    fmt = out.suffix.lower().lstrip(".")
    if fmt not in PLOT_FORMATS:
        raise UsageError(f"--out {out}: unknown picture format {out.suffix or '(none)'!r} "
                         f"(use .{', .'.join(PLOT_FORMATS)})")
    if out.is_dir():
        raise UsageError(f"--out {out}: is a folder, expected a file name")
    try:
        fig = plot_recording(args.file)
        atomic_write(out, lambda fh: fig.savefig(fh, format=fmt), mode="wb")
    except (RecordingReadError, PlotError) as exc:
        raise UsageError(str(exc)) from None
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot write the picture: {exc.strerror or exc}") from None
    print(f"wrote {out}")
    return 0

# ------------------------------------------------------------------------------------------- reference
def cmd_reference(args: argparse.Namespace) -> int:
    from planner.limits import reference_estimates
    from planner.reference import reference_report

    sc = _load(args.scenario)
    sc.check_sizes(reference_estimates(sc.workspace.extent))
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
    parts = [x.strip() for x in text.split(",")]
    if any(not x for x in parts):
        raise UsageError(f"{flag}: expected a comma-separated list without empty items, got {text!r}")
    try:
        return [cast(x) for x in parts]
    except (ValueError, argparse.ArgumentTypeError) as exc:
        raise UsageError(f"{flag}: {exc}") from None


def cmd_bench_paper(args: argparse.Namespace) -> int:
    from sim.app.bench.sweep import PAPER_DEADLINES, PAPER_PLANNERS, ResultsFileError, bench_paper

    if args.deadlines is not None and args.runs is not None:
        raise UsageError("--deadlines and --runs are exclusive")
    if args.workers is not None and args.scheduler is not None:
        raise UsageError("--workers and --scheduler are exclusive")
    deadlines = _csv(args.deadlines, "--deadlines", _seconds) or list(PAPER_DEADLINES)
    out = args.out or f"results/{args.set}"
    check_folder(out, "--out")
    try:
        summary = bench_paper(out, scenarios=_csv(args.scenarios, "--scenarios"), scenario_set=args.set,
                              planners=_csv(args.planners, "--planners") or list(PAPER_PLANNERS),
                              deadlines=deadlines, runs=args.runs, trials=args.trials, workers=args.workers,
                              scheduler=args.scheduler, resume=args.resume, base_seed=args.seed,
                              simulate=not args.no_sim, reference=not args.no_reference,
                              progress=sys.stderr.isatty())
    except (ValueError, FileExistsError, ResultsFileError) as exc:
        raise UsageError(str(exc)) from None
    print(f"sweep: {summary['ran']} tasks run, {summary['skipped']} already done, {len(summary['errors'])} errors, "
          f"{summary['wall_s']:.1f} s; results in {Path(out) / 'results.sqlite'}")
    for err in summary["errors"]:
        print(f"  error: {err}", file=sys.stderr)
    print(f"next: costaware bench report {out}")
    return 0 if not summary["errors"] else 1


def cmd_bench_report(args: argparse.Namespace) -> int:
    import shutil

    from sim.app.bench.ompl_export import export_ompl
    from sim.app.bench.report import bench_report
    from sim.app.bench.sweep import RESULTS_NAME, ResultsFileError, check_results

    folder = Path(args.dir)
    if not folder.is_dir():
        raise UsageError(f"{folder}: {'not a folder' if folder.exists() else 'no such folder'}")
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
        mask = _umask()
        for src in sorted(stage.rglob("*")):
            dst = folder / src.relative_to(stage)
            if src.is_dir():
                dst.mkdir(exist_ok=True)
            else:
                os.chmod(src, 0o666 & ~mask)
                os.replace(src, dst)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    print(f"wrote {folder / 'report.md'} and {len(made.get('figures', []))} figures; OMPL benchmark files in "
          f"{folder / 'ompl'} ({len(ompl.get('logs', []))} logs + benchmark.db)")
    return 0


def cmd_bench_anytime(args: argparse.Namespace) -> int:
    from planner.planners import planner_names
    from planner.scenario import builtin_scenarios, scenario_sets
    from sim.app.bench.anytime import BUDGETS, DEFAULT_PLANNERS, bench_anytime, make_report

    if args.report_only:
        if not (Path(args.out) / "results.jsonl").is_file():
            raise UsageError(f"--out {args.out}: no results.jsonl to report")
        made = make_report(args.out)
        print(f"wrote {made['table']} and {len(made['plots'])} plots ({made['rows']} rows)")
        return 0
    budgets = _csv(args.budgets, "--budgets", float) or list(BUDGETS)
    if any(not (0 < b < 3600) for b in budgets):
        raise UsageError(f"--budgets: expected seconds in (0, 3600), got {args.budgets}")
    check_folder(args.out, "--out")
    if args.scenarios:
        scenarios = _csv(args.scenarios, "--scenarios")
    elif args.set:
        scenarios = scenario_sets().get(args.set)
        if not scenarios:
            raise UsageError(f"--set: no built-in set named {args.set!r}")
    else:
        scenarios = list(builtin_scenarios())
    for name in scenarios:
        _load(name)  # a bad name or file: one line, exit 2
    known = set(planner_names())
    planners = _csv(args.planners, "--planners") or [p for p in DEFAULT_PLANNERS if p in known]
    unknown = [p for p in planners if p not in known]
    if unknown:
        raise UsageError(f"--planners: unknown planner {unknown[0]!r} (known: {', '.join(sorted(known))})")
    try:
        summary = bench_anytime(args.out, scenarios, planners, budgets, range(args.seed, args.seed + args.seeds),
                                workers=args.workers, resume=args.resume,
                                progress=lambda msg: print(msg, file=sys.stderr, flush=True))
    except (ValueError, FileExistsError) as exc:
        raise UsageError(str(exc)) from None
    print(f"anytime: {summary['ran']} tasks run, {summary['skipped']} already done, {len(summary['errors'])} "
          f"errors, {summary['wall_s']:.1f} s; {summary.get('table')}")
    for err in summary["errors"]:
        print(f"  error: {err}", file=sys.stderr)
    return 0 if not summary["errors"] else 1


# ------------------------------------------------------------------------------------------- cache
def cmd_cache_list(args: argparse.Namespace) -> int:
    from planner.mapsource import cache_dir, cache_entries, cache_policy

    rows = cache_entries()
    max_entry, max_total = cache_policy()
    if args.json:
        print(json.dumps({"dir": str(cache_dir()), "max_entry_bytes": max_entry, "max_total_bytes": max_total,
                          "entries": rows}))
        return 0
    total = sum(r["size_bytes"] for r in rows)
    print(f"{cache_dir()}: {len(rows)} cost maps, {total / 1e6:.1f} MB (limits: {max_entry / 1e6:g} MB per map, "
          f"{max_total / 1e6:g} MB in all)")
    for r in rows:
        used = time.strftime("%Y-%m-%d %H:%M", time.localtime(r["last_used"]))
        print(f"  {r['size_bytes'] / 1e6:8.1f} MB  {used}  {Path(r['path']).name}  {r['describes'] or ''}")
    return 0


def cmd_cache_clear(args: argparse.Namespace) -> int:
    from planner.mapsource import cache_dir, clear_cache

    n, freed = clear_cache()
    print(f"{cache_dir()}: removed {n} files, {freed / 1e6:.1f} MB")
    return 0


# ------------------------------------------------------------------------------------------- main
def _add_plan_options(a: argparse.ArgumentParser) -> None:
    a.add_argument("--planner", type=_name, help=f"planner name (default: the scenario's, else {DEFAULT_PLANNER})")
    a.add_argument("--deadline", type=_seconds, help="deadline protocol: restart runs until this many seconds")
    a.add_argument("--runs", type=_pos_int, help="reproducible budget: exactly this many runs")
    a.add_argument("--seed", type=_nonneg_int, help="trial seed, an integer >= 0 (default: the scenario's, else 0)")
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

    text = ("plan (or read a plan) and execute it on the MuJoCo robot, headless; "
            "'costaware sim model SCENARIO --out arena.xml' writes the arena MJCF")
    a = sub.add_parser("sim", help=text, description=text[0].upper() + text[1:] + ".")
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

    a = sub.add_parser("cache", help="list or clear the cost-map cache")
    cs = a.add_subparsers(dest="action", required=True, parser_class=_Parser)
    c = cs.add_parser("list", help="cached maps, their sizes and last use, and the cache policy")
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=cmd_cache_list)
    c = cs.add_parser("clear", help="remove every cached map")
    c.set_defaults(func=cmd_cache_clear)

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
    a = lgs.add_parser("plot", help="a picture of one recording (map, tree, paths, tracking error), no viewer")
    a.add_argument("file")
    a.add_argument("--out", required=True, help="picture to write (.png, .pdf or .svg)")
    a.set_defaults(func=cmd_logs_plot)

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
    a.add_argument("--deadlines", help="comma-separated deadlines in s (default: 1,2,5,10,20)")
    a.add_argument("--runs", type=_pos_int,
                   help="a fixed number of runs per trial instead of deadlines (reproducible)")
    a.add_argument("--trials", type=_pos_int, default=10)
    a.add_argument("--seed", type=_nonneg_int, default=0, help="base seed of the trial seeds (an integer >= 0)")
    a.add_argument("--workers", type=_pos_int, help="local processes (default: the number of cores)")
    a.add_argument("--scheduler", help="a Dask distributed scheduler, tcp://HOST:PORT")
    a.add_argument("--out", help="results folder (default: results/<set>)")
    a.add_argument("--resume", action="store_true", help="skip what the results file already holds")
    a.add_argument("--no-sim", action="store_true", help="do not execute the best plans in MuJoCo")
    a.add_argument("--no-reference", action="store_true", help="do not compute the lower bound and lattice")
    a.set_defaults(func=cmd_bench_paper)
    a = bs.add_parser("report", help="Markdown tables and PNG figures of a sweep, plus OMPL benchmark files")
    a.add_argument("dir")
    a.set_defaults(func=cmd_bench_report)
    a = bs.add_parser("anytime", help="J / lower bound per planner, scenario and budget over seeds (table, plots)")
    a.add_argument("--scenarios", help="comma-separated scenario names or TOML paths (default: every built-in)")
    a.add_argument("--set", help="a built-in scenario set instead of --scenarios")
    a.add_argument("--planners", help="comma-separated registered planners (default: the anytime and refined "
                   "planners and every OMPL peer)")
    a.add_argument("--budgets", help="comma-separated budgets in s (default: 0.5,1,2,5,10)")
    a.add_argument("--seeds", type=_pos_int, default=5, help="number of trial seeds (default: 5)")
    a.add_argument("--seed", type=_nonneg_int, default=0, help="first trial seed (default: 0)")
    a.add_argument("--workers", type=_pos_int, default=1, help="worker processes (default: 1)")
    a.add_argument("--out", default="results/anytime", help="results folder (default: results/anytime)")
    a.add_argument("--resume", action="store_true", help="skip the tasks the results file already holds")
    a.add_argument("--report-only", action="store_true", help="only rewrite the table and plots from --out")
    a.set_defaults(func=cmd_bench_anytime)
    return p


def build_sim_model_parser() -> argparse.ArgumentParser:
    """``costaware sim model``: a sub-action of ``sim``, whose first positional (the scenario) is free, so it
    is parsed on its own (and listed in ``costaware sim --help``)."""
    a = _Parser(prog="costaware sim model", description="Write the arena MJCF of a scenario (robot, floor, "
                "walls, one geom per obstacle), for MuJoCo's viewer.")
    a.add_argument("scenario")
    a.add_argument("--out", required=True)
    a.set_defaults(func=cmd_sim_model)
    return a


def main(argv: Sequence[str] | None = None) -> int:
    from planner.mapsource import CacheConfigError
    from planner.scenario import ScenarioError

    console = argv is None  # run as the costaware command, not called from Python
    if console and threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _on_sigterm)
    if console:  # rerun's Rust logger would add its own lines for failures reported here in one (RUST_LOG=warn)
        os.environ.setdefault("RUST_LOG", "off")
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if argv[:2] == ["sim", "model"]:
            args = build_sim_model_parser().parse_args(argv[2:])
        else:
            args = build_parser().parse_args(argv)
        return args.func(args)
    except (UsageError, ScenarioError, CacheConfigError) as exc:
        print(f"costaware: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except NoPlanError as exc:
        print(f"costaware: {exc}", file=sys.stderr)
        return 1
    except MemoryError as exc:
        print(f"costaware: out of memory{': ' + str(exc) if str(exc) else ''} (see the [limits] table of the "
              "README)", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:
        return _interrupted(exc, console)
    except SystemError as exc:
        # A signal that arrives while a compiled (numba) function runs surfaces as a SystemError ("returned a
        # result with an exception set") whose cause is the KeyboardInterrupt / Terminated the handler raised.
        cause: BaseException | None = exc
        while cause is not None and not isinstance(cause, KeyboardInterrupt):
            cause = cause.__cause__ or cause.__context__
        if cause is None:
            raise
        return _interrupted(cause, console)


def _interrupted(exc: KeyboardInterrupt, console: bool) -> int:
    """Ctrl-C (exit 130) or SIGTERM (143), after the cleanup the unwinding did: one line on stderr."""
    terminated = isinstance(exc, Terminated)
    print(f"costaware: {'terminated' if terminated else 'interrupted'}", file=sys.stderr)
    code = 128 + (signal.SIGTERM if terminated else signal.SIGINT)
    if console:  # everything is cleaned up by now; skip the interpreter's slow teardown of big modules
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


if __name__ == "__main__":
    sys.exit(main())
