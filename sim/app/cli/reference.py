"""``costaware reference``: the heading-free fast-marching lower bound on J (an estimate with its resolution
error), the lattice A* near-optimal plan, and the heading-aware HJB reference with its convergence study
and feedback plan (:func:`planner.bounds.reference_report`), and the gaps between them."""

from __future__ import annotations

import argparse
import json
import math

from sim.app.cli.args import add_quiet, comma_list, load_scenario
from sim.app.cli.errors import UsageError

__all__ = ["cmd_reference", "register"]


def register(sub: argparse._SubParsersAction) -> None:
    a = sub.add_parser(
        "reference",
        help="fast-marching lower bound, lattice A* near-optimal reference and the heading-aware HJB reference",
    )
    a.add_argument("scenario")
    a.add_argument(
        "--heading",
        metavar="H,H,...",
        help="grid spacings (m, coarse to fine) of the heading-aware value's convergence study "
        "(default: 0.2,0.1,0.05; minutes on a 90 m field)",
    )
    a.add_argument("--no-heading", action="store_true", help="leave out the heading-aware reference")
    a.add_argument(
        "--no-lattice",
        action="store_true",
        help="leave out the lattice A* reference (the bound alone, e.g. on a 1 km field, where its table is too large)",
    )
    a.add_argument("--json", action="store_true")
    a.add_argument("--verbose", action="store_true", help="with --json: include the controls and search counters")
    add_quiet(a)
    a.needs("--verbose", "--json", why="it adds to the JSON")
    a.exclusive("--heading", "--no-heading", why="the heading-aware study runs on the given grids or not at all")
    a.set_defaults(func=cmd_reference)


def _resolutions(text: str) -> tuple[float, ...]:
    """--heading: positive spacings (m), each half the one before (the extrapolation's refinement ratio)."""
    values = comma_list(text, "--heading", float) or []
    if any(not (math.isfinite(v) and v > 0) for v in values):
        raise UsageError(f"--heading: expected positive grid spacings in m, got {text!r}")
    if any(abs(a / b - 2.0) > 1e-9 for a, b in zip(values[:-1], values[1:], strict=False)):
        raise UsageError(f"--heading: expected spacings from coarse to fine, each half the one before, got {text!r}")
    return tuple(values)


def cmd_reference(args: argparse.Namespace) -> int:
    from planner.bounds import reference_estimates, reference_report
    from planner.heading import HEADING_RESOLUTIONS_M, heading_estimates
    from planner.model.scenario import ScenarioError

    heading = None if args.no_heading else _resolutions(args.heading) if args.heading else HEADING_RESOLUTIONS_M
    sc = load_scenario(args.scenario)
    lattice = not args.no_lattice
    estimates = reference_estimates(sc.workspace.extent, lattice=False)
    if heading:
        estimates += heading_estimates(sc, heading[-1])
    sc.check_sizes(estimates)
    if lattice:
        try:
            sc.check_sizes(reference_estimates(sc.workspace.extent)[1:])
        except ScenarioError as exc:
            raise ScenarioError(
                exc.source, exc.key, f"{exc.problem}; or leave the lattice out (--no-lattice)"
            ) from None
    rep = reference_report(sc, quiet=not args.verbose, heading_resolutions=heading, lattice=lattice)
    if args.json:
        print(json.dumps(rep))
        return 0
    lb, ref = rep["lower_bound"], rep["reference"]
    values = ", ".join(f"{v:.4f} at {r:g} m" for v, r in zip(lb["values"], lb["resolutions_m"], strict=True))
    print(f"scenario       {rep['scenario']}")
    print(
        f"lower bound    {values}  ->  {lb['chosen']:.4f} +- {lb['error']:.4f} (heading-free, an estimate: "
        f"{lb['rule']}), {lb['wall_time_s']:.2f} s"
    )
    if lb["band"]:
        b = lb["band"]
        print(
            f"               solved on a band of {100 * b['share']:.1f} % of the field: the routes within "
            f"{100 * b['slack']:g} % of {b['coarse_value']:.4f}, the whole field at {b['coarse_resolution_m']:g} m"
        )
    hd = rep.get("heading_aware")
    if hd:
        values = ", ".join(f"{v:.4f} at {r:g} m" for v, r in zip(hd["values"], hd["resolutions_m"], strict=True))
        order = (
            f"Richardson, order {hd['observed_order']:.2f}"
            if hd["observed_order"] is not None
            else "the finest value, its last change"
        )
        error = (
            f"+- {hd['error']:.4f} ({100 * hd['relative_error']:.3f} %, {order})"
            if hd["error"] is not None
            else "(one grid: no error estimate)"
        )
        print(f"heading-aware  {values}  ->  {hd['extrapolated']:.4f} {error}, {hd['wall_time_s']:.1f} s")
        if hd["plan_feasible"]:
            print(f"feedback plan  J {hd['plan_cost']:.4f}, feasible: an upper bound on the optimum")
        else:
            print("feedback plan  none reached the goal")
    if ref is None:
        print("reference      left out (--no-lattice)")
        return 0
    if ref["success"]:
        print(
            f"reference J    {ref['cost']:.4f}   mean cost {ref['mean_cost']:.5f}   length {ref['length_m']:.2f} m   "
            f"{ref['wall_time_s']:.2f} s"
        )
        print(f"gap            {rep['gap_percent']:.3f} % above the lower bound")
        if hd:
            pct = 100 * (hd["lattice_ratio"] - 1)
            side = "above" if pct >= 0 else "below"
            inside = hd["error"] is not None and abs(ref["cost"] - hd["extrapolated"]) <= hd["error"]
            note = " (within its stated error)" if inside else ""
            print(f"               {abs(pct):.3f} % {side} the heading-aware reference{note}")
        hf = rep.get("heading_free")
        if hf:
            print(f"start heading  {hf['heading_share_percent']:.3f} % of the gap is the forced start heading")
    else:
        print("reference      the lattice search found no path")
    return 0 if ref["success"] else 1
