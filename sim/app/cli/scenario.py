"""``costaware scenario``: list the built-in scenarios, print one as TOML, validate a file (building its cost
map), and export the raster form other planners read."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from sim.app.cli.args import Parser, add_quiet, load_scenario
from sim.app.cli.errors import UsageError
from sim.app.cli.files import atomic_write, check_output

__all__ = ["cmd_scenario_export", "cmd_scenario_list", "cmd_scenario_show", "cmd_scenario_validate", "register"]


def register(sub: argparse._SubParsersAction) -> None:
    sc = sub.add_parser("scenario", help="list, show, validate and export scenarios")
    scs = sc.add_subparsers(dest="action", required=True, parser_class=Parser)
    a = scs.add_parser("list", help="list the built-in scenarios")
    a.add_argument("--json", action="store_true")
    a.add_argument("--set", help="only this set (paper, smooth, terrain)")
    a.set_defaults(func=cmd_scenario_list)
    a = scs.add_parser("show", help="print a scenario as a complete TOML file")
    a.add_argument("name", help="built-in name or path to a TOML file")
    a.set_defaults(func=cmd_scenario_show)
    a = scs.add_parser("validate", help="validate a scenario file (and build its cost map)")
    a.add_argument("file")
    add_quiet(a)
    a.set_defaults(func=cmd_scenario_validate)
    a = scs.add_parser("export", help="export the raster form (.npz) other planners can read")
    a.add_argument("name")
    a.add_argument("--out", required=True)
    add_quiet(a)
    a.set_defaults(func=cmd_scenario_export)


def cmd_scenario_list(args: argparse.Namespace) -> int:
    from planner.model.scenario import DEFAULT_SCENARIO, builtin_scenarios

    rows = []
    for name in builtin_scenarios():
        sc = load_scenario(name)
        rows.append(
            {
                "name": name,
                "set": builtin_scenarios()[name].parent.name,
                "default": name == DEFAULT_SCENARIO,
                "obstacles": len(sc.world.obstacles),
                "start": list(sc.start),
                "goal": list(sc.goal),
                "costmap": sc.costmap_spec.source,
                "length_scale2": sc.costmap_spec.length_scale2,
                "description": sc.description,
            }
        )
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
    print(load_scenario(args.name).to_toml(), end="")
    return 0


def cmd_scenario_validate(args: argparse.Namespace) -> int:
    sc = load_scenario(args.file)
    cmap = sc.costmap  # building the map checks the data files too
    lo, hi = cmap.value_range
    print(
        f"{args.file}: ok: {sc.name}, {len(sc.world.obstacles)} obstacles, cost map {cmap.nx} x {cmap.ny} "
        f"nodes at {cmap.hx:.3g} m, values [{lo:.3g}, {hi:.3g}]"
    )
    return 0


def cmd_scenario_export(args: argparse.Namespace) -> int:
    import numpy as np

    from planner.export import scenario_arrays

    sc = load_scenario(args.name)
    check_output(args.out, "--out")
    arrays = scenario_arrays(sc)
    out = Path(args.out)
    atomic_write(out, lambda fh: np.savez(fh, **arrays), mode="wb")
    ny, nx = arrays["grid"].shape
    print(
        f"wrote {out}: grid {nx} x {ny} nodes ({int(arrays['free'].sum())} free), "
        f"{len(arrays['obstacles'])} circles, {len(arrays['rectangles'])} rectangles"
    )
    return 0
