"""The yardstick: a lower bound on J by fast marching, and the lattice A* reference it is compared with.

T(start) of the cost-to-go field (:mod:`planner.methods.fields`) bounds every planner's J from below: any
feasible trajectory is a curve from the start to the goal disk, and its J only adds the part of its last
control period inside the disk. Reading T at the start of the field marched from the goal circle gives the
same number as marching from the start and taking the minimum over the disk (the eikonal is symmetric and a
curve must cross the circle to enter the disk). The bound ignores the start heading, so a plan forced to
turn first shows the turn as gap (:func:`reference_report` measures that share).

The zones enter the field as a node mask whose staircase boundary makes a geodesic hugging a zone slightly
longer, an O(h) overestimate. :func:`lower_bound_estimate` therefore solves at two resolutions and chooses:
``"converged"`` (finest value) when the map has no zones and both agree within ``tolerance``; otherwise
Richardson extrapolation with the mask's first order, 2 T(h/2) - T(h) (``"richardson-p1"``). A coarser
third solve gives the observed order as a diagnostic. The measurements behind the rule are in
docs/design/lower-bound.md.

Where the whole grid at the default spacings would be too large (a 1 km field at 0.05 m: 4e8 nodes), the
same solves run on a band (:func:`banded_bound_estimate`): full-grid fields at a coarse spacing pick the
points that routes within a slack of the coarse optimum pass through, and only those tiles are marched.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from planner.methods.band import band_from_fields, cost_to_go_on_band
from planner.methods.budget import Budget
from planner.methods.fields import CostToGo, cost_to_come, cost_to_go, fmm_estimate
from planner.model.scenario import load_scenario
from planner.planners.lattice import LatticeAStar, LatticeParams
from planner.util.progress import task
from planner.util.sizes import SizeEstimate, axis_nodes

__all__ = [
    "BAND_MAX_NODES",
    "BAND_SLACK",
    "BOUND_MAX_NODES",
    "BOUND_RESOLUTIONS_M",
    "BoundEstimate",
    "banded_bound_estimate",
    "bound_resolutions",
    "lower_bound",
    "lower_bound_estimate",
    "reference_estimates",
    "reference_report",
]

BOUND_RESOLUTIONS_M = (0.1, 0.05)  # m: the default estimate's (coarse, fine) solves; its check solve is at 0.2 m
BOUND_MAX_NODES = 2.6e7  # nodes of the finest default solve (1 km at 0.2 m: 2.5e7 nodes, about 2.4 GB)
BAND_SLACK = 0.01  # the banded estimate's band: routes within 1 % of the coarse value
BAND_MAX_NODES = 1e8  # nodes of the finest band solve (26 bytes a node: 2.6 GB)


def bound_resolutions(workspace: tuple[float, float, float, float]) -> tuple[float, float]:
    """The (coarse, fine) spacings (m) of full-grid solves over ``workspace``: :data:`BOUND_RESOLUTIONS_M`,
    both doubled until the fine grid has at most :data:`BOUND_MAX_NODES` nodes (every 90 m field keeps
    (0.1, 0.05) m, the default estimate's; a 1 km field gets (0.4, 0.2) m, where the default estimate solves
    at (0.1, 0.05) m on a band chosen by full-grid fields at 0.4 m)."""
    coarse, fine = BOUND_RESOLUTIONS_M
    xmin, xmax, ymin, ymax = workspace
    while axis_nodes(xmin, xmax, fine) * axis_nodes(ymin, ymax, fine) > BOUND_MAX_NODES:
        coarse, fine = 2.0 * coarse, 2.0 * fine
    return coarse, fine


def lower_bound(scenario, resolution: float, order: int = 2) -> float:
    """T(start) at one resolution (cost x s): the cost-weighted geodesic from the start to the goal disk."""
    field = cost_to_go(scenario, resolution, order)
    return float(field.at_xy(np.array(scenario.start[0]), np.array(scenario.start[1])))


@dataclass(frozen=True)
class BoundEstimate:
    """Lower bound at two resolutions (coarse, fine), the chosen value and the rule that chose it.

    ``observed_order``: log2 of the ratio of successive differences over (2h, h, h/2), a diagnostic of the
    convergence order (None when the differences are below round-off or not monotone). ``band``: None for
    full-grid solves; for solves on a band (:func:`banded_bound_estimate`) its slack, the full-grid coarse
    spacing (m) and value that chose it and the share of the finest grid's tiles it holds.
    """

    resolutions: tuple[float, float]
    values: tuple[float, float]
    wall_times_s: tuple[float, float]
    chosen: float
    rule: str
    relative_change: float
    check_resolution: float | None = None
    check_value: float | None = None
    observed_order: float | None = None
    band: dict[str, float] | None = None

    @property
    def error(self) -> float:
        """The estimate's stated resolution error (cost x s): its Richardson correction, or, when the finest
        value is chosen as converged, the last change between the two resolutions."""
        if self.rule == "converged":
            return abs(self.values[0] - self.values[1])
        return abs(self.values[1] - self.chosen)


def _choose(
    scenario,
    resolutions: tuple[float, float],
    values: tuple[float, float],
    wall_times_s: tuple[float, float],
    check_value: float | None,
    tolerance: float,
    band: dict[str, float] | None = None,
) -> BoundEstimate:
    """The estimate's rule (module docstring) over the values at (coarse, fine) and the check solve at twice
    the coarse spacing."""
    coarse, fine = resolutions
    t1, t2 = values
    rel = abs(t1 - t2) / abs(t2)
    observed = None
    if check_value is not None:
        d1, d2 = check_value - t1, t1 - t2
        if d1 * d2 > 0 and abs(d2) > 1e-9 * abs(t2) and abs(coarse / fine - 2.0) < 1e-9:
            observed = float(np.log2(d1 / d2))
    if not scenario.has_obstacles and rel <= tolerance:
        chosen, rule = t2, "converged"
    else:
        chosen, rule = t2 + (t2 - t1) / (coarse / fine - 1.0), "richardson-p1"
    return BoundEstimate(
        resolutions=(coarse, fine),
        values=(t1, t2),
        wall_times_s=wall_times_s,
        chosen=chosen,
        rule=rule,
        relative_change=rel,
        check_resolution=2 * coarse if check_value is not None else None,
        check_value=check_value,
        observed_order=observed,
        band=band,
    )


def lower_bound_estimate(
    scenario,
    resolutions: tuple[float, float] | None = None,
    tolerance: float = 1e-3,
    check: bool = True,
    order: int = 2,
) -> tuple[BoundEstimate, dict[float, CostToGo]]:
    """The lower bound at two resolutions and the chosen value (see the module docstring for the rule).

    Returns the estimate and the full-grid fields by resolution (for a heuristic). ``resolutions`` (m,
    coarse and fine) default to :data:`BOUND_RESOLUTIONS_M`, solved on the whole grid where it has at most
    :data:`BOUND_MAX_NODES` nodes and on a band of near-optimal routes elsewhere (a 1 km field:
    :func:`banded_bound_estimate`). ``check`` adds a solve at twice the coarse spacing for the observed order.
    """
    if resolutions is None:
        if bound_resolutions(scenario.workspace.extent) != BOUND_RESOLUTIONS_M:
            return banded_bound_estimate(scenario, tolerance=tolerance, check=check)
        resolutions = BOUND_RESOLUTIONS_M
    coarse, fine = resolutions
    if not fine < coarse:
        raise ValueError(f"resolutions: expected (coarse, fine) with fine < coarse, got {resolutions}")
    fields = [cost_to_go(scenario, h, order) for h in (coarse, fine)]
    sx, sy = np.array(scenario.start[0]), np.array(scenario.start[1])
    t1, t2 = (float(f.at_xy(sx, sy)) for f in fields)
    check_value = float(cost_to_go(scenario, 2 * coarse, order).at_xy(sx, sy)) if check else None
    est = _choose(
        scenario, (coarse, fine), (t1, t2), (fields[0].wall_time_s, fields[1].wall_time_s), check_value, tolerance
    )
    return est, {coarse: fields[0], fine: fields[1]}


def banded_bound_estimate(
    scenario,
    resolutions: tuple[float, float] = BOUND_RESOLUTIONS_M,
    coarse_resolution: float | None = None,
    slack: float = BAND_SLACK,
    tolerance: float = 1e-3,
    check: bool = True,
    tile: int = 64,
) -> tuple[BoundEstimate, dict[float, CostToGo]]:
    """The lower-bound estimate with its fine solves on a band (:mod:`planner.methods.band`).

    Full-grid cost-to-come and cost-to-go at ``coarse_resolution`` (m; default the coarse spacing of
    :func:`bound_resolutions`, 0.4 m on a 1 km field) give the coarse value T_c at the start; the band holds
    every point a route of cost at most (1 + ``slack``) T_c passes through by those fields. The solves at
    ``resolutions`` (and the check at twice the coarse one) run on that band, ``resolutions`` doubled while
    the band at the fine one would exceed :data:`BAND_MAX_NODES`; the rule is the full grid's. The value
    equals the full-grid solve's where the coarse fields misjudge routes by less than the slack (what the
    tests check on small fields). Returns the estimate and the coarse full-grid cost-to-go."""
    if coarse_resolution is None:
        coarse_resolution = bound_resolutions(scenario.workspace.extent)[0]
    t0 = time.perf_counter()
    go = cost_to_go(scenario, coarse_resolution)
    come = cost_to_come(scenario, coarse_resolution)
    sx, sy = float(scenario.start[0]), float(scenario.start[1])
    t_c = float(go.at_xy(np.array(sx), np.array(sy)))
    limit = (1.0 + slack) * t_c
    coarse, fine = resolutions
    while band_from_fields(come, go, limit, scenario, fine, tile).nodes > BAND_MAX_NODES:
        coarse, fine = 2.0 * coarse, 2.0 * fine
    coarse_time = time.perf_counter() - t0
    solves = {}
    for h in (coarse, fine, 2.0 * coarse) if check else (coarse, fine):
        band = band_from_fields(come, go, limit, scenario, h, tile)
        field = cost_to_go_on_band(scenario, band)
        solves[h] = (field.at_xy(sx, sy), field.wall_time_s, band)
    info = {
        "slack": slack,
        "coarse_resolution_m": coarse_resolution,
        "coarse_value": t_c,
        "coarse_wall_time_s": coarse_time,
        "share": solves[fine][2].area_fraction,
        "nodes": float(solves[fine][2].nodes),
    }
    est = _choose(
        scenario,
        (coarse, fine),
        (solves[coarse][0], solves[fine][0]),
        (solves[coarse][1], solves[fine][1]),
        solves[2.0 * coarse][0] if check else None,
        tolerance,
        info,
    )
    return est, {coarse_resolution: go}


def reference_report(
    scenario,
    quiet: bool = True,
    lattice_params: Any = None,
    resolutions: tuple[float, float] | None = None,
    diagnose_heading: bool = True,
    heading_resolutions: tuple[float, ...] | None = None,
    lattice: bool = True,
) -> dict[str, Any]:
    """Lower bound and lattice A* reference of one scenario, as a JSON-ready dict (no printing).

    ``scenario`` is a :class:`~planner.model.scenario.Scenario` or a built-in name / TOML path. ``quiet`` leaves
    out the bulky parts (the reference plan's controls and the search counters); the summary numbers are
    always there: lower bound at both resolutions, the chosen value and its rule, reference J, mean cost,
    length, duration, gap (%) of the reference above the chosen bound, and wall times (s).
    ``diagnose_heading`` reruns the lattice with the start heading free (``heading_free``): the part of
    the gap that the start heading forces (the bound ignores the heading), the rest being discretisation.
    The heading-free bound is an estimate: ``error`` is its Richardson correction (the distance of the
    finest value from the chosen one). ``heading_resolutions`` (m, coarse to fine) adds the heading-aware
    reference (:func:`planner.heading.heading_reference`): V(start) of the Dubins car's HJB equation on
    those grids, extrapolated with its stated error, and the feedback plan's J, an upper bound. Without
    ``lattice`` the lattice reference is left out (``reference`` None): on a square-kilometre field its
    table would hold billions of keys, while the bound's solves are chosen to fit (:func:`bound_resolutions`).
    """
    if isinstance(scenario, str) or hasattr(scenario, "__fspath__"):
        scenario = load_scenario(scenario)
    t0 = time.perf_counter()
    stages = 1 + lattice * (1 + bool(diagnose_heading)) + bool(heading_resolutions)
    with task("reference", stages, "stages") as bar:
        bar.describe("fast-marching lower bound")
        est, fields = lower_bound_estimate(scenario, resolutions)
        bound_time = time.perf_counter() - t0
        bar.update()
        result = planner = None
        if lattice:
            bar.describe("lattice A*")
            params = lattice_params if lattice_params is not None else LatticeParams()
            planner = LatticeAStar(params, heuristic=fields.get(params.heuristic_resolution))
            t1 = time.perf_counter()
            result = planner.plan(scenario, np.random.default_rng(0), Budget(None))
            lattice_time = time.perf_counter() - t1
            bar.update()
        found = result is not None and result.success
        gap = 100.0 * (result.cost - est.chosen) / est.chosen if found else None
        heading_free = None
        if diagnose_heading and found:
            # The same lattice with the start heading free: what the heading costs, as part of the gap.
            bar.describe("lattice A* with the start heading free")
            t2 = time.perf_counter()
            field = planner.heuristic or cost_to_go(scenario, params.heuristic_resolution)
            u_free, st_free = planner.search(scenario, field, Budget(None), free_start_heading=True)
            if u_free is not None:
                start_free = np.array([scenario.start[0], scenario.start[1], st_free["start_heading"]])
                j_free = scenario.objective.plan_metrics(start_free, u_free).cost
                heading_free = {
                    "cost": j_free,
                    "start_heading": st_free["start_heading"],
                    "gap_percent": 100.0 * (j_free - est.chosen) / est.chosen,
                    "heading_share_percent": 100.0 * (result.cost - j_free) / est.chosen,
                    "wall_time_s": time.perf_counter() - t2,
                }
            bar.update()
        heading = None
        if heading_resolutions:
            from planner.heading import heading_reference

            bar.describe(f"heading-aware HJB value at {', '.join(f'{r:g}' for r in heading_resolutions)} m")
            t3 = time.perf_counter()
            heading = heading_reference(scenario, tuple(heading_resolutions)).as_dict(controls=not quiet)
            heading["wall_time_s"] = time.perf_counter() - t3
            ref_j = heading["extrapolated"]
            heading["lattice_ratio"] = result.cost / ref_j if found else None
            heading["bound_ratio"] = est.chosen / ref_j
            bar.update()
    report: dict[str, Any] = {
        "scenario": scenario.name,
        "lower_bound": {
            "resolutions_m": list(est.resolutions),
            "values": list(est.values),
            "wall_times_s": list(est.wall_times_s),
            "relative_change": est.relative_change,
            "chosen": est.chosen,
            "rule": est.rule,
            "kind": "estimate",
            "error": est.error,
            "check_resolution_m": est.check_resolution,
            "check_value": est.check_value,
            "observed_order": est.observed_order,
            "band": est.band,
            "wall_time_s": bound_time,
        },
        "reference": None
        if result is None
        else {
            "planner": planner.name,
            "success": result.success,
            "feasible": result.feasible,
            "cost": result.cost,
            "mean_cost": result.mean_cost,
            "length_m": result.length,
            "duration_s": result.duration,
            "wall_time_s": lattice_time,
            "search_time_s": result.stats.get("search_time_s"),
            "refined": result.stats.get("refined"),
            "unrefined_cost": result.stats.get("unrefined_cost"),
        },
        "gap_percent": gap,
        "heading_free": heading_free,
        "heading_aware": heading,
        "wall_time_s": time.perf_counter() - t0,
    }
    if not quiet and result is not None:
        report["reference"]["params"] = result.params
        report["reference"]["stats"] = {
            k: v for k, v in result.stats.items() if isinstance(v, int | float | str | bool | None)
        }
        report["reference"]["controls"] = [float(u) for u in result.controls]
        report["reference"]["start"] = list(scenario.start)
    return report


def reference_estimates(workspace: tuple[float, float, float, float], lattice: bool = True) -> list[SizeEstimate]:
    """The lower bound's finest full-grid fast-marching grid (the coarse one of a banded estimate, whose band
    holds at most :data:`BAND_MAX_NODES` nodes by construction) and (``lattice``) the reference lattice's
    table and heuristic."""
    resolutions = bound_resolutions(workspace)
    h = resolutions[1] if resolutions == BOUND_RESOLUTIONS_M else resolutions[0]
    bound = fmm_estimate("workspace", h, workspace, "the lower bound's fast-marching grid")
    if not lattice:
        return [bound]
    return [bound, *LatticeParams().size_estimates(workspace, "the reference lattice", "workspace")]
