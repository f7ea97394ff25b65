"""``costaware sim``: plan (or read a plan file) and execute the plan on the MuJoCo robot, headless, one
scenario or a whole set; print a table or JSON and write a recording. ``costaware sim model`` writes a
scenario's arena MJCF. The perturbation, the robot's fit in the workspace and the outputs are checked
before any planning."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from pathlib import Path
from typing import Any

from planner.util.progress import SILENT, task
from sim.app.cli.args import Parser, add_quiet, assignments, jsonable, load_scenario
from sim.app.cli.errors import NoPlanError, UsageError
from sim.app.cli.files import atomic_write, check_folder, check_output, record
from sim.app.cli.plan import add_plan_options, plan_setup

__all__ = ["cmd_sim", "cmd_sim_model", "model_parser", "register"]

LOGS_DIR = "logs"  # where recordings with generated names go
ALL_SET = "paper"  # the scenario set --all runs


def register(sub: argparse._SubParsersAction) -> None:
    text = (
        "plan (or read a plan) and execute it on the MuJoCo robot, headless; "
        "'costaware sim model SCENARIO --out arena.xml' writes the arena MJCF"
    )
    a = sub.add_parser("sim", help=text, description=text[0].upper() + text[1:] + ".")
    a.add_argument("scenario", nargs="?", help="built-in name or TOML path (default: the default scenario)")
    a.add_argument("--plan", help="execute this plan file instead of planning")
    add_plan_options(a)
    a.add_argument("--open-loop", action="store_true", help="feed-forward wheel speeds only (no tracking)")
    a.add_argument(
        "--perturb",
        action="append",
        metavar="KEY=VALUE",
        help="perturbation: offset_x_m, offset_y_m, offset_theta_rad, wheel_radius_mismatch, "
        "floor_friction_scale, actuator_noise_rad_s, payload_kg",
    )
    a.add_argument(
        "--sensing",
        choices=("ekf", "ideal"),
        help="how the controller knows the pose: ekf (default: encoders, gyro, RTK fixes, 20 ms latency) or ideal "
        "(the true pose)",
    )
    a.add_argument(
        "--sense",
        action="append",
        metavar="KEY=VALUE",
        help="sensing parameter (sim.execution.sensing.Sensing): encoder_cpr, encoder_noise_counts, gyro_noise_rad_s, "
        "gyro_bias_rad_s, fix_rate_hz, fix_noise_m, fix_dropout, latency_s, initial_position_std_m, "
        "initial_heading_std_rad, seed",
    )
    a.add_argument("--json", action="store_true", help="print the summary as JSON")
    a.add_argument("--rrd", help="recording path (with --all: the folder for the recordings)")
    a.add_argument("--no-rrd", action="store_true", help="do not write a recording")
    add_quiet(a)
    a.add_argument("--logs-dir", help=f"folder for recordings with generated names (default: {LOGS_DIR})")
    a.add_argument("--all", action="store_true", help="run every scenario of --set in sequence")
    a.add_argument("--set", help=f"scenario set for --all (default: {ALL_SET})")
    a.exclusive(
        "--plan", "--planner", "--deadline", "--runs", "--seed", "--param", why="the plan file is executed as it is"
    )
    a.exclusive("--no-rrd", "--rrd", "--logs-dir", why="--no-rrd writes no recording")
    a.exclusive("--rrd", "--logs-dir", why="--rrd says where the recording goes")
    a.exclusive("--all", "scenario", "--plan", why="--all plans every scenario of --set")
    a.needs("--set", "--all", why="the set is what --all runs")
    a.set_defaults(func=cmd_sim)


def model_parser() -> argparse.ArgumentParser:
    """``costaware sim model``: a sub-action of ``sim``, whose first positional (the scenario) is free, so it
    is parsed on its own (and listed in ``costaware sim --help``)."""
    a = Parser(
        prog="costaware sim model",
        description="Write the arena MJCF of a scenario (robot, floor, "
        "walls, one geom per obstacle), for MuJoCo's viewer.",
    )
    a.add_argument("scenario")
    a.add_argument("--out", required=True)
    a.set_defaults(func=cmd_sim_model)
    return a


def _perturbation(items: list[str] | None, seed: int):
    import dataclasses

    import numpy as np

    from sim.execution.execute import Perturbation

    values = assignments(items, "--perturb")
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


def _sensing(mode: str | None, items: list[str] | None, seed: int):
    """The Sensing of --sensing and --sense KEY=VALUE (seed: the plan's, unless --sense seed=N)."""
    import dataclasses

    from sim.execution.sensing import Sensing

    values = assignments(items, "--sense")
    if values and mode == "ideal":
        raise UsageError(f"--sense {next(iter(values))}: has no effect with --sensing ideal (the true pose)")
    fields = {f.name for f in dataclasses.fields(Sensing) if f.name != "mode"}
    for key, value in values.items():
        if key not in fields:
            raise UsageError(f"--sense: unknown sensing parameter {key!r} (known: {', '.join(sorted(fields))})")
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise UsageError(f"--sense {key}: expected a number, got {value!r}")
    values.setdefault("seed", seed)
    try:
        return Sensing(mode=mode or "ekf", **values)
    except ValueError as exc:
        raise UsageError(f"--sense {exc}") from None


def _check_robot_fits(sc, perturbation) -> None:
    """The (perturbed) robot must start inside the workspace and fit in the soft-obstacle zone (the arena
    refuses a footprint wider than the zone); checked before planning."""
    from sim.execution.arena import check_zone_radius
    from sim.execution.robot import robot_params, robot_spec, scenario_robot

    if perturbation is not None:
        x, y = sc.start[0] + perturbation.offset_x_m, sc.start[1] + perturbation.offset_y_m
        if not sc.workspace.contains_xy(x, y):
            raise UsageError(
                f"--perturb offset_x_m/offset_y_m: the robot would start at ({x:g}, {y:g}), outside "
                f"the workspace {sc.workspace.extent}"
            )
    scale = 1.0 + (perturbation.wheel_radius_mismatch if perturbation else 0.0)
    payload = perturbation.payload_kg if perturbation else 0.0
    robot = scenario_robot(sc)
    footprint = robot_params(
        robot_spec(robot, wheel_radius_scale=scale, payload_kg=payload).compile(), "", robot
    ).footprint_radius_m
    try:
        check_zone_radius(sc.world, footprint)
    except ValueError as exc:
        where = "--perturb wheel_radius_mismatch" if scale != 1.0 else f"{sc.source}: zone.radius"
        raise UsageError(f"{where}: {exc}") from None


def _plan_from_file(path: str, sc):
    """Load a plan file, check it belongs to the scenario, and re-score it with the scenario's objective."""
    from planner.model.result import result_from_controls
    from planner.planfile import PlanFileError, check_plan_matches, load_plan

    try:
        plan = load_plan(path, sc.limits)
        check_plan_matches(plan, sc)
    except PlanFileError as exc:
        raise UsageError(str(exc)) from None
    result = result_from_controls(plan.planner, plan.params, sc, plan.u, stats=plan.stats)
    if abs(result.cost - plan.cost) > 1e-6 * max(1.0, abs(plan.cost)):
        cause = (
            "the file was edited after planning"
            if plan.scenario_digest
            else "the plan was made for another cost map, or the file was edited after planning"
        )
        raise UsageError(
            f"{path}: J: the file says {plan.cost:.6g} but its controls cost {result.cost:.6g} on {sc.name}: {cause}"
        )
    return plan.planner, plan.seed, result


def _sim_outputs(args: argparse.Namespace) -> None:
    """Check where the recordings go, before any planning."""
    if args.no_rrd:
        return
    if args.rrd and not args.all:
        check_output(args.rrd, "--rrd")
        return
    from planner.util.files import name_max
    from sim.recording.record import RECORDING_NAME_BYTES

    flag, folder = ("--rrd", args.rrd) if args.rrd else ("--logs-dir", args.logs_dir)
    check_folder(folder, flag)
    longest = name_max(folder)
    if longest < RECORDING_NAME_BYTES + 4:  # a generated name, and "-999" if it collides
        raise UsageError(
            f"{flag} {folder}: its file system allows names of {longest} bytes; recordings need "
            f"{RECORDING_NAME_BYTES + 4}"
        )


def _sim_one(args: argparse.Namespace, scenario_name: str) -> dict[str, Any]:
    from sim.execution.simulate import sim_summary, simulate

    sc = load_scenario(scenario_name)
    proto = setup = None
    if args.plan:
        name, seed, best = _plan_from_file(args.plan, sc)
    else:
        setup = plan_setup(args, sc)
        name, seed = setup.name, setup.seed
    seed_for_noise = seed or 0
    perturbation = _perturbation(args.perturb, seed_for_noise)  # checked before planning
    _check_robot_fits(sc, perturbation)
    sensing = _sensing(args.sensing, args.sense, seed_for_noise)
    if setup is not None:
        proto = setup.run()
        best = proto.best
        if best is None:
            raise NoPlanError(
                f"{sc.name}: {name} found no successful run in {proto.totals['runs']} runs; nothing to simulate"
            )
    sim = simulate(
        sc, best.controls, mode="open" if args.open_loop else "closed", perturbation=perturbation, sensing=sensing
    )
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
        params = jsonable(args) | {"planner": name, "seed": seed, "scenario": sc.name}
        # a generated name never replaces an existing recording (two runs started together get two files)
        summary["recording"] = str(
            record(
                path,
                sc,
                plan=best,
                protocol=proto,
                sim=sim,
                summary=summary,
                running_cost=sc.objective.running_cost,
                params=params,
                exclusive=not explicit,
            )
        )
        summary["recording_write_s"] = time.perf_counter() - t0
    return summary


def _sim_table(rows: list[dict[str, Any]]) -> str:
    head = (
        f"{'scenario':<20} {'planner':<22} {'goal':>4} {'coll':>4} {'J_plan':>9} {'J_sim':>9} {'dJ %':>6} "
        f"{'max err m':>9} {'rms m':>7} {'est max m':>9} {'E J':>8} {'RTF':>5}"
    )
    lines = [head]
    for r in rows:
        if "error" in r:
            lines.append(f"{r['scenario']:<20} {r.get('planner', ''):<22} {r['error']}")
            continue
        dj = 100 * r["J_rel_diff"] if r["J_rel_diff"] is not None else float("nan")
        lines.append(
            f"{r['scenario']:<20} {r['planner']:<22} {'yes' if r['reached_goal'] else 'NO':>4} "
            f"{'YES' if r['collided'] else 'no':>4} {r['J_plan']:>9.3f} {r['J_sim']:>9.3f} {dj:>6.2f} "
            f"{r['max_position_error_m']:>9.4f} {r['rms_position_error_m']:>7.4f} "
            f"{r.get('max_estimation_error_m', float('nan')):>9.4f} "
            f"{r.get('energy_j', float('nan')):>8.1f} {r['real_time_factor']:>5.0f}"
        )
    return "\n".join(lines)


def cmd_sim(args: argparse.Namespace) -> int:
    from planner.model.scenario import DEFAULT_SCENARIO, scenario_sets

    args.logs_dir = args.logs_dir or LOGS_DIR
    if args.all:
        args.set = args.set or ALL_SET
        sets = scenario_sets()
        if args.set not in sets:
            raise UsageError(f"--set: no built-in set named {args.set!r} (known: {', '.join(sets)})")
        names = sets[args.set]
    else:
        names = [args.scenario or DEFAULT_SCENARIO]
    _sim_outputs(args)
    rows = []
    # one bar for a set of scenarios; one scenario shows only the bars of its own work (a long map build)
    with task("sim --all", len(names), "scenarios") if args.all else contextlib.nullcontext(SILENT) as bar:
        for name in names:
            bar.describe(name)
            try:
                rows.append(_sim_one(args, name))
            except NoPlanError as exc:
                if not args.all:
                    print(f"costaware: {exc}", file=sys.stderr)
                    return 1
                rows.append({"scenario": name, "error": str(exc)})
            bar.update()
    if args.json:
        print(json.dumps(rows if args.all else rows[0]))
    elif args.all:
        print(_sim_table(rows))
    else:
        r = rows[0]
        print(_sim_table(rows))
        if r.get("collision"):
            c = r["collision"]
            print(
                f"collision  t = {c['time_s']:.2f} s at ({c['position_m'][0]:.2f}, {c['position_m'][1]:.2f}) m "
                f"with {c['geom']}"
            )
        if r.get("stalled"):
            x, y = r.get("stall_position_m") or (float("nan"), float("nan"))
            print(f"stall      t = {r['stall_time_s']:.2f} s at ({x:.2f}, {y:.2f}) m: too steep to climb")
        if r.get("diverged"):
            print(f"diverged   t = {r['diverge_time_s']:.2f} s: {r['diverge_reason']}: the run failed")
        if "recording" in r:
            print(f"recording  {r['recording']}")
    ok = all("error" not in r and r["reached_goal"] and not r["collided"] for r in rows)
    return 0 if ok else 1


def cmd_sim_model(args: argparse.Namespace) -> int:
    from sim.execution.arena import arena_xml

    sc = load_scenario(args.scenario)
    check_output(args.out, "--out")
    try:
        xml = arena_xml(sc.world, robot=sc.robot)
    except ValueError as exc:
        raise UsageError(f"{sc.source}: zone.radius: {exc}") from None
    atomic_write(args.out, lambda fh: fh.write(xml))
    print(f"wrote {args.out}: arena for {sc.name} ({len(sc.world.obstacles)} obstacle geoms)")
    return 0
