"""The ``costaware`` command line: parse, call, print. Every failure of the user's input is one line on
stderr and exit code 2; nothing is half-written (outputs go to a temporary name and are renamed).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

__all__ = ["main"]

EXIT_USAGE = 2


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


# ------------------------------------------------------------------------------------------- bench
def cmd_bench_perf(args: argparse.Namespace) -> int:
    from sim.bench.perf import run_perf

    print(json.dumps(run_perf(quick=args.quick), indent=2))
    return 0


# ------------------------------------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="costaware", description="Cost-aware motion planning (Suh & Oh), MuJoCo execution, "
                "Rerun recordings.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    sc = sub.add_parser("scenario", help="list, show, validate and export scenarios")
    scs = sc.add_subparsers(dest="action", required=True, parser_class=_Parser)
    a = scs.add_parser("list", help="list the built-in scenarios")
    a.add_argument("--json", action="store_true")
    a.add_argument("--set", help="only this set (paper, smooth)")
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

    b = sub.add_parser("bench", help="benchmarks")
    bs = b.add_subparsers(dest="action", required=True, parser_class=_Parser)
    a = bs.add_parser("perf", help="throughput and timing figures as JSON")
    a.add_argument("--quick", action="store_true", help="fewer repetitions (a smoke run)")
    a.set_defaults(func=cmd_bench_perf)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    from planner.scenario import ScenarioError

    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except (UsageError, ScenarioError) as exc:
        print(f"costaware: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("costaware: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
