"""The compiled trajectory kernel: rollout, running cost and feasibility of a batch of trajectories in one
pass per trajectory.

:meth:`planner.model.objective.Objective.evaluate` is the reference: separate numpy passes for the arc rollout
(:mod:`planner.model.dubins`), the Simpson nodes, the cost lookup and the feasibility test. This module computes
the same numbers in one compiled loop per trajectory (numba, ``cache=True``: compiled once per machine and
loaded from the cache afterwards), with no temporaries, and can stop a trajectory at its first infeasible
node or at its first state inside the goal disk, which is what the planners need. A test checks it against
the reference to 1e-9 on random batches with zone grazes, border exits and goal entries.

Same rules as the reference:

* Rollout: period k is an arc of angle phi = u_k t_s whose chord has length v t_s sin(phi/2) / (phi/2) and
  direction theta_k + phi/2 (:mod:`planner.model.dubins`); headings and positions are running sums from the
  start, as the reference's cumulative sums. The node at fraction f = j/S of the period has chord
  (v t_s f) sin(j b) / (j b) and direction theta_k + j b, b = phi / (2 S). cos and sin of theta_k + j b
  are expanded by the angle-addition identities from cos/sin theta_k and cos/sin(j b); cos/sin b come from
  Taylor polynomials (|b| < 0.05 rad, exact to round-off; library functions beyond) and cos/sin(j b) by
  doubling and adding, only when u changes; cos/sin theta_k are carried from period to period by the
  rotation by u t_s and recomputed exactly every REANCHOR_PERIODS = 32 periods. So most periods call no
  library sin/cos at all, where the reference evaluates 3 S pairs. The difference from the reference is
  round-off (~1e-14 m).
* Cost: C = alpha + C_map (+ w_Phi Phi), C_map the cost map's bilinear interpolation (same cell rule, same
  clamping), integrated per period by composite Simpson's rule on the objective's S sub-intervals.
* Feasibility: every node (the start and the S nodes of every period) inside the workspace less its
  border margin (World.free_extent, borders included) and at signed distance > r_zone from every obstacle
  (circles and rotated rectangles, the same formulas as :meth:`planner.model.world.World.signed_distance_xy`).
  Exact decisions with a cheap screen: the signed distance is 1-Lipschitz and consecutive nodes are at
  most v t_s / S apart along the arc, so after an exact evaluation with slack d - r_zone, the next
  floor((slack - 1e-9 m) / (v t_s / S)) nodes cannot be in a zone and are not evaluated; away from
  obstacles most nodes cost nothing.
* Goal: a state (period end) is inside the goal disk when |p - p_goal| < goal_radius.

Per trajectory the kernel reports whether the start is free, the number of leading feasible periods
(``n_free``, :meth:`Evaluation.feasible_prefix`), the first infeasible node (0 the start, k S + j for node j
of period k), the first state inside the goal disk (1..K, -1 if none) and how many periods it evaluated.

No ``fastmath``: it would reorder the Simpson sums and the rollout's running sums and break the agreement
with the reference. Single-threaded: planners run one per process, and a CE batch (50 trajectories of ~50
periods) is too small for threads to pay.

The cross-entropy extension built on it is :mod:`planner.methods.ce`.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numba
import numpy as np

__all__ = [
    "KernelBatch",
    "KernelProblem",
    "PRM_S",
    "PRM_SIZE",
    "PRM_TS",
    "as_arg",
    "jit",
    "tiny_problem",
    "trajectory",
    "distance_and_gradient",
    "evaluate",
    "build_kernel_problem",
    "obstacle_arrays",
    "map_value_and_gradient",
    "warm_up",
]

ZONE_EPS_M = 1e-9  # safety margin (m) of the Lipschitz screen, far above the round-off of a distance


def jit(fn):
    """numba.njit with the on-disk cache; where no cache location is writable (a read-only package and
    home, no NUMBA_CACHE_DIR), compile in memory instead of failing at import."""
    try:
        return numba.njit(cache=True, nogil=True, error_model="numpy")(fn)
    except RuntimeError as exc:  # numba: "cannot cache function ...: no locator available"
        if not _NO_CACHE:  # one warning per process, not one per function
            warnings.warn(
                f"planner.model.kernel: no writable numba cache ({exc}); the kernel is compiled in memory "
                f"in every process (seconds). Set NUMBA_CACHE_DIR to a writable folder to keep it.",
                stacklevel=2,
            )
        _NO_CACHE.append(fn.__name__)
        return numba.njit(cache=False, nogil=True, error_model="numpy")(fn)


_NO_CACHE: list[str] = []  # functions compiled without the on-disk cache (no writable location)


# Layout of the parameter vector ``prm`` (float64) that every compiled function receives.
# cost-map grid: extent (m), spacing (m), nodes
PRM_CX0, PRM_CX1, PRM_CY0, PRM_CY1, PRM_HX, PRM_HY, PRM_NX, PRM_NY = range(8)
PRM_WX0, PRM_WX1, PRM_WY0, PRM_WY1 = 8, 9, 10, 11  # the workspace less its border margin (World.free_extent, m)
PRM_ZONE, PRM_NU, PRM_ALPHA, PRM_PHIW = 12, 13, 14, 15  # zone radius (m), logistic slope (1/m), alpha, w_Phi
PRM_GX, PRM_GY, PRM_GR = 16, 17, 18  # goal centre and radius (m)
PRM_V, PRM_TS, PRM_S = 19, 20, 21  # speed (m/s), control period (s), Simpson sub-intervals per period
PRM_SIZE = 22

# info columns of a batch evaluation
_I_START, _I_NFREE, _I_BAD, _I_GOAL, _I_EVAL = range(5)


# ------------------------------------------------------------------------------------------ compiled core
@jit
def _map_value(x, y, grid, x0, x1, y0, y1, inv_hx, inv_hy):
    """Bilinear C_map at (x, y), CostMap.values_xy's rule (clamped to the extent [x0, x1] x [y0, y1]; cell
    coordinates by multiplying with the inverse spacings inv_hx, inv_hy (1/m), which moves the result by
    round-off only), followed by the cell offsets tx, ty and corner values g00, g01, g10, g11 (for the
    gradient)."""
    fx = (min(max(x, x0), x1) - x0) * inv_hx
    fy = (min(max(y, y0), y1) - y0) * inv_hy
    ix = min(int(fx), grid.shape[1] - 2)
    iy = min(int(fy), grid.shape[0] - 2)
    tx = fx - ix
    ty = fy - iy
    g00 = grid[iy, ix]
    g01 = grid[iy, ix + 1]
    g10 = grid[iy + 1, ix]
    g11 = grid[iy + 1, ix + 1]
    bottom = g00 + tx * (g01 - g00)
    top = g10 + tx * (g11 - g10)
    return bottom + ty * (top - bottom), tx, ty, g00, g01, g10, g11


@jit
def _obstacle_distance(x, y, circ, rect):
    """Signed distance (m) to the nearest obstacle, World.signed_distance_xy's formulas (sqrt of the sum of
    squares for its hypot: the same value to an ulp); +inf without obstacles."""
    best = np.inf
    for i in range(circ.shape[0]):
        dx = x - circ[i, 0]
        dy = y - circ[i, 1]
        d = math.sqrt(dx * dx + dy * dy) - circ[i, 2]
        if d < best:
            best = d
    for i in range(rect.shape[0]):
        dx = x - rect[i, 0]
        dy = y - rect[i, 1]
        c = rect[i, 4]
        s = rect[i, 5]
        qx = abs(c * dx + s * dy) - rect[i, 2]
        qy = abs(-s * dx + c * dy) - rect[i, 3]
        ox = max(qx, 0.0)
        oy = max(qy, 0.0)
        d = math.sqrt(ox * ox + oy * oy) + min(max(qx, qy), 0.0)
        if d < best:
            best = d
    return best


@jit
def _running_cost(x, y, d, grid, x0, x1, y0, y1, inv_hx, inv_hy, alpha, phiw, zone, nu):
    """C = alpha + C_map(x, y) (+ w_Phi Phi(d), World.phi of the signed distance d (m), when w_Phi != 0)."""
    c = alpha + _map_value(x, y, grid, x0, x1, y0, y1, inv_hx, inv_hy)[0]
    if phiw != 0.0:
        phi = 1.0 if d <= 0.0 else (0.0 if d > zone else 1.0 / (1.0 + math.exp(nu * (d - zone / 2.0))))
        c = c + phiw * phi
    return c


REANCHOR_PERIODS = 32  # the heading's cos/sin are recomputed exactly every this many periods


@jit
def trajectory(x0, y0, th0, u, klen, grid, prm, circ, rect, stop_bad, stop_goal, st, sc, sf, work):
    """Roll out, cost and check one trajectory: controls u[:klen] (rad/s) from (x0, y0, th0).

    Writes states st[0..evaluated] (rows (x, y, theta)), step costs sc[k] and period flags sf[k] for the
    evaluated periods (the caller pre-fills them); ``work`` is a scratch array (4, S + 1). Returns
    (start_free, n_free, first bad node, first goal state, evaluated periods); with ``stop_bad`` it stops at
    the first infeasible node (its period is not evaluated), with ``stop_goal`` after the first period that
    ends inside the goal disk.

    cos/sin of the heading theta_k are carried from period to period by rotating with cos/sin(u t_s) (from
    the same half-angle terms as the nodes) and recomputed exactly every REANCHOR_PERIODS periods, so
    their drift stays below ~1e-14; theta_k itself is the exact running sum.
    """
    v = prm[PRM_V]
    ts = prm[PRM_TS]
    n_sub = int(prm[PRM_S])
    alpha = prm[PRM_ALPHA]
    phiw = prm[PRM_PHIW]
    zone = prm[PRM_ZONE]
    nu = prm[PRM_NU]
    wx0, wx1, wy0, wy1 = prm[PRM_WX0], prm[PRM_WX1], prm[PRM_WY0], prm[PRM_WY1]
    gx, gy, gr = prm[PRM_GX], prm[PRM_GY], prm[PRM_GR]
    use_phi = phiw != 0.0
    has_obs = circ.shape[0] + rect.shape[0] > 0
    node_len = v * ts / n_sub  # arc length between consecutive nodes (m): the screen's Lipschitz step
    h3 = (ts / n_sub) / 3.0
    mx0, mx1, my0, my1 = prm[PRM_CX0], prm[PRM_CX1], prm[PRM_CY0], prm[PRM_CY1]
    inv_hx = 1.0 / prm[PRM_HX]
    inv_hy = 1.0 / prm[PRM_HY]
    gr2 = (gr + 1e-6) ** 2

    st[0, 0] = x0
    st[0, 1] = y0
    st[0, 2] = th0
    d = np.inf
    if has_obs or use_phi:
        d = _obstacle_distance(x0, y0, circ, rect)
    start_free = (x0 >= wx0) and (x0 <= wx1) and (y0 >= wy0) and (y0 <= wy1) and (d > zone)
    budget = d - zone - ZONE_EPS_M  # arc length (m) the next nodes may travel without an exact check
    c_prev = _running_cost(x0, y0, d, grid, mx0, mx1, my0, my1, inv_hx, inv_hy, alpha, phiw, zone, nu)
    if not start_free and stop_bad:
        return False, 0, 0, -1, 0

    cj = work[0]  # cos(j b), j = 0..S, b = u t_s / (2 S)
    sj = work[1]  # sin(j b)
    chord = work[2]  # chord length (m) from the period's start to node j
    simpson = work[3]  # Simpson weights of nodes 1..S (node 0 has weight 1)
    for j in range(1, n_sub + 1):
        simpson[j] = 1.0 if j == n_sub else (4.0 if j % 2 == 1 else 2.0)
    all_free = start_free
    n_free = 0
    bad_node = -1 if start_free else 0
    goal_state = -1
    evaluated = 0
    cum_th = 0.0
    cum_x = 0.0
    cum_y = 0.0
    xk = x0
    yk = y0
    thk = th0
    ck = 1.0
    sk = 0.0
    cphi = 1.0
    sphi = 0.0
    u_prev = np.nan
    for k in range(klen):
        uk = u[k]
        phi = uk * ts
        if not (uk == u_prev):
            b = 0.5 * (uk * (ts / n_sub))
            if abs(b) < 0.05:  # Taylor polynomials: truncation below 1e-20, i.e. round-off only
                b2 = b * b
                cb = 1.0 - b2 * (0.5 - b2 * (1.0 / 24.0 - b2 * (1.0 / 720.0 - b2 * (1.0 / 40320.0 - b2 / 3628800.0))))
                sb = b * (
                    1.0
                    - b2
                    * (1.0 / 6.0 - b2 * (1.0 / 120.0 - b2 * (1.0 / 5040.0 - b2 * (1.0 / 362880.0 - b2 / 39916800.0))))
                )
            else:  # the library functions (periods of fast turns: |u| t_s / (2 S) >= 0.05 rad)
                cb = math.cos(b)
                sb = math.sin(b)
            cj[0] = 1.0
            sj[0] = 0.0
            # chord to node j: (v t_s j / S) sin(j b) / (j b) = (v t_s / S) sin(j b) / b
            scale = node_len / b if b != 0.0 else 0.0
            # cos/sin(j b) by doubling (j even) or adding b (j odd): a short dependency chain
            cj[1] = cb
            sj[1] = sb
            for j in range(2, n_sub + 1):
                if j % 2 == 0:
                    h = j // 2
                    cj[j] = 1.0 - 2.0 * sj[h] * sj[h]
                    sj[j] = 2.0 * sj[h] * cj[h]
                else:
                    cj[j] = cj[j - 1] * cb - sj[j - 1] * sb
                    sj[j] = sj[j - 1] * cb + cj[j - 1] * sb
            for j in range(1, n_sub + 1):
                chord[j] = sj[j] * scale if b != 0.0 else node_len * j
            cphi = 1.0 - 2.0 * sj[n_sub] * sj[n_sub]  # cos and sin of phi = 2 S b
            sphi = 2.0 * sj[n_sub] * cj[n_sub]
            u_prev = uk
        if k % REANCHOR_PERIODS == 0:
            ck = math.cos(thk)
            sk = math.sin(thk)
        period_free = True
        acc = 0.0
        c_node = 0.0
        xn = xk
        yn = yk
        for j in range(1, n_sub + 1):
            cos_mid = ck * cj[j] - sk * sj[j]  # cos(theta_k + j b)
            sin_mid = sk * cj[j] + ck * sj[j]
            if j < n_sub:
                xn = xk + chord[j] * cos_mid
                yn = yk + chord[j] * sin_mid
            else:  # the period's end: the rollout's running sums, as the reference's cumsum
                cum_x += chord[j] * cos_mid
                cum_y += chord[j] * sin_mid
                xn = cum_x + x0
                yn = cum_y + y0
            node_free = (xn >= wx0) and (xn <= wx1) and (yn >= wy0) and (yn <= wy1)
            if has_obs or use_phi:
                budget -= node_len
                if budget <= 0.0 or use_phi:
                    d = _obstacle_distance(xn, yn, circ, rect)
                    budget = d - zone - ZONE_EPS_M
                    if has_obs and not (d > zone):
                        node_free = False
            if not node_free:
                period_free = False
                if bad_node < 0:
                    bad_node = k * n_sub + j
                if stop_bad:
                    return start_free, n_free, bad_node, goal_state, evaluated
            c_node = _running_cost(xn, yn, d, grid, mx0, mx1, my0, my1, inv_hx, inv_hy, alpha, phiw, zone, nu)
            acc += simpson[j] * c_node
        sc[k] = h3 * (c_prev + acc)
        c_prev = c_node
        cum_th += phi
        thk = cum_th + th0
        c_next = ck * cphi - sk * sphi
        sk = sk * cphi + ck * sphi
        ck = c_next
        xk = xn
        yk = yn
        st[k + 1, 0] = xk
        st[k + 1, 1] = yk
        st[k + 1, 2] = thk
        sf[k] = period_free
        evaluated = k + 1
        all_free = all_free and period_free
        if all_free:
            n_free = k + 1
        if goal_state < 0:
            dgx = xk - gx
            dgy = yk - gy
            if dgx * dgx + dgy * dgy < gr2 and math.hypot(dgx, dgy) < gr:  # a cheap screen, the exact test
                goal_state = k + 1
                if stop_goal:
                    break
    return start_free, n_free, bad_node, goal_state, evaluated


@jit
def _batch(
    starts, controls, lengths, grid, prm, circ, rect, stop_bad, stop_goal, states, step_cost, step_free, info, end, cost
):
    """Evaluate every row; states, step_cost and step_free are (N, ...) to keep every trajectory, or (1, ...)
    scratch rows (then only info, end (the last evaluated state) and cost (J of the evaluated periods) are
    kept, and the outputs stay in cache)."""
    n, k = controls.shape
    work = np.empty((4, int(prm[PRM_S]) + 1))
    full = states.shape[0] == n
    for i in range(n):
        r_out = i if full else 0
        for p in range(k):
            step_cost[r_out, p] = np.nan
            step_free[r_out, p] = False
            for c in range(3):
                states[r_out, p + 1, c] = np.nan
        r = trajectory(
            starts[i, 0],
            starts[i, 1],
            starts[i, 2],
            controls[i],
            lengths[i],
            grid,
            prm,
            circ,
            rect,
            stop_bad,
            stop_goal,
            states[r_out],
            step_cost[r_out],
            step_free[r_out],
            work,
        )
        info[i, 0] = 1 if r[0] else 0
        info[i, 1] = r[1]
        info[i, 2] = r[2]
        info[i, 3] = r[3]
        info[i, 4] = r[4]
        total = 0.0
        for p in range(r[4]):
            total += step_cost[r_out, p]
        cost[i] = total
        for c in range(3):
            end[i, c] = states[r_out, r[4], c]


@jit
def _distance_and_gradient(x, y, circ, rect, d_out, gx_out, gy_out):
    """Signed distance to the nearest obstacle (as _obstacle_distance) and its gradient (a unit vector away
    from that obstacle; zero without obstacles) at points x, y (1-D)."""
    for p in range(x.shape[0]):
        best = np.inf
        bgx = 0.0
        bgy = 0.0
        for i in range(circ.shape[0]):
            dx = x[p] - circ[i, 0]
            dy = y[p] - circ[i, 1]
            rho = math.sqrt(dx * dx + dy * dy)
            d = rho - circ[i, 2]
            if d < best:
                best = d
                if rho > 0.0:
                    bgx = dx / rho
                    bgy = dy / rho
                else:
                    bgx = 1.0
                    bgy = 0.0
        for i in range(rect.shape[0]):
            dx = x[p] - rect[i, 0]
            dy = y[p] - rect[i, 1]
            c = rect[i, 4]
            s = rect[i, 5]
            lx = c * dx + s * dy
            ly = -s * dx + c * dy
            sx = 1.0 if lx >= 0.0 else -1.0
            sy = 1.0 if ly >= 0.0 else -1.0
            qx = abs(lx) - rect[i, 2]
            qy = abs(ly) - rect[i, 3]
            mx = max(qx, 0.0)
            my = max(qy, 0.0)
            outside = math.sqrt(mx * mx + my * my)
            d = outside + min(max(qx, qy), 0.0)
            if d < best:
                best = d
                if outside > 0.0:
                    ux = mx / outside * sx
                    uy = my / outside * sy
                elif qx > qy:
                    ux = sx
                    uy = 0.0
                else:
                    ux = 0.0
                    uy = sy
                bgx = c * ux - s * uy
                bgy = s * ux + c * uy
        d_out[p] = best
        gx_out[p] = bgx
        gy_out[p] = bgy


@jit
def _map_value_and_gradient(x, y, grid, x0, x1, y0, y1, hx, hy, c_out, gx_out, gy_out):
    """The bilinear map (as _map_value) and its gradient (per m) at points x, y (1-D)."""
    inv_hx = 1.0 / hx
    inv_hy = 1.0 / hy
    for p in range(x.shape[0]):
        c_out[p], tx, ty, g00, g01, g10, g11 = _map_value(x[p], y[p], grid, x0, x1, y0, y1, inv_hx, inv_hy)
        gx_out[p] = ((1.0 - ty) * (g01 - g00) + ty * (g11 - g10)) / hx
        gy_out[p] = ((1.0 - tx) * (g10 - g00) + tx * (g11 - g01)) / hy


# ------------------------------------------------------------------------------------------ Python side
@dataclass(frozen=True)
class KernelProblem:
    """What the compiled functions read of an objective: the cost-map grid (ny, nx), the parameter vector
    (module layout), circles (Kc, 3) as (cx, cy, radius) and rectangles (Kr, 6) as (cx, cy, half_x, half_y,
    cos angle, sin angle), all float64 and C-contiguous."""

    grid: np.ndarray
    prm: np.ndarray
    circles: np.ndarray
    rects: np.ndarray

    @property
    def substeps(self) -> int:
        return int(self.prm[PRM_S])

    def args(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return self.grid, self.prm, self.circles, self.rects


def as_arg(a, dtype=np.float64) -> np.ndarray:
    """An array as the compiled functions take it: C-contiguous, writeable, of ``dtype`` (a read-only or
    strided array would be a new argument type, i.e. another compilation)."""
    a = np.asarray(a, dtype=dtype)
    return a if a.flags.c_contiguous and a.flags.writeable else np.array(a, dtype=dtype, order="C")


def build_kernel_problem(objective) -> KernelProblem:
    """The :class:`KernelProblem` of an :class:`~planner.model.objective.Objective` (which keeps it as its
    ``kernel_problem``)."""
    cm, world, car = objective.costmap, objective.world, objective.car
    prm = np.zeros(PRM_SIZE)
    prm[[PRM_CX0, PRM_CX1, PRM_CY0, PRM_CY1]] = cm.extent
    prm[[PRM_HX, PRM_HY, PRM_NX, PRM_NY]] = (cm.hx, cm.hy, cm.nx, cm.ny)
    prm[[PRM_WX0, PRM_WX1, PRM_WY0, PRM_WY1]] = world.free_extent
    prm[[PRM_ZONE, PRM_NU, PRM_ALPHA, PRM_PHIW]] = (world.zone_radius, world.nu, objective.alpha, objective.phi_weight)
    prm[[PRM_GX, PRM_GY, PRM_GR]] = (objective.goal[0], objective.goal[1], objective.goal_radius)
    prm[[PRM_V, PRM_TS, PRM_S]] = (car.speed, car.ts, objective.substeps)
    return KernelProblem(as_arg(cm.grid), prm, *obstacle_arrays(world))


def obstacle_arrays(world) -> tuple[np.ndarray, np.ndarray]:
    """(circles (Kc, 3), rectangles (Kr, 6)) of a world, as the compiled functions read them."""
    return as_arg(np.reshape(world.circles, (-1, 3))), as_arg(np.reshape(world.rects, (-1, 6)))


def distance_and_gradient(world, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Signed distance d (m) to the nearest obstacle of ``world`` (World.signed_distance_xy's value) and its
    gradient (dd/dx, dd/dy) (unitless: a unit vector away from that obstacle; zero without obstacles), at
    coordinate arrays x, y of one shape."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.shape != y.shape:
        raise ValueError(f"x, y: expected arrays of one shape, got {x.shape} and {y.shape}")
    d, gx, gy = np.empty(x.size), np.empty(x.size), np.empty(x.size)
    _distance_and_gradient(as_arg(x.ravel()), as_arg(y.ravel()), *obstacle_arrays(world), d, gx, gy)
    return d.reshape(x.shape), gx.reshape(x.shape), gy.reshape(x.shape)


def map_value_and_gradient(costmap, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """C_map (CostMap.values_xy) and its gradient (CostMap.gradient, per m) at coordinate arrays x, y of
    one shape, in one pass."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.shape != y.shape:
        raise ValueError(f"x, y: expected arrays of one shape, got {x.shape} and {y.shape}")
    c, gx, gy = np.empty(x.size), np.empty(x.size), np.empty(x.size)
    x0, x1, y0, y1 = costmap.extent
    _map_value_and_gradient(
        as_arg(x.ravel()),
        as_arg(y.ravel()),
        as_arg(costmap.grid),
        float(x0),
        float(x1),
        float(y0),
        float(y1),
        float(costmap.hx),
        float(costmap.hy),
        c,
        gx,
        gy,
    )
    return c.reshape(x.shape), gx.reshape(x.shape), gy.reshape(x.shape)


