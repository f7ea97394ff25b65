"""The heading-aware value function: the least cost to the goal disk of the Dubins car in (x, y, theta).

The car moves at the constant speed v with turn rate |u| <= omega; J = integral of C(p) dt until the goal
disk is first entered, outside the zones and the border margin. Its value V(x, y, theta) is the viscosity
solution of the Hamilton-Jacobi-Bellman equation

    C(p) + v (cos theta V_x + sin theta V_y) - omega |V_theta| = 0,   V = 0 in the goal disk,

and V(start) is the optimum a planner is measured against, the turning limit included (the heading-free
fast-marching field of :mod:`planner.methods.fields` drops it). The Hamiltonian is linear in u, so the
controls {-omega, 0, +omega} are enough.

Discretisation (semi-Lagrangian, in the spirit of Mirebeau's curvature-penalised fast marching for the
``Dubins2`` model, which also steps along exact arcs of the three extremal controls): nodes every h on the
plane and n_theta headings, time step tau = 2 pi / (n_theta omega), so that a turning step lands exactly on
the next heading slice and the arc is about 2 h long (the foot never shares a cell with its own node,
so no node depends on itself). One step:

    V(s) = min_u  tau (C(p) + C(p_u)) / 2 + V(p_u, theta_u)      (trapezoid rule; bilinear V on the slice)

Five moves per state: the two turns, straight ahead, and straight at half a slice to either side of the
heading without turning. A straight line at a heading between two slices is otherwise only reached by
chattering between turns, which Gauss-Seidel propagates by one alternation per sweep (hundreds of sweeps);
the two side moves let it run inside one slice. They make the car up to half a slice more agile, an O(h)
relaxation that vanishes with the grid like the scheme's own error.

A step is allowed when its foot and the arc's midpoint keep a positive clearance (the signed distance to
the zones and the border margin, interpolated bilinearly). Near the zones some corners of the foot's cell
are not viable: inside a zone, or free states from which every path enters one. Requiring all four corners
would shrink the viable set by a cell at every step (a tight pocket closes on a coarse grid); reweighting
the viable corners would bias the value towards whichever of them lie ahead (measured 1 % below the
heading-free bound next to a zone). So a foot with a corner that is not viable takes the largest value of
its viable corners: the step stays open and its value errs on the high side. Which states are viable is
found first, by sweeps that reweight over whatever corners are finite so far until a sweep reaches no new
state; the values are then solved from scratch with that set fixed, a viable corner still at +inf making
the step unavailable for now, so the update is monotone. ``reweight=False`` skips the first phase and
counts every free node as viable (the shrinking variant).

The fixed point is found by Gauss-Seidel sweeps ordered along the characteristics: within a slice the
nodes are visited against its heading (the foot lies ahead, already updated), and the slices in
decreasing order on odd sweeps (left turns propagate in one sweep) and increasing order on even ones.
Obstacle-free, V(start) matches closed-form Dubins paths to 0.06 % at h = 0.1 m; next to the zones the
errors are larger (docs/design/heading-reference.md). The grid-convergence study and the plan its feedback
drives are in :mod:`planner.heading`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numba
import numpy as np

__all__ = [
    "HeadingValue",
    "Scheme",
    "bellman_reference",
    "build_scheme",
    "heading_grid",
    "solve_heading_value",
    "value_at",
]


@dataclass(frozen=True)
class HeadingValue:
    """V (cost x s) on nodes ``values[k, iy, ix]``: heading k * 2 pi / n_theta, point (xmin + ix h,
    ymin + iy h); +inf where no feasible path reaches the goal. ``tau`` is the time step (s)."""

    values: np.ndarray
    extent: tuple[float, float, float, float]
    h: float
    tau: float
    sweeps: int
    wall_time_s: float
    converged: bool
    viable: np.ndarray | None = None

    @property
    def n_theta(self) -> int:
        return self.values.shape[0]

    def at(self, x: np.ndarray, y: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """V at states (trilinear, heading periodic); +inf where the cell holds no finite value."""
        x, y, theta = (np.atleast_1d(np.asarray(a, dtype=float)) for a in (x, y, theta))
        return value_at(self.values, self.extent[0], self.extent[2], self.h, x, y, theta)


def heading_grid(extent: tuple[float, float, float, float], h: float, speed: float, turn_rate: float):
    """Node counts (nx, ny), the heading count n_theta and tau (s) for spacing ``h`` (m): an arc of
    v tau close to 2 h and a turning step of exactly one heading slice."""
    xmin, xmax, ymin, ymax = extent
    nx = int(math.floor((xmax - xmin) / h + 1e-9)) + 1
    ny = int(math.floor((ymax - ymin) / h + 1e-9)) + 1
    n_theta = max(8, int(round(2 * math.pi * speed / (2 * h * turn_rate))))
    tau = 2 * math.pi / (n_theta * turn_rate)
    return nx, ny, n_theta, tau


@numba.njit(cache=True, inline="always")
def _bilinear(a, fx, fy):
    nx, ny = a.shape[1], a.shape[0]
    ix = min(max(int(math.floor(fx)), 0), nx - 2)
    iy = min(max(int(math.floor(fy)), 0), ny - 2)
    tx, ty = fx - ix, fy - iy
    return (a[iy, ix] * (1 - tx) + a[iy, ix + 1] * tx) * (1 - ty) + (
        a[iy + 1, ix] * (1 - tx) + a[iy + 1, ix + 1] * tx
    ) * ty


@numba.njit(cache=True, inline="always")
def _value_bilinear(v, k, fx, fy):
    """Bilinear V on slice k at fractional node coordinates, over the finite corners only."""
    nx, ny = v.shape[2], v.shape[1]
    ix = min(max(int(math.floor(fx)), 0), nx - 2)
    iy = min(max(int(math.floor(fy)), 0), ny - 2)
    tx, ty = fx - ix, fy - iy
    acc = 0.0
    wsum = 0.0
    for dy in range(2):
        wy = ty if dy else 1.0 - ty
        for dx in range(2):
            w = wy * (tx if dx else 1.0 - tx)
            val = v[k, iy + dy, ix + dx]
            if w > 0.0 and val < np.inf:
                acc += w * val
                wsum += w
    if wsum <= 1e-12:
        return np.inf
    return acc / wsum


@numba.njit(cache=True, inline="always")
def _corners(a, j, i, w0, w1, w2, w3):
    """Bilinear combination of the cell (j, i)..(j + 1, i + 1) of ``a`` with weights w00, w10, w01, w11."""
    return w0 * a[j, i] + w1 * a[j, i + 1] + w2 * a[j + 1, i] + w3 * a[j + 1, i + 1]


@numba.njit(cache=True)
def _sweep(
    v,
    cost,
    clear,
    active,
    viable,
    goal_mask,
    near_goal,
    slice_of,
    off,
    wts,
    moff,
    mwts,
    disp,
    h,
    x0,
    y0,
    gx,
    gy,
    gr,
    tau,
    descending,
    optimistic,
):
    """One Gauss-Seidel sweep over every free node; returns the largest relative decrease of a value.

    For slice k and control u the foot lies at node offset off[k, u] + the bilinear weights wts[k, u]
    (the same for every node, as the step is), the arc's midpoint at moff / mwts."""
    n_theta, ny, nx = v.shape
    n_controls = slice_of.shape[0]
    change = 0.0
    for kk in range(n_theta):
        k = n_theta - 1 - kk if descending else kk
        ax, ay = disp[k, 1, 0], disp[k, 1, 1]  # the straight step's direction orders the slice
        for jj in range(ny):
            j = jj if ay < 0 else ny - 1 - jj
            for ii in range(nx):
                i = ii if ax < 0 else nx - 1 - ii
                if not active[j, i] or goal_mask[j, i]:
                    continue
                c0 = cost[j, i]
                best = v[k, j, i]
                for u in range(n_controls):
                    fi, fj = i + off[k, u, 0], j + off[k, u, 1]
                    if fi < 0 or fj < 0 or fi > nx - 2 or fj > ny - 2:
                        continue
                    w00, w10, w01, w11 = wts[k, u, 0], wts[k, u, 1], wts[k, u, 2], wts[k, u, 3]
                    cl = _corners(clear, fj, fi, w00, w10, w01, w11)
                    if cl <= 0.0:
                        continue
                    mi, mj = i + moff[k, u, 0], j + moff[k, u, 1]
                    if mi < 0 or mj < 0 or mi > nx - 2 or mj > ny - 2:
                        continue
                    m00, m10, m01, m11 = mwts[k, u, 0], mwts[k, u, 1], mwts[k, u, 2], mwts[k, u, 3]
                    cm = _corners(clear, mj, mi, m00, m10, m01, m11)
                    if cm <= 0.0:
                        continue
                    if near_goal[j, i]:
                        # entry into the goal disk along the chord: |p + s d - g| = r, smallest s in (0, 1]
                        dx, dy = disp[k, u, 0], disp[k, u, 1]
                        qx, qy = x0 + i * h - gx, y0 + j * h - gy
                        aa = dx * dx + dy * dy
                        bb = 2.0 * (qx * dx + qy * dy)
                        cc = qx * qx + qy * qy - gr * gr
                        disc = bb * bb - 4.0 * aa * cc
                        if disc >= 0.0:
                            s_hit = (-bb - math.sqrt(disc)) / (2.0 * aa)
                            if 0.0 < s_hit <= 1.0:
                                c1 = _bilinear(cost, i + s_hit * dx / h, j + s_hit * dy / h)
                                cand = 0.5 * tau * s_hit * (c0 + c1)
                                if cand < best:
                                    best = cand
                                continue
                    kt = (k + slice_of[u]) % n_theta
                    acc, wsum, vmax, ready, partial = 0.0, 0.0, 0.0, True, False
                    for c in range(4):
                        cj, ci = fj + c // 2, fi + c % 2
                        val = v[kt, cj, ci]
                        w = wts[k, u, c]
                        if optimistic:
                            if val < np.inf:
                                acc += w * val
                                wsum += w
                        elif viable[kt, cj, ci]:
                            if val == np.inf:
                                ready = False
                                break
                            acc += w * val
                            wsum += w
                            vmax = max(vmax, val)
                        elif w > 0.0:
                            partial = True
                    if not ready or wsum <= 1e-9:
                        continue
                    ahead = vmax if partial else acc / wsum
                    c1 = _corners(cost, fj, fi, w00, w10, w01, w11)
                    cand = 0.5 * tau * (c0 + c1) + ahead
                    if cand < best:
                        best = cand
                old = v[k, j, i]
                if best < old:
                    v[k, j, i] = best
                    d = (old - best) / best if old < np.inf else np.inf
                    if d > change:
                        change = d
    return change


