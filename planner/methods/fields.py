"""Cost-to-go and cost-to-come fields: the heading-free least cost to the goal disk (from the start) by
fast marching, the heuristic of several planners and the lower bound's own field.

Every planner minimises J = integral of C dt, C = alpha + C_map (per s), at the constant speed v, outside
the soft-obstacle zones, from the start until the trajectory first enters the goal disk. Dropping the
turning limit leaves the cost-weighted geodesic problem: the least cost of any curve from p to the goal
disk is the viscosity solution T(p) of the eikonal equation

    |grad T| = C(p) / v  outside the zones,   T = 0 on the goal circle |p - p_goal| = goal_radius.

The front is initialised at the goal circle (a smooth sub-cell front for ``skfmm``, where a point source is
the worst case for fast marching); :func:`cost_to_come` marches from the start instead.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import skfmm
from scipy import ndimage

from planner.util.interruptible import call_interruptibly
from planner.util.sizes import LONG_PHASE, SizeEstimate, axis_nodes, side_text

__all__ = ["CostToGo", "cost_to_come", "cost_to_go", "fmm_estimate"]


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
    return world.with_clearance(clearance)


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
        raise ValueError(
            "lower bound: the running cost alpha + C_map must be positive everywhere "
            f"(min {running.min():.3g}); the eikonal speed v / C is undefined"
        )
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
    a field whose geodesics keep that distance, for :mod:`planner.methods.geodesic`). The mask is kept in ``free``.
    """
    t0 = time.perf_counter()
    values, phi, free, _, h, extent = _march(
        scenario, resolution, order, scenario.goal[:2], scenario.goal_radius, clearance
    )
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


def fmm_estimate(key: str, h: float, workspace: tuple[float, float, float, float], why: str) -> SizeEstimate:
    """The size of one fast-marching grid at spacing ``h`` (m) over the workspace; ``key`` names what sets
    it, ``why`` what the grid is for."""
    n = axis_nodes(workspace[0], workspace[1], h) * axis_nodes(workspace[2], workspace[3], h)
    # skfmm and the grids around it (coordinates, speed, mask, result) hold about 12 float64 arrays
    return SizeEstimate(
        "fmm_nodes", key, f"{why} at {h:g} m over the {side_text(workspace)} workspace has {{n}} nodes", n, 96.0 * n
    )