@dataclass
class KernelBatch:
    """A batch evaluated by the kernel (N trajectories of up to K periods).

    start_free (N,); n_free (N,) leading feasible periods (:meth:`Evaluation.feasible_prefix`); bad_node (N,)
    the first infeasible node (0 the start, k S + j node j of period k; -1 none); goal_state (N,) the first
    state 1..K inside the goal disk (-1 none); evaluated (N,) periods evaluated; end (N, 3) the state after
    the evaluated periods; cost (N,) J of the evaluated periods (cost x s). With states kept: states
    (N, K+1, 3) and step_cost (N, K) (cost x s) up to each trajectory's ``evaluated`` periods, NaN beyond,
    and step_free (N, K) True where period k's nodes are all feasible (False beyond ``evaluated``); else
    None.
    """

    start_free: np.ndarray
    n_free: np.ndarray
    bad_node: np.ndarray
    goal_state: np.ndarray
    evaluated: np.ndarray
    end: np.ndarray
    cost: np.ndarray
    states: np.ndarray | None = None
    step_cost: np.ndarray | None = None
    step_free: np.ndarray | None = None

    def prefix_cost(self, periods: np.ndarray) -> np.ndarray:
        """J (cost x s) of the first ``periods[i]`` (<= evaluated) periods of each trajectory, shape (N,)."""
        periods = np.asarray(periods)
        csum = np.concatenate([np.zeros((len(periods), 1)), np.cumsum(self.step_cost, axis=1)], axis=1)
        return csum[np.arange(len(periods)), periods]


