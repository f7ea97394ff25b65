"""The yardstick: a lower bound on J by fast marching, and the lattice A* reference it is compared with.

Every planner minimises J = integral of C dt, C = alpha + C_map (per s), at the constant speed v, outside
the soft-obstacle zones, from the start until the trajectory first enters the goal disk. Dropping the
turning limit leaves the cost-weighted geodesic problem: the least cost of any curve from p to the goal
disk is the viscosity solution T(p) of the eikonal equation

    |grad T| = C(p) / v  outside the zones,   T = 0 on the goal circle |p - p_goal| = goal_radius,

and T(start) bounds every planner's J from below (any feasible trajectory is such a curve, and its J only
adds the part of its last control period inside the disk). The front is initialised at the goal circle and
T is read at the start, rather than marching from the start and taking the minimum over the disk: the two
are the same number in the continuum (the eikonal is symmetric and a curve must cross the circle to
enter the disk), but the circle is a smooth sub-cell front for ``skfmm`` while a point source is the worst
case for fast marching, and the field from the goal is what the lattice planner needs as its heuristic.
The bound ignores the start heading, so a plan forced to turn first shows the turn as gap.

Discretisation (measured on the built-in maps, second-order ``skfmm.travel_time``): without obstacles the
field converges quickly (0.1 m and 0.05 m agree to ~0.01 %); the zones enter as a node mask whose
staircase boundary makes a geodesic hugging a zone slightly longer, an O(h) overestimate (0.1 -> 0.05 m
moves T by 0.1-0.35 %, the step halving with h). :func:`lower_bound_estimate` therefore solves at two
resolutions and chooses: ``"converged"`` (finest value) when the map has no zones and both agree within
``tolerance``; otherwise Richardson extrapolation with the mask's first order, 2 T(h/2) - T(h)
(``"richardson-p1"``). A coarser third solve gives the observed order as a diagnostic.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import skfmm
from scipy import ndimage

from planner.interruptible import call_interruptibly
from planner.limits import LONG_PHASE

__all__ = ["BoundEstimate", "CostToGo", "cost_to_come", "cost_to_go", "lower_bound", "lower_bound_estimate",
           "reference_report"]


@dataclass(frozen=True)
class CostToGo:
    """A fast-marching cost-to-go field T (cost x s) on the node grid ``values[iy, ix]`` of spacing h (m)
    over ``extent``: 0 inside the goal disk; zone nodes hold the smallest value of a free neighbour (so a
    free point next to a zone interpolates to a finite, optimistic value). ``free``: the node mask the
    front marched on (None when not kept); ``clearance``: how far (m) beyond the zones and the border
    margin that mask kept it (0: the planners' own free set)."""

    values: np.ndarray
    extent: tuple[float, float, float, float]
    h: float
    wall_time_s: float
    free: np.ndarray | None = None
    clearance: float = 0.0

    def at_xy(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bilinear interpolation of T at coordinate arrays (points outside the extent are clamped)."""
        xmin, xmax, ymin, ymax = self.extent
        ny, nx = self.values.shape
        fx = (np.clip(x, xmin, xmax) - xmin) / self.h
        fy = (np.clip(y, ymin, ymax) - ymin) / self.h
        ix = np.clip(fx.astype(np.intp), 0, nx - 2)
        iy = np.clip(fy.astype(np.intp), 0, ny - 2)
        tx, ty = fx - ix, fy - iy
        v = self.values
        bottom = v[iy, ix] + tx * (v[iy, ix + 1] - v[iy, ix])
        top = v[iy + 1, ix] + tx * (v[iy + 1, ix + 1] - v[iy + 1, ix])
        return bottom + ty * (top - bottom)

    def at(self, x: float, y: float) -> float:
        """:meth:`at_xy` for one point, in plain Python (a per-state callback from C++, as OMPL's heuristic,
        pays ~20 us for numpy's dispatch on a scalar, this ~1 us); the tests check the two agree."""
        rows = self.__dict__.get("_rows")
        if rows is None:
            rows = self.values.tolist()  # nested lists: plain-Python indexing without numpy scalars
            object.__setattr__(self, "_rows", rows)
        xmin, xmax, ymin, ymax = self.extent
        ny, nx = self.values.shape
        fx = (min(max(x, xmin), xmax) - xmin) / self.h
        fy = (min(max(y, ymin), ymax) - ymin) / self.h
        ix = min(max(int(fx), 0), nx - 2)
        iy = min(max(int(fy), 0), ny - 2)
        tx, ty = fx - ix, fy - iy
        r0, r1 = rows[iy], rows[iy + 1]
        bottom = r0[ix] + tx * (r0[ix + 1] - r0[ix])
        top = r1[ix] + tx * (r1[ix + 1] - r1[ix])
        return bottom + ty * (top - bottom)


def _node_axes(scenario, h: float) -> tuple[np.ndarray, np.ndarray, float]:
    ws = scenario.workspace
    n = int(round((ws.xmax - ws.xmin) / h))
    h_eff = (ws.xmax - ws.xmin) / n  # exact spacing in x; y uses the same spacing
    ny = int(np.floor((ws.ymax - ws.ymin) / h_eff + 1e-9)) + 1
    xs = ws.xmin + h_eff * np.arange(n + 1)
    ys = ws.ymin + h_eff * np.arange(ny)
    return xs, ys, h_eff


_BLOCK_NODES = 1 << 19  # grid nodes evaluated per block (running cost, free space)


def _cleared_world(world, clearance: float):
    """``world`` with every zone and the border margin grown by ``clearance`` (m); the same obstacles, so
    the signed-distance grid is shared."""
    if clearance == 0:
        return world
    grown = dataclasses.replace(world, zone_radius=world.zone_radius + clearance,
                                border_margin=world.border_margin + clearance)
    if world.obstacles:
        object.__setattr__(grown, "_sd_grid", world._distance_grid())
    return grown


def _march(scenario, resolution: float, order: int, center, radius: float, clearance: float = 0.0) -> tuple:
    """Fast marching of |grad T| = (alpha + C_map) / v outward from the circle |p - center| = radius (m) on
    the node grid (zones and the outside masked, grown by ``clearance`` m). Returns (values, phi, free,
    running, h, extent): values are inf on free nodes the front never reached, and meaningless inside the
    circle (phi <= 0) and in the zones; phi the signed distance to the circle (m); free the node mask;
    running alpha + C_map."""
    world = _cleared_world(scenario.world, clearance)
    xs, ys, h = _node_axes(scenario, resolution)
    gx, gy = np.meshgrid(xs, ys)
    # In blocks of rows: the same numbers, but no single numpy call long enough to delay Ctrl-C on a big grid.
    running = np.empty(gx.shape)
    free = np.empty(gx.shape, dtype=bool)
    step = max(1, _BLOCK_NODES // len(xs))
    for i in range(0, len(ys), step):
        rows = slice(i, i + step)
        running[rows] = scenario.objective.running_cost_xy(gx[rows], gy[rows])
        free[rows] = world.is_free_xy(gx[rows], gy[rows])
    if np.any(running <= 0):
        raise ValueError("lower bound: the running cost alpha + C_map must be positive everywhere "
                         f"(min {running.min():.3g}); the eikonal speed v / C is undefined")
    phi = np.hypot(gx - center[0], gy - center[1]) - radius
    phi_m = np.ma.MaskedArray(phi, ~free) if not free.all() else phi
    speed = scenario.car.speed / running
    if phi.size >= LONG_PHASE["fmm_nodes"]:  # skfmm holds the GIL for seconds: solve where Ctrl-C can stop it
        values = call_interruptibly(_travel_time, phi_m, speed, h, order)
    else:
        values = _travel_time(phi_m, speed, h, order)
    return values, phi, free, running, h, (float(xs[0]), float(xs[-1]), float(ys[0]), float(ys[-1]))


def _travel_time(phi, speed: np.ndarray, h: float, order: int) -> np.ndarray:
    """skfmm's travel time from the zero level set of ``phi`` (masked nodes and unreached ones: inf)."""
    travel = skfmm.travel_time(phi, speed, dx=h, order=order)
    return np.ma.filled(np.ma.masked_invalid(travel), np.inf).astype(float)


def _spread_into_zones(values: np.ndarray, free: np.ndarray) -> np.ndarray:
    """Zone nodes: the smallest finite value among neighbours, spread two cells into the zone (so a free
    point next to a zone interpolates to a finite, optimistic value)."""
    blocked = ~free
    for _ in range(2):
        if not blocked.any():
            break
        spread = ndimage.grey_erosion(values, size=(3, 3), mode="nearest")
        values = np.where(blocked, np.minimum(values, spread), values)
    return values


def cost_to_go(scenario, resolution: float, order: int = 2, clearance: float = 0.0) -> CostToGo:
    """Solve |grad T| = (alpha + C_map) / v from the goal circle on a node grid of spacing ``resolution``.

    Nodes inside a soft-obstacle zone or outside the workspace are masked (``World.is_free_xy``); with
    ``clearance`` (m) > 0 the zones and the border margin are grown by it first (no longer a lower bound:
    a field whose geodesics keep that distance, for :mod:`planner.geodesic`). The mask is kept in ``free``.
    """
    t0 = time.perf_counter()
    values, phi, free, _, h, extent = _march(scenario, resolution, order, scenario.goal[:2], scenario.goal_radius,
                                             clearance)
    values[phi <= 0] = 0.0  # free nodes the front never reached (walled-off pockets) stay at inf
    values = _spread_into_zones(values, free)
    return CostToGo(values, extent, h, time.perf_counter() - t0, free, float(clearance))


def cost_to_come(scenario, resolution: float, order: int = 2) -> CostToGo:
    """A lower bound on the cost (cost x s) of reaching each point from the start, any heading, no turning
    limit: the cost-to-go's mirror image, marched from the start. A point source is the worst case for fast
    marching, so the front starts on the circle of radius 2 h around the start and every value outside gets
    the least cost of crossing it, c_min 2 h / v; inside the circle T = c_min |p - start| / v (c_min: the
    smallest running cost on the grid). Each piece is a lower bound of the exact value, so the field is one.
    Same grid, masking and zone treatment as :func:`cost_to_go`."""
    t0 = time.perf_counter()
    r0 = 2.0 * resolution
    sx, sy = float(scenario.start[0]), float(scenario.start[1])
    values, phi, free, running, h, extent = _march(scenario, resolution, order, (sx, sy), r0)
    c_min = float(running.min())
    v = scenario.car.speed
    inside = phi <= 0
    values = values + c_min * r0 / v
    values[inside] = c_min * (phi[inside] + r0) / v
    values = _spread_into_zones(values, free)
    return CostToGo(values, extent, h, time.perf_counter() - t0, free)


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


def lower_bound_estimate(scenario, resolutions: tuple[float, float] = (0.1, 0.05), tolerance: float = 1e-3,
                         check: bool = True, order: int = 2) -> tuple[BoundEstimate, dict[float, CostToGo]]:
    """The lower bound at two resolutions and the chosen value (see the module docstring for the rule).

    Returns the estimate and the two fields by resolution (for a heuristic). ``check`` adds a solve at
    twice the coarse spacing for the observed order.
    """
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
    est = BoundEstimate(resolutions=(coarse, fine), values=(t1, t2),
                        wall_times_s=(fields[0].wall_time_s, fields[1].wall_time_s), chosen=chosen,
                        rule=rule, relative_change=rel, check_resolution=2 * coarse if check else None,
                        check_value=check_value, observed_order=observed)
    return est, {coarse: fields[0], fine: fields[1]}


def reference_report(scenario, quiet: bool = True, lattice_params: Any = None,
                     resolutions: tuple[float, float] = (0.1, 0.05),
                     diagnose_heading: bool = True) -> dict[str, Any]:
    """Lower bound and lattice A* reference of one scenario, as a JSON-ready dict (no printing).

    ``scenario`` is a :class:`~planner.scenario.Scenario` or a built-in name / TOML path. ``quiet`` leaves
    out the bulky parts (the reference plan's controls and the search counters); the summary numbers are
    always there: lower bound at both resolutions, the chosen value and its rule, reference J, mean cost,
    length, duration, gap (%) of the reference above the chosen bound, and wall times (s).
    ``diagnose_heading`` reruns the lattice with the start heading free (``heading_free``): the part of
    the gap that the start heading forces (the bound ignores the heading), the rest being discretisation.
    """
    from planner.planners.base import Budget
    from planner.planners.lattice import LatticeAStar, LatticeParams
    from planner.scenario import load_scenario

    if isinstance(scenario, str) or hasattr(scenario, "__fspath__"):
        scenario = load_scenario(scenario)
    t0 = time.perf_counter()
    est, fields = lower_bound_estimate(scenario, resolutions)
    bound_time = time.perf_counter() - t0
    params = lattice_params if lattice_params is not None else LatticeParams()
    planner = LatticeAStar(params, heuristic=fields.get(params.heuristic_resolution))
    t1 = time.perf_counter()
    result = planner.plan(scenario, np.random.default_rng(0), Budget(None))
    lattice_time = time.perf_counter() - t1
    gap = 100.0 * (result.cost - est.chosen) / est.chosen if result.success else None
    heading_free = None
    if diagnose_heading and result.success:
        # The same lattice with the start heading free: what the heading costs, as part of the gap.
        t2 = time.perf_counter()
        field = planner.heuristic or cost_to_go(scenario, params.heuristic_resolution)
        u_free, st_free = planner.search(scenario, field, Budget(None), free_start_heading=True)
        if u_free is not None:
            start_free = np.array([scenario.start[0], scenario.start[1], st_free["start_heading"]])
            j_free = scenario.objective.plan_metrics(start_free, u_free).cost
            heading_free = {"cost": j_free, "start_heading": st_free["start_heading"],
                            "gap_percent": 100.0 * (j_free - est.chosen) / est.chosen,
                            "heading_share_percent": 100.0 * (result.cost - j_free) / est.chosen,
                            "wall_time_s": time.perf_counter() - t2}
    report: dict[str, Any] = {
        "scenario": scenario.name,
        "lower_bound": {
            "resolutions_m": list(est.resolutions),
            "values": list(est.values),
            "wall_times_s": list(est.wall_times_s),
            "relative_change": est.relative_change,
            "chosen": est.chosen,
            "rule": est.rule,
            "check_resolution_m": est.check_resolution,
            "check_value": est.check_value,
            "observed_order": est.observed_order,
            "wall_time_s": bound_time,
        },
        "reference": {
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
        "wall_time_s": time.perf_counter() - t0,
    }
    if not quiet:
        report["reference"]["params"] = result.params
        report["reference"]["stats"] = {k: v for k, v in result.stats.items()
                                        if isinstance(v, int | float | str | bool | None)}
        report["reference"]["controls"] = [float(u) for u in result.controls]
        report["reference"]["start"] = list(scenario.start)
    return report
