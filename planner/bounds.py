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
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from planner.methods.budget import Budget
from planner.methods.fields import CostToGo, cost_to_go, fmm_estimate
from planner.model.scenario import load_scenario
from planner.planners.lattice import LatticeAStar, LatticeParams
from planner.util.progress import task
from planner.util.sizes import SizeEstimate, axis_nodes

__all__ = [
    "BOUND_MAX_NODES",
    "BOUND_RESOLUTIONS_M",
    "BoundEstimate",
    "bound_resolutions",
    "lower_bound",
    "lower_bound_estimate",
    "reference_estimates",
    "reference_report",
]

BOUND_RESOLUTIONS_M = (0.1, 0.05)  # m: the default estimate's (coarse, fine) solves; its check solve is at 0.2 m
BOUND_MAX_NODES = 2.6e7  # nodes of the finest default solve (1 km at 0.2 m: 2.5e7 nodes, about 2.4 GB)


def bound_resolutions(workspace: tuple[float, float, float, float]) -> tuple[float, float]:
    """The (coarse, fine) spacings (m) of the default lower-bound estimate over ``workspace``:
    :data:`BOUND_RESOLUTIONS_M`, both doubled until the fine grid has at most :data:`BOUND_MAX_NODES` nodes
    (every 90 m field keeps (0.1, 0.05) m; a 1 km field gets (0.4, 0.2) m, and a larger correction)."""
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
    convergence order (None when the differences are below round-off or not monotone).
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

    @property
    def error(self) -> float:
        """The estimate's stated resolution error (cost x s): its Richardson correction, or, when the finest
        value is chosen as converged, the last change between the two resolutions."""
        if self.rule == "converged":
            return abs(self.values[0] - self.values[1])
        return abs(self.values[1] - self.chosen)


def lower_bound_estimate(
    scenario,
    resolutions: tuple[float, float] | None = None,
    tolerance: float = 1e-3,
    check: bool = True,
    order: int = 2,
) -> tuple[BoundEstimate, dict[float, CostToGo]]:
    """The lower bound at two resolutions and the chosen value (see the module docstring for the rule).

    Returns the estimate and the two fields by resolution (for a heuristic). ``resolutions`` (m, coarse and
    fine) default to :func:`bound_resolutions` of the workspace. ``check`` adds a solve at twice the coarse
    spacing for the observed order.
    """
    if resolutions is None:
        resolutions = bound_resolutions(scenario.workspace.extent)
    coarse, fine = resolutions
    if not fine < coarse:
        raise ValueError(f"resolutions: expected (coarse, fine) with fine < coarse, got {resolutions}")
    fields = [cost_to_go(scenario, h, order) for h in (coarse, fine)]
    sx, sy = np.array(scenario.start[0]), np.array(scenario.start[1])
    t1, t2 = (float(f.at_xy(sx, sy)) for f in fields)
    rel = abs(t1 - t2) / abs(t2)
    check_value = observed = None
    if check:
        check_value = float(cost_to_go(scenario, 2 * coarse, order).at_xy(sx, sy))
        d1, d2 = check_value - t1, t1 - t2
        if d1 * d2 > 0 and abs(d2) > 1e-9 * abs(t2) and abs(coarse / fine - 2.0) < 1e-9:
            observed = float(np.log2(d1 / d2))
    ratio = coarse / fine
    if not scenario.has_obstacles and rel <= tolerance:
        chosen, rule = t2, "converged"
    else:
        chosen, rule = t2 + (t2 - t1) / (ratio - 1.0), "richardson-p1"
    est = BoundEstimate(
        resolutions=(coarse, fine),
        values=(t1, t2),
        wall_times_s=(fields[0].wall_time_s, fields[1].wall_time_s),
        chosen=chosen,
        rule=rule,
        relative_change=rel,
        check_resolution=2 * coarse if check else None,
        check_value=check_value,
        observed_order=observed,
    )
    return est, {coarse: fields[0], fine: fields[1]}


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
    if resolutions is None:
        resolutions = bound_resolutions(scenario.workspace.extent)
    t0 = time.perf_counter()
    stages = 1 + lattice * (1 + bool(diagnose_heading)) + bool(heading_resolutions)
    with task("reference", stages, "stages") as bar:
        bar.describe(f"fast-marching lower bound at {' and '.join(f'{r:g}' for r in resolutions)} m")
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
    """The lower bound's finest fast-marching grid and (``lattice``) the reference lattice's table and heuristic."""
    bound = fmm_estimate(
        "workspace", min(bound_resolutions(workspace)), workspace, "the lower bound's fast-marching grid"
    )
    if not lattice:
        return [bound]
    return [bound, *LatticeParams().size_estimates(workspace, "the reference lattice", "workspace")]