def evaluate(
    objective,
    start: np.ndarray,
    controls: np.ndarray,
    lengths: np.ndarray | None = None,
    *,
    stop_at_infeasible: bool = False,
    stop_at_goal: bool = False,
    keep_states: bool = True,
) -> KernelBatch:
    """Roll out controls (N, K) rad/s from start (3,) or (N, 3) and evaluate cost and feasibility, as
    :meth:`Objective.evaluate` does, in one compiled pass per trajectory.

    ``lengths`` (N,) integers in [0, K]: evaluate only the first lengths[i] periods of trajectory i.
    ``stop_at_infeasible``: stop each trajectory at its first infeasible node (that period is not evaluated);
    ``stop_at_goal``: stop after its first period that ends inside the goal disk.
    ``keep_states`` False: return only the per-trajectory results (end state, J, counters), not the states,
    step costs and flags of every period (less memory traffic for large batches).
    """
    x0, u = objective.car.as_batch(start, controls)
    x0, u = as_arg(x0), as_arg(u)
    n, k = u.shape
    if lengths is None:
        lens = np.full(n, k, dtype=np.int64)
    else:
        lens = np.asarray(lengths)
        if lens.shape != (n,) or not np.issubdtype(lens.dtype, np.integer):
            raise ValueError(
                f"lengths: expected ({n},) integers (periods per trajectory), got {lens.shape} {lens.dtype}"
            )
        if n and (lens.min() < 0 or lens.max() > k):
            raise ValueError(f"lengths: expected values in [0, {k}] periods, got {lens.min()}..{lens.max()}")
        lens = as_arg(lens, np.int64)
    rows = n if keep_states else 1
    states = np.empty((rows, k + 1, 3))
    step_cost = np.empty((rows, k))
    step_free = np.empty((rows, k), dtype=bool)
    info = np.empty((n, 5), dtype=np.int64)
    end = np.empty((n, 3))
    cost = np.empty(n)
    if n:
        _batch(
            x0,
            u,
            lens,
            *objective.kernel_problem.args(),
            bool(stop_at_infeasible),
            bool(stop_at_goal),
            states,
            step_cost,
            step_free,
            info,
            end,
            cost,
        )
    out = KernelBatch(
        info[:, _I_START].astype(bool),
        info[:, _I_NFREE],
        info[:, _I_BAD],
        info[:, _I_GOAL],
        info[:, _I_EVAL],
        end,
        cost,
    )
    if keep_states:
        out.states, out.step_cost, out.step_free = states, step_cost, step_free
    return out


