"""A first plan in a fraction of a second: follow the fast-marching geodesic with a Dubins-feasible tracker.

The cost-to-go field T of :mod:`planner.methods.fields` solves the eikonal equation |grad T| = C / v: its
steepest descent from the start is the heading-free geodesic, the least-cost curve of the same running
cost C = alpha + C_map to the goal disk, outside the zones (the lower bound's own curve). A Dubins car
cannot follow it exactly (it starts with a forced heading and turns at most u_max), but a tracker can
follow it closely, and what remains is a job for the refinement (:mod:`planner.methods.refine`), which needs only
a feasible plan on the right route. On the built-in maps a tracked geodesic is a few percent above the
lower bound, and field, descent and tracking take a fraction of a second (docs/design/default-planner.md).

* Descent (:func:`descend`): steepest descent on the field's node grid, not along the interpolated
  gradient: from the node nearest the start, move to the neighbour (16 of them: the 8 adjacent nodes and
  the 8 knight moves, which cut the 45-degree staircase) with the largest decrease of T per metre, on
  free nodes only, until T = 0 (inside the goal disk). T decreases strictly at every step, so it ends;
  a gradient descent on the interpolated field stalls against the zones, whose edge the geodesic hugs
  (it oscillates at a zone's edge).
* Tracking (:func:`track`): pure pursuit at the car's constant speed, a batch of look-ahead distances at
  once: each control period the car steers with the curvature of the circle through its pose and the
  path point the look-ahead ahead of its projection on the path (u = 2 v sin(alpha) / d, clipped to
  +-u_max), rolled out exactly (the arc of :mod:`planner.model.dubins`), until the car enters the goal disk.
  Compiled, one trajectory at a time; :func:`track_reference` is the numpy original it is tested against
  (a 1600-period path took about a second in numpy).
* Clearance: a tracker cuts the corners of a path that hugs a zone, so when no look-ahead gives a
  feasible plan the field is marched again with the zones grown by a clearance (0.3 m, then 0.6 m, ...;
  :func:`planner.methods.fields.cost_to_go`), whose geodesic keeps that distance; the refinement then pulls the
  plan back against the zone.

:func:`geodesic_plans` puts the three together and returns the candidates, each scored by the compiled
kernel (feasibility, goal, J): the planner ``geodesic-refined`` (:mod:`planner.planners.geodesic`) refines
the cheapest feasible one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.model import kernel
from planner.model.kernel import jit

__all__ = ["GeodesicCandidate", "arc_lengths", "descend", "geodesic_plans", "track", "track_reference", "warm_up"]

# The 16-neighbourhood of the descent: adjacent nodes and knight moves (steps (dx, dy) with coprime
# components, |dx|, |dy| <= 2).
_STEPS = tuple(
    (dx, dy) for dx in range(-2, 3) for dy in range(-2, 3) if (dx, dy) != (0, 0) and math.gcd(abs(dx), abs(dy)) == 1
)


def arc_lengths(path: np.ndarray) -> np.ndarray:
    """The arc length (m) at each point of a polyline ``path`` (M, 2) (m), from 0 at its first point."""
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])


def descend(field, start_xy: tuple[float, float], max_steps: int | None = None) -> np.ndarray:
    """The steepest-descent path (M, 2) (m) on the node grid of ``field`` (a
    :class:`~planner.methods.fields.CostToGo`) from ``start_xy`` to the goal (a node with T = 0): the start
    itself, then node after node. Nodes outside ``field.free`` (when given) or with infinite T are never
    entered; the first node is the free node nearest the start with the lowest T within 5 cells. Returns
    the start alone when no free node is near or no descent exists (a walled-off start)."""
    values = field.values
    ny, nx = values.shape
    x0, _, y0, _ = field.extent
    h = field.h
    ok = np.isfinite(values) if field.free is None else (field.free & np.isfinite(values))
    v = np.where(ok, values, np.inf).tolist()  # nested lists: plain-Python indexing in the loop below
    sx, sy = float(start_xy[0]), float(start_xy[1])
    ix = min(max(int(round((sx - x0) / h)), 0), nx - 1)
    iy = min(max(int(round((sy - y0) / h)), 0), ny - 1)
    path = [(sx, sy)]
    if not math.isfinite(v[iy][ix]):
        best = None
        for r in range(1, 6):  # the nearest ring of cells holding a free node; its lowest T
            for jy in range(max(iy - r, 0), min(iy + r, ny - 1) + 1):
                for jx in range(max(ix - r, 0), min(ix + r, nx - 1) + 1):
                    if math.isfinite(v[jy][jx]) and (best is None or v[jy][jx] < v[best[1]][best[0]]):
                        best = (jx, jy)
            if best is not None:
                break
        if best is None:
            return np.array(path)
        ix, iy = best
    path.append((x0 + ix * h, y0 + iy * h))
    limit = max_steps if max_steps is not None else 4 * (nx + ny) * 4
    steps = [(dx, dy, math.hypot(dx, dy)) for dx, dy in _STEPS]
    for _ in range(limit):
        cur = v[iy][ix]
        if cur <= 0.0:
            break
        best, best_slope = None, 0.0
        for dx, dy, dist in steps:
            jx, jy = ix + dx, iy + dy
            if 0 <= jx < nx and 0 <= jy < ny:
                slope = (cur - v[jy][jx]) / dist
                if slope > best_slope:
                    best, best_slope = (jx, jy), slope
        if best is None:  # a local minimum of the grid field outside the goal: no descent from here
            break
        ix, iy = best
        path.append((x0 + ix * h, y0 + iy * h))
    return np.array(path)


@jit
def _pursue(
    path, arc, window, lookaheads, x0, y0, th0, v, ts, u_max, gx, gy, goal_radius, max_periods, controls, reached
):
    """The compiled pure pursuit of :func:`track_reference`: one trajectory per look-ahead, each run until it
    enters the goal disk or ``max_periods``; fills ``controls`` (N, max_periods) and ``reached`` (N,) and
    returns the number of periods the longest one needs (as the reference's loop, which stops once all
    are in)."""
    last = path.shape[0] - 1
    periods = 0
    for i in range(lookaheads.shape[0]):
        x, y, th = x0, y0, th0
        near = 0
        reached[i] = -1
        for k in range(max_periods):
            best, best_d2 = near, np.inf
            for w in range(window):
                c = min(near + w, last)
                d2 = (path[c, 0] - x) ** 2 + (path[c, 1] - y) ** 2
                if d2 < best_d2:
                    best, best_d2 = c, d2
            near = best
            aim = min(np.searchsorted(arc, arc[near] + lookaheads[i]), last)
            dx, dy = path[aim, 0] - x, path[aim, 1] - y
            alpha = math.atan2(dy, dx) - th
            alpha = (alpha + math.pi) % (2 * math.pi) - math.pi
            u = min(max(2.0 * v * math.sin(alpha) / max(math.hypot(dx, dy), 1e-9), -u_max), u_max)
            controls[i, k] = u
            half = 0.5 * u * ts
            chord = v * ts if half == 0.0 else v * ts * math.sin(half) / half
            x += chord * math.cos(th + half)
            y += chord * math.sin(th + half)
            th += u * ts
            if math.hypot(x - gx, y - gy) < goal_radius:
                reached[i] = k + 1
                break
        periods = max(periods, reached[i] if reached[i] >= 0 else max_periods)
    return periods


def track(
    car,
    start: np.ndarray,
    path: np.ndarray,
    lookaheads: np.ndarray,
    goal: tuple[float, float],
    goal_radius: float,
    max_periods: int,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`track_reference`, compiled: the same controls (N, K) and periods to the goal (N,) (-1: not
    reached), one trajectory at a time (tests/test_geodesic.py checks the two agree)."""
    path, lookaheads = _track_inputs(path, lookaheads)
    arc = arc_lengths(path)
    n = len(lookaheads)
    controls = np.zeros((n, max_periods))
    reached = np.full(n, -1, dtype=np.int64)
    periods = _pursue(
        path, arc, _window(car, arc, len(path) - 1), lookaheads, float(start[0]), float(start[1]), float(start[2]),
        float(car.speed), float(car.ts), float(car.max_turn_rate), float(goal[0]), float(goal[1]),
        float(goal_radius), int(max_periods), controls, reached,
    )  # fmt: skip
    return controls[:, :periods], reached.astype(np.intp)


