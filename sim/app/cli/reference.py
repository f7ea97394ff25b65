"""``costaware reference``: the fast-marching lower bound on J and the lattice A* near-optimal plan of a
scenario (:func:`planner.bounds.reference_report`), and the gap between them."""

from __future__ import annotations

import argparse
import json

from sim.app.cli.args import add_quiet, load_scenario

__all__ = ["cmd_reference", "register"]


def register(sub: argparse._SubParsersAction) -> None:
    a = sub.add_parser("reference", help="fast-marching lower bound and lattice A* near-optimal reference")
    a.add_argument("scenario")
    a.add_argument("--json", action="store_true")
    a.add_argument("--verbose", action="store_true", help="with --json: include the controls and search counters")
    add_quiet(a)
    a.needs("--verbose", "--json", why="it adds to the JSON")
    a.set_defaults(func=cmd_reference)


def cmd_reference(args: argparse.Namespace) -> int:
    from planner.bounds import reference_estimates, reference_report

    sc = load_scenario(args.scenario)
    sc.check_sizes(reference_estimates(sc.workspace.extent))
    rep = reference_report(sc, quiet=not args.verbose)
    if args.json:
        print(json.dumps(rep))
        return 0
    lb, ref = rep["lower_bound"], rep["reference"]
    values = ", ".join(f"{v:.4f} at {r:g} m" for v, r in zip(lb["values"], lb["resolutions_m"], strict=True))
    print(f"scenario       {rep['scenario']}")
    print(f"lower bound    {values}  ->  {lb['chosen']:.4f} ({lb['rule']}), {lb['wall_time_s']:.2f} s")
    if ref["success"]:
        print(
            f"reference J    {ref['cost']:.4f}   mean cost {ref['mean_cost']:.5f}   length {ref['length_m']:.2f} m   "
            f"{ref['wall_time_s']:.2f} s"
        )
        print(f"gap            {rep['gap_percent']:.3f} % above the lower bound")
        hf = rep.get("heading_free")
        if hf:
            print(f"start heading  {hf['heading_share_percent']:.3f} % of the gap is the forced start heading")
    else:
        print("reference      the lattice search found no path")
    return 0 if ref["success"] else 1