WARM_PARTS = ("rollout", "gradients")


def tiny_problem() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A 1 m x 1 m problem without obstacles (grid, prm, circles, rectangles) with the argument types of
    the real calls, on which warm-ups compile the kernel's functions."""
    grid = np.zeros((2, 2))
    prm = np.zeros(PRM_SIZE)
    prm[[PRM_CX0, PRM_CX1, PRM_CY0, PRM_CY1, PRM_HX, PRM_HY, PRM_NX, PRM_NY]] = (0, 1, 0, 1, 1, 1, 2, 2)
    prm[[PRM_WX0, PRM_WX1, PRM_WY0, PRM_WY1, PRM_ZONE, PRM_NU]] = (0, 1, 0, 1, 0.1, 5)
    prm[[PRM_GX, PRM_GY, PRM_GR, PRM_V, PRM_TS, PRM_S]] = (1, 1, 0.1, 2, 0.1, 2)
    return grid, prm, np.zeros((0, 3)), np.zeros((0, 6))


def warm_up(*parts: str) -> None:
    """Compile (the first time on a machine) or load from the cache the compiled functions of ``parts``
    ("rollout": :func:`evaluate`; "gradients": the refinement's distance and cost-map gradients; none
    given: both) on :func:`tiny_problem`; :func:`planner.methods.ce.warm_up` does the same for the CE
    extension. Our planners call it when they are built, so that the cost is not
    paid inside a planner's deadline (the protocol builds a planner before its clock starts); the
    refinement's gradients are compiled at their first use (see planner.planners.refined)."""
    todo = [p for p in (parts or WARM_PARTS) if p not in _WARM]
    for part in todo:
        if part not in WARM_PARTS:
            raise ValueError(f"warm_up: unknown part {part!r} (known: {', '.join(WARM_PARTS)})")
    if not todo:
        return
    grid, prm, circ, rect = tiny_problem()
    f1 = np.zeros(1)
    for part in todo:
        if part == "rollout":
            _batch(
                np.zeros((1, 3)),
                np.zeros((1, 1)),
                np.ones(1, np.int64),
                grid,
                prm,
                circ,
                rect,
                True,
                True,
                np.empty((1, 2, 3)),
                np.empty((1, 1)),
                np.empty((1, 1), np.bool_),
                np.empty((1, 5), np.int64),
                np.empty((1, 3)),
                np.empty(1),
            )
        else:
            _distance_and_gradient(f1, f1, circ, rect, f1.copy(), f1.copy(), f1.copy())
            _map_value_and_gradient(f1, f1, grid, 0.0, 1.0, 0.0, 1.0, 1.0, 1.0, f1.copy(), f1.copy(), f1.copy())
        _WARM.append(part)


_WARM: list[str] = []
