"""The heading-aware reference of a scenario: the HJB value of the Dubins car at the start
(:mod:`planner.methods.hjb`) on a sequence of grids, its extrapolated limit with a stated error, and the
plan the value's feedback drives, evaluated by the objective.

Two numbers come out, and they mean different things:

* ``extrapolated``: V(start) on grids of spacing h, 2 h, 4 h (headings refined with h), extrapolated to
  h -> 0 with the observed order (Richardson) where the three converge monotonically; ``error`` is the
  distance of the finest value from it, or the last change where they do not (:func:`extrapolate`). An
  estimate of the optimum, not a bound.
* ``plan``: controls every t_s chosen by one-step lookahead on the finest V (the turn rate in a fan of
  ``FEEDBACK_CONTROLS`` values minimising the period's cost plus V at its end), run until the goal disk;
  its J comes from the objective, so a feasible plan is a real upper bound on the optimum.
"""

from __future__ import annotations

import math
import resource
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from planner.methods.hjb import HeadingValue, heading_grid, solve_heading_value
from planner.util.sizes import SizeEstimate

__all__ = [
    "HEADING_RESOLUTIONS_M",
    "HeadingReference",
    "feedback_plan",
    "heading_estimates",
    "heading_reference",
    "heading_value",
]

HEADING_RESOLUTIONS_M = (0.2, 0.1, 0.05)  # m: the grids of the default study (coarse to fine)
SWEEP_TOLERANCE = 1e-7  # sweeps stop when no value falls by more than this share
PRUNE_MARGIN = 1.05  # the solve keeps points that could lie on a trajectory within 5 % of the upper bound
PRUNE_FIELD_M = 0.1  # m: the heading-free fields that decide it
FEEDBACK_CONTROLS = 41  # turn rates in [-omega, omega] the feedback chooses from every period
BACKTRACKS = 20  # the feedback's search expands at most this many periods per period of its limit


def _grids(scenario, h: float) -> tuple[np.ndarray, np.ndarray, tuple[float, float, float, float]]:
    """Running cost C (per s) and clearance (m, free where > 0) on the nodes of spacing ``h``."""
    ws = scenario.workspace
    nx = int(math.floor((ws.xmax - ws.xmin) / h + 1e-9)) + 1
    ny = int(math.floor((ws.ymax - ws.ymin) / h + 1e-9)) + 1
    extent = (ws.xmin, ws.xmin + (nx - 1) * h, ws.ymin, ws.ymin + (ny - 1) * h)
    gx, gy = np.meshgrid(ws.xmin + h * np.arange(nx), ws.ymin + h * np.arange(ny))
    world = scenario.world
    clearance = world.workspace.border_distance_xy(gx, gy) - world.border_margin
    if world.obstacles:
        clearance = np.minimum(clearance, world.signed_distance_xy(gx, gy) - world.zone_radius)
    cost = scenario.objective.running_cost_xy(gx, gy)
    return cost, clearance, extent


def heading_value(scenario, h: float, tolerance: float = SWEEP_TOLERANCE, upper: float | None = None) -> HeadingValue:
    """The HJB value of ``scenario`` on the grid of spacing ``h`` (m).

    ``upper``: a known upper bound on V(start) (cost x s). Points p whose heading-free cost-to-come plus
    cost-to-go exceeds ``PRUNE_MARGIN`` times it lie on no trajectory that could be optimal, and are left
    out of the solve (their values stay +inf); both fields are lower bounds, so the start's value is the
    same."""
    cost, clearance, extent = _grids(scenario, h)
    region = None
    if upper is not None and np.isfinite(upper):
        region = _useful_region(scenario, h, clearance.shape, PRUNE_MARGIN * upper)
    car = scenario.car
    return solve_heading_value(
        cost,
        clearance,
        extent,
        h,
        car.speed,
        car.max_turn_rate,
        (float(scenario.goal[0]), float(scenario.goal[1])),
        float(scenario.goal_radius),
        tolerance=tolerance,
        region=region,
    )