def _offsets(d: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Integer node offsets (..., 2) of displacements ``d`` (..., 2) m and their bilinear weights (..., 4):
    (w00, w10, w01, w11) of the corners (i, j), (i + 1, j), (i, j + 1), (i + 1, j + 1)."""
    f = d / h
    base = np.floor(f)
    t = f - base
    tx, ty = t[..., 0], t[..., 1]
    w = np.stack([(1 - tx) * (1 - ty), tx * (1 - ty), (1 - tx) * ty, tx * ty], axis=-1)
    return base.astype(np.int64), w


@numba.njit(cache=True)
def _trilinear(v, x0, y0, h, xs, ys, ths):
    n_theta, ny, nx = v.shape
    out = np.empty(xs.shape[0])
    dth = 2.0 * math.pi / n_theta
    for n in range(xs.shape[0]):
        fx, fy = (xs[n] - x0) / h, (ys[n] - y0) / h
        if fx < 0.0 or fy < 0.0 or fx > nx - 1 or fy > ny - 1:
            out[n] = np.inf
            continue
        ft = (ths[n] % (2.0 * math.pi)) / dth
        k0 = int(math.floor(ft)) % n_theta
        t = ft - math.floor(ft)
        a = _value_bilinear(v, k0, fx, fy)
        b = _value_bilinear(v, (k0 + 1) % n_theta, fx, fy)
        if a == np.inf or b == np.inf:
            out[n] = a if t < 1e-12 else (b if t > 1.0 - 1e-12 else np.inf)
        else:
            out[n] = a * (1.0 - t) + b * t
    return out


def value_at(values: np.ndarray, xmin: float, ymin: float, h: float, x, y, theta) -> np.ndarray:
    """Trilinear interpolation of node values ``values[k, iy, ix]`` at states (heading periodic); +inf
    where a needed corner value is not finite."""
    return _trilinear(values, float(xmin), float(ymin), float(h), x, y, theta)


def _arc(theta: np.ndarray, u: float, v: float, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Displacement (m) after ``t`` s of the exact arc from headings ``theta`` at turn rate ``u``."""
    if abs(u) < 1e-12:
        return v * t * np.cos(theta), v * t * np.sin(theta)
    r = v / u
    return r * (np.sin(theta + u * t) - np.sin(theta)), -r * (np.cos(theta + u * t) - np.cos(theta))


@dataclass(frozen=True)
class Scheme:
    """The arrays of one discretisation (module docstring): per heading slice k and move m the foot's
    displacement ``disp[k, m]`` (m), its node offset and bilinear weights (``off``, ``wts``), the same for
    the arc's midpoint (``moff``, ``mwts``), the slice the move lands on (k + ``slice_of[m]``); the node
    masks ``active`` (solved), ``goal_mask`` (V = 0) and ``near_goal`` (a step may enter the disk)."""

    cost: np.ndarray
    clearance: np.ndarray
    active: np.ndarray
    goal_mask: np.ndarray
    near_goal: np.ndarray
    slice_of: np.ndarray
    disp: np.ndarray
    off: np.ndarray
    wts: np.ndarray
    moff: np.ndarray
    mwts: np.ndarray
    extent: tuple[float, float, float, float]
    h: float
    tau: float
    n_theta: int
    goal: tuple[float, float]
    goal_radius: float

    def kernel_args(self, viable: np.ndarray) -> tuple:
        xmin, _, ymin, _ = self.extent
        return (
            self.cost, self.clearance, self.active, viable, self.goal_mask, self.near_goal, self.slice_of, self.off,
            self.wts, self.moff, self.mwts, self.disp, self.h, xmin, ymin, self.goal[0], self.goal[1],
            self.goal_radius, self.tau,
        )  # fmt: skip


def build_scheme(
    cost: np.ndarray,
    clearance: np.ndarray,
    extent: tuple[float, float, float, float],
    h: float,
    speed: float,
    turn_rate: float,
    goal: tuple[float, float],
    goal_radius: float,
    region: np.ndarray | None = None,
    relaxed: bool = True,
) -> Scheme:
    """The scheme on the node grid of ``cost`` and ``clearance`` (both (ny, nx), spacing ``h`` m over
    ``extent``; C per s, the signed clearance in m, free where > 0); ``region`` (ny, nx) limits the solve."""
    nx, ny, n_theta, tau = heading_grid(extent, h, speed, turn_rate)
    for name, a in (("cost", cost), ("clearance", clearance), ("region", region)):
        if a is not None and np.shape(a) != (ny, nx):
            raise ValueError(f"{name}: expected shape ({ny}, {nx}) for h = {h} m over {extent}, got {np.shape(a)}")
    theta = np.arange(n_theta) * (2 * math.pi / n_theta)
    dth = 2 * math.pi / n_theta
    # (turn rate, heading offset of the motion, slice step): right turn, straight, left turn, and straight
    # at half a slice to either side (module docstring)
    moves = [(-turn_rate, 0.0, -1), (0.0, 0.0, 0), (turn_rate, 0.0, 1)]
    if relaxed:
        moves += [(0.0, -dth / 2, 0), (0.0, dth / 2, 0)]
    disp = np.empty((n_theta, len(moves), 2))
    mid = np.empty((n_theta, len(moves), 2))
    for c, (u, dpsi, _) in enumerate(moves):
        disp[:, c, 0], disp[:, c, 1] = _arc(theta + dpsi, u, speed, tau)
        mid[:, c, 0], mid[:, c, 1] = _arc(theta + dpsi, u, speed, tau / 2)
    xmin, _, ymin, _ = extent
    goal_dist = np.hypot(xmin + h * np.arange(nx)[None, :] - goal[0], ymin + h * np.arange(ny)[:, None] - goal[1])
    clearance = np.ascontiguousarray(clearance, float)
    active = clearance > 0.0 if region is None else (clearance > 0.0) & region
    off, wts = _offsets(disp, h)
    moff, mwts = _offsets(mid, h)
    goal_mask = goal_dist < goal_radius
    return Scheme(
        np.ascontiguousarray(cost, float), clearance, active, goal_mask,
        goal_dist < goal_radius + speed * tau + h, np.array([m[2] for m in moves], dtype=np.int64), disp, off, wts,
        moff, mwts, extent, float(h), tau, n_theta, (float(goal[0]), float(goal[1])), float(goal_radius),
    )  # fmt: skip


def solve_heading_value(
    cost: np.ndarray,
    clearance: np.ndarray,
    extent: tuple[float, float, float, float],
    h: float,
    speed: float,
    turn_rate: float,
    goal: tuple[float, float],
    goal_radius: float,
    tolerance: float = 1e-7,
    max_sweeps: int = 2000,
    region: np.ndarray | None = None,
    relaxed: bool = True,
    reweight: bool = True,
) -> HeadingValue:
    """Solve the scheme of :func:`build_scheme`'s arguments by Gauss-Seidel sweeps (module docstring)
    until no value falls by more than ``tolerance`` relative in a sweep, or ``max_sweeps``."""
    scheme = build_scheme(cost, clearance, extent, h, speed, turn_rate, goal, goal_radius, region, relaxed)
    t0 = time.perf_counter()
    ny, nx = scheme.cost.shape
    v = np.full((scheme.n_theta, ny, nx), np.inf)
    v[:, scheme.goal_mask] = 0.0
    sweeps = 0
    # the viable states: the optimistic rule's finite set, complete once a sweep finds no new one
    args = scheme.kernel_args(np.zeros((1, 1, 1), dtype=bool))
    while reweight and sweeps < max_sweeps:
        sweeps += 1
        if _sweep(v, *args, sweeps % 2 == 1, True) < np.inf:
            break
    viable = np.isfinite(v) if reweight else np.broadcast_to(scheme.active | scheme.goal_mask, v.shape).copy()
    v[:] = np.inf
    v[:, scheme.goal_mask] = 0.0
    args = scheme.kernel_args(viable)
    converged = False
    while sweeps < max_sweeps:
        sweeps += 1
        if _sweep(v, *args, sweeps % 2 == 1, False) <= tolerance:
            converged = True
            break
    return HeadingValue(v, extent, h, scheme.tau, sweeps, time.perf_counter() - t0, converged, viable)


def bellman_reference(values: np.ndarray, scheme: Scheme, viable: np.ndarray) -> np.ndarray:
    """One Jacobi application of the scheme's update (the second phase's rule, on the ``viable`` states) to
    ``values`` (n_theta, ny, nx), in numpy: the reference the compiled sweep is checked against (at its
    fixed point the two agree)."""
    n_theta, ny, nx = values.shape
    h, tau = scheme.h, scheme.tau
    xmin, _, ymin, _ = scheme.extent
    jj, ii = np.nonzero(scheme.active & ~scheme.goal_mask)
    out = values.copy()
    c0 = scheme.cost[jj, ii]

    def corners(a2d, fi, fj, w):
        return w[0] * a2d[fj, fi] + w[1] * a2d[fj, fi + 1] + w[2] * a2d[fj + 1, fi] + w[3] * a2d[fj + 1, fi + 1]

    for k in range(n_theta):
        best = values[k, jj, ii].copy()
        for m in range(scheme.slice_of.shape[0]):
            fi, fj = ii + scheme.off[k, m, 0], jj + scheme.off[k, m, 1]
            mi, mj = ii + scheme.moff[k, m, 0], jj + scheme.moff[k, m, 1]
            ok = (fi >= 0) & (fj >= 0) & (fi <= nx - 2) & (fj <= ny - 2)
            ok &= (mi >= 0) & (mj >= 0) & (mi <= nx - 2) & (mj <= ny - 2)
            fi, fj, mi, mj = (np.where(ok, a, 0) for a in (fi, fj, mi, mj))
            ok &= corners(scheme.clearance, fi, fj, scheme.wts[k, m]) > 0
            ok &= corners(scheme.clearance, mi, mj, scheme.mwts[k, m]) > 0
            # a step into the goal disk ends at the entry point
            dx, dy = scheme.disp[k, m]
            qx, qy = xmin + ii * h - scheme.goal[0], ymin + jj * h - scheme.goal[1]
            aa, bb, cc = dx * dx + dy * dy, 2 * (qx * dx + qy * dy), qx * qx + qy * qy - scheme.goal_radius**2
            disc = bb * bb - 4 * aa * cc
            s_hit = np.where(disc >= 0, (-bb - np.sqrt(np.maximum(disc, 0))) / (2 * aa), 2.0)
            hit = ok & scheme.near_goal[jj, ii] & (s_hit > 0) & (s_hit <= 1)
            sx, sy = ii + s_hit * dx / h, jj + s_hit * dy / h
            c_hit = np.array([_bilinear(scheme.cost, a, b) for a, b in zip(sx[hit], sy[hit], strict=True)])
            cand = np.full(ii.shape, np.inf)
            if hit.any():
                cand[hit] = 0.5 * tau * s_hit[hit] * (c0[hit] + c_hit)
            # otherwise the bilinear value over the finite corners of the landing slice
            kt = (k + scheme.slice_of[m]) % n_theta
            w = scheme.wts[k, m]
            vals = np.stack([values[kt, fj, fi], values[kt, fj, fi + 1], values[kt, fj + 1, fi],
                             values[kt, fj + 1, fi + 1]])  # fmt: skip
            use = np.stack([viable[kt, fj, fi], viable[kt, fj, fi + 1], viable[kt, fj + 1, fi],
                            viable[kt, fj + 1, fi + 1]])  # fmt: skip
            ready = ~(use & ~np.isfinite(vals)).any(axis=0)
            wsum = (w[:, None] * use).sum(axis=0)
            held = np.where(use & np.isfinite(vals), vals, 0.0)
            acc = (w[:, None] * held).sum(axis=0)
            partial = ((w[:, None] > 0) & ~use).any(axis=0)
            vmax = held.max(axis=0)
            go = ok & ~hit & ready & (wsum > 1e-9)
            ahead = np.where(partial, vmax, acc / np.where(wsum > 0, wsum, 1.0))
            c1 = corners(scheme.cost, fi, fj, w)
            cand[go] = 0.5 * tau * (c0[go] + c1[go]) + ahead[go]
            best = np.minimum(best, cand)
        out[k, jj, ii] = best
    return out