def _track_inputs(path, lookaheads) -> tuple[np.ndarray, np.ndarray]:
    path = np.ascontiguousarray(path, dtype=float)
    lookaheads = np.ascontiguousarray(lookaheads, dtype=float).ravel()
    if path.ndim != 2 or path.shape[1] != 2 or len(path) < 2:
        raise ValueError(f"path: expected shape (M, 2) with M >= 2 points (m), got {path.shape}")
    if not len(lookaheads) or np.any(lookaheads <= 0):
        raise ValueError(f"lookaheads: expected positive distances (m), got {lookaheads}")
    return path, lookaheads


def _window(car, arc: np.ndarray, last: int) -> int:
    """Path points the projection searches ahead of the last one (the car moves v t_s per period)."""
    return max(8, int(math.ceil(4 * car.speed * car.ts / max(arc[-1] / last, 1e-9))))


def warm_up() -> None:
    """Compile (or load from the on-disk cache) the tracker, outside any budget."""
    from planner.model.dubins import DubinsCar

    track(DubinsCar(), np.zeros(3), np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]), np.ones(1), (2.0, 0.0), 0.5, 5)


def track_reference(
    car,
    start: np.ndarray,
    path: np.ndarray,
    lookaheads: np.ndarray,
    goal: tuple[float, float],
    goal_radius: float,
    max_periods: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Pure pursuit of ``path`` (M, 2) (m) from ``start`` (x m, y m, theta rad) by ``car`` (a
    :class:`~planner.model.dubins.DubinsCar`), one trajectory per look-ahead distance (N,) (m), all at once.

    Returns controls (N, K) (rad/s, one per control period t_s; K <= ``max_periods``) and, per trajectory,
    the number of periods until its first state inside the goal disk (N,) (-1: not reached within
    ``max_periods``). The controls after that state are 0 and are not part of the plan."""
    path, lookaheads = _track_inputs(path, lookaheads)
    n = len(lookaheads)
    v, ts, u_max = car.speed, car.ts, car.max_turn_rate
    arc = arc_lengths(path)  # arc length (m)
    last = len(path) - 1
    x = np.full(n, float(start[0]))
    y = np.full(n, float(start[1]))
    th = np.full(n, float(start[2]))
    near = np.zeros(n, dtype=np.intp)
    window = np.arange(_window(car, arc, last))
    controls = np.zeros((n, max_periods))
    reached = np.full(n, -1, dtype=np.intp)
    rows = np.arange(n)
    gx, gy = goal
    for k in range(max_periods):
        # the projection: the nearest path point among the next few (the car moves v t_s per period)
        cand = np.minimum(near[:, None] + window[None, :], last)
        d2 = (path[cand, 0] - x[:, None]) ** 2 + (path[cand, 1] - y[:, None]) ** 2
        near = cand[rows, np.argmin(d2, axis=1)]
        aim = np.minimum(np.searchsorted(arc, arc[near] + lookaheads), last)
        dx, dy = path[aim, 0] - x, path[aim, 1] - y
        alpha = np.arctan2(dy, dx) - th
        alpha = (alpha + math.pi) % (2 * math.pi) - math.pi
        u = np.clip(2.0 * v * np.sin(alpha) / np.maximum(np.hypot(dx, dy), 1e-9), -u_max, u_max)
        u[reached >= 0] = 0.0
        controls[:, k] = u
        # the exact arc of one period (planner.model.dubins): chord v t_s sin(phi/2) / (phi/2) along theta + phi/2
        phi = u * ts
        half = 0.5 * phi
        safe = np.where(half == 0.0, 1.0, half)
        chord = np.where(half == 0.0, v * ts, v * ts * np.sin(half) / safe)
        x = x + chord * np.cos(th + half)
        y = y + chord * np.sin(th + half)
        th = th + phi
        inside = (np.hypot(x - gx, y - gy) < goal_radius) & (reached < 0)
        reached[inside] = k + 1
        if np.all(reached >= 0):
            return controls[:, : k + 1], reached
    return controls, reached


def _at_goal_node(field, point: np.ndarray) -> bool:
    """Whether ``point`` (a node of ``field``'s grid, as :func:`descend` returns them) holds T = 0. Read at
    the node itself: interpolating at a node's coordinates can land a round-off inside the next cell."""
    x0, _, y0, _ = field.extent
    ny, nx = field.values.shape
    ix = min(max(int(round((float(point[0]) - x0) / field.h)), 0), nx - 1)
    iy = min(max(int(round((float(point[1]) - y0) / field.h)), 0), ny - 1)
    return bool(field.values[iy, ix] <= 0.0)


@dataclass
class GeodesicCandidate:
    """One tracked plan: controls (K,) rad/s from the start, cut at the first state in the goal disk;
    feasible (every node free, ends in the goal disk); cost J (cost x s); look-ahead (m) and clearance
    (m) of the field it followed."""

    controls: np.ndarray
    feasible: bool
    cost: float
    lookahead: float
    clearance: float


def geodesic_plans(
    scenario,
    field,
    lookaheads: tuple[float, ...] = (0.5, 1.0, 1.5, 2.0, 3.0),
    start: np.ndarray | None = None,
    path: np.ndarray | None = None,
) -> list[GeodesicCandidate]:
    """Track the geodesic of ``field`` (a :class:`~planner.methods.fields.CostToGo` of ``scenario``, any
    clearance) with each look-ahead (m), from ``start`` (x m, y m, theta rad; default the scenario's);
    every candidate is scored by the compiled kernel (stopped at its first state in the goal disk). ``path``: the
    descent of ``field`` from ``start`` (:func:`descend`) when the caller has it. Empty when the descent does
    not reach the goal."""
    start = np.array(scenario.start if start is None else start, dtype=float)
    if path is None:
        path = descend(field, start[:2])
    if len(path) < 2 or not _at_goal_node(field, path[-1]):
        return []
    car = scenario.car
    length = float(np.sum(np.hypot(*np.diff(path, axis=0).T)))
    max_periods = int(math.ceil(2.0 * length / (car.speed * car.ts))) + 50
    u, reached = track(car, start, path, np.array(lookaheads), scenario.goal, scenario.goal_radius, max_periods)
    ev = kernel.evaluate(scenario.objective, start, u, stop_at_goal=True, stop_at_infeasible=True, keep_states=False)
    out = []
    for i, la in enumerate(lookaheads):
        n = int(ev.goal_state[i])  # > 0: entered the goal disk before any infeasible node
        if n > 0:
            out.append(GeodesicCandidate(u[i, :n].copy(), True, float(ev.cost[i]), float(la), field.clearance))
        else:
            k = int(reached[i]) if reached[i] > 0 else u.shape[1]
            out.append(GeodesicCandidate(u[i, :k].copy(), False, math.inf, float(la), field.clearance))
    return out