def _useful_region(scenario, h: float, shape: tuple[int, int], limit: float) -> np.ndarray:
    """Nodes (ny, nx) where the heading-free cost-to-come plus cost-to-go (at ``PRUNE_FIELD_M``) is at most
    ``limit``, grown by two fields' cells so that no interpolation at the region's edge is cut."""
    from planner.methods.fields import cost_to_come, cost_to_go

    res = max(PRUNE_FIELD_M, h)
    come, go = cost_to_come(scenario, res), cost_to_go(scenario, res)
    ws = scenario.workspace
    ny, nx = shape
    gx, gy = np.meshgrid(ws.xmin + h * np.arange(nx), ws.ymin + h * np.arange(ny))
    with np.errstate(invalid="ignore"):  # inf - inf in cells next to walled-off pockets: NaN, not inside
        inside = come.at_xy(gx, gy) + go.at_xy(gx, gy) <= limit
    grow = int(math.ceil(2 * res / h))
    from scipy import ndimage

    return ndimage.binary_dilation(inside, iterations=grow)


def feedback_plan(scenario, value: HeadingValue, max_periods: int | None = None) -> np.ndarray | None:
    """Controls (K,) rad/s that the value's feedback drives from the start to the goal disk, or None.

    Every period takes the turn rate of the fan that minimises the period's cost (Simpson, as the
    objective) plus V at its end, among those whose nodes are free. Next to a zone the interpolated V can be
    optimistic enough to steer into a state from which every turn enters the zone; the search then backs up
    a period and takes the next best turn (a depth-first search in the greedy order, at most
    ``BACKTRACKS`` times the periods). None if it finds no way or runs ``max_periods`` periods (default:
    twice the value's own duration bound plus 100) without arriving."""
    car, obj = scenario.car, scenario.objective
    fan = np.linspace(-car.max_turn_rate, car.max_turn_rate, FEEDBACK_CONTROLS)
    start = np.asarray(scenario.start, dtype=float)
    v0 = float(value.at(start[0], start[1], start[2])[0])
    if not np.isfinite(v0):
        return None
    if max_periods is None:
        max_periods = int(2 * v0 / (obj.alpha * car.ts)) + 100 if obj.alpha > 0 else 100_000
    s = obj.substeps
    frac = np.arange(1, s + 1) / s
    phi = fan[:, None] * (frac * car.ts)
    half = 0.5 * phi
    chord = car.speed * car.ts * frac * np.where(half != 0.0, np.sin(half) / np.where(half != 0.0, half, 1.0), 1.0)
    simpson = np.full(s, 2.0)
    simpson[0::2] = 4.0
    simpson[-1] = 1.0

    def options(state: np.ndarray) -> list[tuple[int, np.ndarray, bool]]:
        """Free turn rates from ``state``, best first: (fan index, end state, arrives)."""
        xs = state[0] + chord * np.cos(state[2] + half)
        ys = state[1] + chord * np.sin(state[2] + half)
        free = scenario.world.is_free_xy(xs, ys).all(axis=1)
        c0 = float(obj.running_cost_xy(np.array(state[0]), np.array(state[1])))
        step = (car.ts / s / 3.0) * (c0 + obj.running_cost_xy(xs, ys) @ simpson)
        end_th = state[2] + fan * car.ts
        arrive = np.hypot(xs[:, -1] - scenario.goal[0], ys[:, -1] - scenario.goal[1]) < scenario.goal_radius
        total = step + np.where(arrive, 0.0, value.at(xs[:, -1], ys[:, -1], end_th))
        total[~free] = np.inf
        order = np.argsort(total, kind="stable")
        return [
            (int(i), np.array([xs[i, -1], ys[i, -1], end_th[i]]), bool(arrive[i]))
            for i in order
            if np.isfinite(total[i])
        ]

    path: list[list[tuple[int, np.ndarray, bool]]] = [options(start)]  # the remaining options of every period
    expansions = 0
    while path and expansions < BACKTRACKS * max_periods:
        if not path[-1]:
            path.pop()  # a dead end: back up one period
            if path:
                path[-1].pop(0)
            continue
        index, state, arrives = path[-1][0]
        if arrives:
            return np.array([fan[p[0][0]] for p in path])
        if len(path) >= max_periods:
            return None
        path.append(options(state))
        expansions += 1
    return None


@dataclass(frozen=True)
class HeadingReference:
    """The grid-convergence study of V(start) and the feedback plan on the finest grid (module docstring).

    ``values`` by resolution (m, coarse to fine), with wall times (s, the solve and its feedback plan),
    sweeps and peak resident memory (MB, of the process, after the solve). The plan is the cheapest
    feasible feedback plan over the grids. ``observed_order`` is None when the differences are not
    monotone; the finest value is then the estimate and the last change its error."""

    resolutions: tuple[float, ...]
    values: tuple[float, ...]
    wall_times_s: tuple[float, ...]
    sweeps: tuple[int, ...]
    n_theta: tuple[int, ...]
    peak_rss_mb: tuple[float, ...]
    extrapolated: float
    error: float
    observed_order: float | None
    plan_cost: float | None
    plan_feasible: bool
    plan_controls: np.ndarray | None = field(default=None, repr=False)

    @property
    def relative_error(self) -> float:
        """|V(finest) - extrapolated| / extrapolated."""
        return self.error / abs(self.extrapolated)

    def as_dict(self, controls: bool = False) -> dict[str, Any]:
        out = {
            "resolutions_m": list(self.resolutions),
            "values": list(self.values),
            "wall_times_s": list(self.wall_times_s),
            "sweeps": list(self.sweeps),
            "n_theta": list(self.n_theta),
            "peak_rss_mb": list(self.peak_rss_mb),
            "extrapolated": self.extrapolated,
            "error": self.error if math.isfinite(self.error) else None,  # one grid: no estimate
            "relative_error": self.relative_error if math.isfinite(self.error) else None,
            "observed_order": self.observed_order,
            "rule": "richardson" if self.observed_order is not None else "finest",
            "plan_cost": self.plan_cost,
            "plan_feasible": self.plan_feasible,
        }
        if controls and self.plan_controls is not None:
            out["plan_controls"] = [float(u) for u in self.plan_controls]
        return out


def extrapolate(values: tuple[float, ...], ratio: float = 2.0) -> tuple[float, float, float | None]:
    """The limit of values on grids refined by ``ratio`` (coarse to fine), the finest value's stated error,
    and the observed order. Three values converging monotonically (successive differences of one sign,
    shrinking): Richardson with the observed order, the error the distance of the finest value from the
    limit. Otherwise no extrapolation: the limit is the finest value and the error the last change (two
    grids, or a sequence that is not monotone); one grid has no error estimate (inf)."""
    if len(values) == 1:
        return values[0], math.inf, None
    fine, coarse = values[-1], values[-2]
    if len(values) >= 3:
        d1, d2 = values[-3] - coarse, coarse - fine
        if d1 * d2 > 0 and abs(d1) > abs(d2) and abs(d2) > 1e-12 * abs(fine):
            order = math.log(d1 / d2) / math.log(ratio)
            limit = fine + (fine - coarse) / (ratio**order - 1.0)
            return limit, abs(fine - limit), order
    return fine, abs(fine - coarse), None


def heading_reference(scenario, resolutions: tuple[float, ...] = HEADING_RESOLUTIONS_M) -> HeadingReference:
    """The study of the module docstring on ``resolutions`` (m, coarse to fine, each half the last)."""
    res = tuple(float(r) for r in resolutions)
    if any(b >= a for a, b in zip(res[:-1], res[1:], strict=False)):
        raise ValueError(f"resolutions: expected decreasing spacings (m), got {res}")
    start = scenario.start
    values, times, sweeps, n_theta, rss = [], [], [], [], []
    upper = None
    controls, plan_cost, feasible = None, None, False
    for h in res:
        t0 = time.perf_counter()
        val = heading_value(scenario, h, upper=upper)
        values.append(float(val.at(start[0], start[1], start[2])[0]))
        sweeps.append(val.sweeps)
        n_theta.append(val.n_theta)
        u = feedback_plan(scenario, val)
        del val  # only one value grid is held at a time
        times.append(time.perf_counter() - t0)
        rss.append(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)
        if u is not None:
            m = scenario.objective.plan_metrics(np.asarray(start), u)
            if m.feasible and m.reached_goal and (plan_cost is None or m.cost < plan_cost):
                controls, plan_cost, feasible = u, m.cost, True
                upper = m.cost
    limit, error, order = extrapolate(tuple(values), res[0] / res[1] if len(res) > 1 else 2.0)
    return HeadingReference(
        res,
        tuple(values),
        tuple(times),
        tuple(sweeps),
        tuple(n_theta),
        tuple(rss),
        limit,
        error,
        order,
        plan_cost,
        feasible,
        controls,
    )


def heading_estimates(scenario, resolution: float) -> list[SizeEstimate]:
    """The finest value grid of the study (8 bytes a state), for the scenario's size limits."""
    nx, ny, n_theta, _ = heading_grid(
        scenario.workspace.extent, resolution, scenario.car.speed, scenario.car.max_turn_rate
    )
    return [
        SizeEstimate(
            "heading_states", "workspace", "{n} heading-aware value states", nx * ny * n_theta, 8.0 * nx * ny * n_theta
        )
    ]
