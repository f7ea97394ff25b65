"""The compiled trajectory kernel: rollout, running cost and feasibility of a batch of trajectories in one
pass per trajectory.

:meth:`planner.objective.Objective.evaluate` is the reference: separate numpy passes for the arc rollout
(:mod:`planner.dubins`), the Simpson nodes, the cost lookup and the feasibility test. This module computes
the same numbers in one compiled loop per trajectory (numba, ``cache=True``: compiled once per machine and
loaded from the cache afterwards), with no temporaries, and can stop a trajectory at its first infeasible
node or at its first state inside the goal disk, which is what the planners need. A test checks it against
the reference to 1e-9 on random batches with zone grazes, border exits and goal entries.

Same rules as the reference:

* Rollout: period k is an arc of angle phi = u_k t_s whose chord has length v t_s sin(phi/2) / (phi/2) and
  direction theta_k + phi/2 (:mod:`planner.dubins`); headings and positions are running sums from the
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
  (circles and rotated rectangles, the same formulas as :meth:`planner.world.World.signed_distance_xy`).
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

Also here, because CE-RRT spends its time in it: the cross-entropy extension of Algorithm 2 (sampling,
segment-to-control conversion, evaluation, the two-layer elite selection and the Gaussian update), one
compiled call per extension; and the Gaussian CE update and sampling that CEPP shares.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numba
import numpy as np

__all__ = ["KernelBatch", "KernelProblem", "SegmentBatch", "ce_extension", "ce_sample", "ce_update",
           "distance_and_gradient", "evaluate", "evaluate_segments", "kernel_problem", "limit_turns",
           "map_value_and_gradient", "segment_controls", "warm_up"]

ZONE_EPS_M = 1e-9  # safety margin (m) of the Lipschitz screen, far above the round-off of a distance


def _jit(fn):
    """numba.njit with the on-disk cache; where no cache location is writable (a read-only package and
    home, no NUMBA_CACHE_DIR), compile in memory instead of failing at import."""
    try:
        return numba.njit(cache=True, nogil=True, error_model="numpy")(fn)
    except RuntimeError as exc:  # numba: "cannot cache function ...: no locator available"
        if not _NO_CACHE:  # one warning per process, not one per function
            warnings.warn(f"planner.kernel: no writable numba cache ({exc}); the kernel is compiled in memory "
                          f"in every process (seconds). Set NUMBA_CACHE_DIR to a writable folder to keep it.",
                          stacklevel=2)
        _NO_CACHE.append(fn.__name__)
        return numba.njit(cache=False, nogil=True, error_model="numpy")(fn)


_NO_CACHE: list[str] = []  # functions compiled without the on-disk cache (no writable location)


# Layout of the parameter vector ``prm`` (float64) that every compiled function receives.
_CX0, _CX1, _CY0, _CY1, _HX, _HY, _NX, _NY = range(8)  # cost-map grid: extent (m), spacing (m), nodes
_WX0, _WX1, _WY0, _WY1 = 8, 9, 10, 11  # the workspace less its border margin (World.free_extent, m)
_ZONE, _NU, _ALPHA, _PHIW = 12, 13, 14, 15  # zone radius (m), logistic slope (1/m), alpha, w_Phi
_GX, _GY, _GR = 16, 17, 18  # goal centre and radius (m)
_V, _TS, _S = 19, 20, 21  # speed (m/s), control period (s), Simpson sub-intervals per period
_NPRM = 22

# info columns of a batch evaluation
_I_START, _I_NFREE, _I_BAD, _I_GOAL, _I_EVAL = range(5)


# ------------------------------------------------------------------------------------------ compiled core
@_jit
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


@_jit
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


@_jit
def _running_cost(x, y, d, grid, x0, x1, y0, y1, inv_hx, inv_hy, alpha, phiw, zone, nu):
    """C = alpha + C_map(x, y) (+ w_Phi Phi(d), World.phi of the signed distance d (m), when w_Phi != 0)."""
    c = alpha + _map_value(x, y, grid, x0, x1, y0, y1, inv_hx, inv_hy)[0]
    if phiw != 0.0:
        phi = 1.0 if d <= 0.0 else (0.0 if d > zone else 1.0 / (1.0 + math.exp(nu * (d - zone / 2.0))))
        c = c + phiw * phi
    return c


REANCHOR_PERIODS = 32  # the heading's cos/sin are recomputed exactly every this many periods


@_jit
def _trajectory(x0, y0, th0, u, klen, grid, prm, circ, rect, stop_bad, stop_goal, st, sc, sf, work):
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
    v = prm[_V]
    ts = prm[_TS]
    n_sub = int(prm[_S])
    alpha = prm[_ALPHA]
    phiw = prm[_PHIW]
    zone = prm[_ZONE]
    nu = prm[_NU]
    wx0, wx1, wy0, wy1 = prm[_WX0], prm[_WX1], prm[_WY0], prm[_WY1]
    gx, gy, gr = prm[_GX], prm[_GY], prm[_GR]
    use_phi = phiw != 0.0
    has_obs = circ.shape[0] + rect.shape[0] > 0
    node_len = v * ts / n_sub  # arc length between consecutive nodes (m): the screen's Lipschitz step
    h3 = (ts / n_sub) / 3.0
    mx0, mx1, my0, my1 = prm[_CX0], prm[_CX1], prm[_CY0], prm[_CY1]
    inv_hx = 1.0 / prm[_HX]
    inv_hy = 1.0 / prm[_HY]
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
                cb = 1.0 - b2 * (0.5 - b2 * (1.0 / 24.0 - b2 * (1.0 / 720.0 - b2 * (1.0 / 40320.0
                                                                                  - b2 / 3628800.0))))
                sb = b * (1.0 - b2 * (1.0 / 6.0 - b2 * (1.0 / 120.0 - b2 * (1.0 / 5040.0 - b2 * (1.0 / 362880.0
                                                                                                  - b2 / 39916800.0)))))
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


@_jit
def _batch(starts, controls, lengths, grid, prm, circ, rect, stop_bad, stop_goal, states, step_cost, step_free,
           info, end, cost):
    """Evaluate every row; states, step_cost and step_free are (N, ...) to keep every trajectory, or (1, ...)
    scratch rows (then only info, end (the last evaluated state) and cost (J of the evaluated periods) are
    kept, and the outputs stay in cache)."""
    n, k = controls.shape
    work = np.empty((4, int(prm[_S]) + 1))
    full = states.shape[0] == n
    for i in range(n):
        r_out = i if full else 0
        for p in range(k):
            step_cost[r_out, p] = np.nan
            step_free[r_out, p] = False
            for c in range(3):
                states[r_out, p + 1, c] = np.nan
        r = _trajectory(starts[i, 0], starts[i, 1], starts[i, 2], controls[i], lengths[i], grid, prm, circ, rect,
                        stop_bad, stop_goal, states[r_out], step_cost[r_out], step_free[r_out], work)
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


@_jit
def _rint(v):
    """Round half to even, as numpy.rint."""
    f = math.floor(v)
    r = v - f
    if r > 0.5 or (r == 0.5 and f % 2.0 == 1.0):
        f += 1.0
    return f


@_jit
def _fill_segment_controls(x, m, ts, out):
    """Controls of one segment vector x = (u_1..u_M, d_1..d_M) into out; returns K = max(1, rint(sum d / t_s)).
    Period k gets the control of the segment containing its midpoint (k + 1/2) t_s."""
    total = 0.0
    for j in range(m):
        total += x[m + j]
    k = max(1, int(_rint(total / ts)))
    seg = 0
    end = x[m]
    for p in range(k):
        t = (p + 0.5) * ts
        while seg < m - 1 and t >= end:
            seg += 1
            end += x[m + seg]
        out[p] = x[seg]
    return k


@_jit
def _segment_kmax(xs, m, ts):
    kmax = 1
    for i in range(xs.shape[0]):
        total = 0.0
        for j in range(m):
            total += xs[i, m + j]
        kmax = max(kmax, int(_rint(total / ts)))
    return kmax


@_jit
def _segment_controls(xs, m, ts):
    n = xs.shape[0]
    kmax = _segment_kmax(xs, m, ts)
    u = np.empty((n, kmax))
    k = np.empty(n, np.int64)
    for i in range(n):
        k[i] = _fill_segment_controls(xs[i], m, ts, u[i])
        for p in range(k[i], kmax):
            u[i, p] = u[i, k[i] - 1]
    return u, k


@_jit
def _segments(start, xs, m, target, grid, prm, circ, rect, length, cost, mean_cost, end, end_dist, reached,
              collided):
    """Evaluate segment vectors xs (N, 2M) from ``start``: each cut at its first infeasible period and at
    its first state in the goal disk; fills the per-sample outputs (see evaluate_segments)."""
    ts = prm[_TS]
    kmax = _segment_kmax(xs, m, ts)
    u = np.empty(kmax)
    st = np.empty((kmax + 1, 3))
    sc = np.empty(kmax)
    sf = np.zeros(kmax, np.bool_)
    work = np.empty((4, int(prm[_S]) + 1))
    # a run-time True: a constant would be typed Literal[bool] and compile a second copy of _trajectory
    stop = xs.shape[0] >= 0
    for i in range(xs.shape[0]):
        k = _fill_segment_controls(xs[i], m, ts, u)
        r = _trajectory(start[0], start[1], start[2], u, k, grid, prm, circ, rect, stop, stop, st, sc, sf, work)
        goal = r[3]
        hit = goal > 0
        n = goal if hit else min(r[1], k)
        total = 0.0
        for p in range(n):
            total += sc[p]
        length[i] = n
        cost[i] = total
        mean_cost[i] = total / (n * ts) if n > 0 else np.inf
        end[i, 0] = st[n, 0]
        end[i, 1] = st[n, 1]
        end[i, 2] = st[n, 2]
        end_dist[i] = math.hypot(st[n, 0] - target[0], st[n, 1] - target[1])
        reached[i] = hit
        collided[i] = (r[1] < k) and not hit


@_jit
def _cholesky_into(a, low):
    """Lower Cholesky factor of a small symmetric positive-definite matrix a (D, D), into low."""
    d = a.shape[0]
    for j in range(d):
        s = a[j, j]
        for q in range(j):
            s -= low[j, q] * low[j, q]
        low[j, j] = math.sqrt(max(s, 1e-300))
        for i in range(j + 1, d):
            s = a[i, j]
            for q in range(j):
                s -= low[i, q] * low[j, q]
            low[i, j] = s / low[j, j]
        for i in range(j):
            low[i, j] = 0.0


@_jit
def ce_sample(mu, cov, z, lo, hi, x, low):
    """Samples x = mu + z L^T of N(mu, cov) (z (N, D) standard normal, L L^T = cov, factored into the
    scratch ``low`` (D, D)), clipped to the box [lo, hi], into x (N, D)."""
    _cholesky_into(cov, low)
    n, d = z.shape
    for i in range(n):
        for a in range(d):
            s = mu[a]
            for b in range(a + 1):
                s += z[i, b] * low[a, b]
            x[i, a] = min(max(s, lo[a]), hi[a])


@_jit
def limit_turns(x, m, max_total):
    """Limit the total turn sum_j |u_j| d_j (rad) of each segment vector of x (N, 2M) to ``max_total``, in
    place, by scaling all its controls (inf leaves them alone)."""
    for i in range(x.shape[0]):
        total = 0.0
        for j in range(m):
            total += abs(x[i, j]) * x[i, m + j]
        if total > max_total:
            f = max_total / total
            for j in range(m):
                x[i, j] *= f


@_jit
def ce_update(x, rows, mu, cov, has_prior, smoothing, reg, diagonal):
    """The CE update, in place, from the elites x[rows] (x (N, D)): sample mean and unbiased covariance
    (diagonal only if ``diagonal``), smoothed with the previous (mu, cov) when ``has_prior``
    (new = a elite + (1 - a) old), symmetrised, plus reg I."""
    e = rows.shape[0]
    d = x.shape[1]
    m_new = np.zeros(d)
    for i in range(e):
        for a in range(d):
            m_new[a] += x[rows[i], a]
    for a in range(d):
        m_new[a] /= e
    denom = max(e - 1, 1)
    a_new = smoothing if has_prior else 1.0
    for a in range(d):
        for b in range(a, d):
            s = 0.0
            if not diagonal or a == b:
                for i in range(e):
                    s += (x[rows[i], a] - m_new[a]) * (x[rows[i], b] - m_new[b])
                s /= denom
            if has_prior:
                upper = a_new * s + (1.0 - a_new) * cov[a, b]
                lower = a_new * s + (1.0 - a_new) * cov[b, a]
            else:
                upper = s
                lower = s
            sym = 0.5 * (upper + lower)
            cov[a, b] = sym
            cov[b, a] = sym
        cov[a, a] += reg
    for a in range(d):
        mu[a] = a_new * m_new[a] + (1.0 - a_new) * mu[a] if has_prior else m_new[a]


@_jit
def _rank(keys, flags, rows, count, out):
    """The first ``count`` of ``rows`` ordered by (flag, key, position in rows) into out: a stable insertion
    sort (rows are at most a few hundred)."""
    n = rows.shape[0]
    order = rows.copy()
    for i in range(1, n):
        r = order[i]
        j = i - 1
        while j >= 0 and (flags[order[j]] > flags[r] or (flags[order[j]] == flags[r] and keys[order[j]] > keys[r])):
            order[j + 1] = order[j]
            j -= 1
        order[j + 1] = r
    for i in range(count):
        out[i] = order[i]


@_jit
def _ce_extension(start, target, lo, hi, d_init0, d_init1, m, n, n_iter, eta_a, eta_b, smoothing, reg, collapse,
                  rank_by_cost, diagonal, max_turn, rng, grid, prm, circ, rect):
    """The CE extension of CE-RRT (see ce_extension); returns the last iteration's samples and results,
    its elites, the chosen sample and the number of iterations."""
    dim = 2 * m
    x = np.empty((n, dim))
    z = np.empty((n, dim))
    for i in range(n):  # iteration 0: uniform, drawn as rng.random((n, 2M)) would draw
        for a in range(dim):
            r = rng.random()
            v = lo[a] + (hi[a] - lo[a]) * r if a < m else d_init0 + (d_init1 - d_init0) * r
            x[i, a] = min(max(v, lo[a]), hi[a])
    limit_turns(x, m, max_turn)
    length = np.empty(n, np.int64)
    cost = np.empty(n)
    mean_cost = np.empty(n)
    end = np.empty((n, 3))
    end_dist = np.empty(n)
    reached = np.empty(n, np.bool_)
    collided = np.empty(n, np.bool_)
    mu = np.zeros(dim)
    cov = np.zeros((dim, dim))
    low = np.zeros((dim, dim))
    all_rows = np.arange(n)
    first = np.empty(eta_a, np.int64)
    elites = np.empty(eta_b, np.int64)
    iters = 0
    for it in range(n_iter):
        if it > 0:
            for i in range(n):  # as rng.standard_normal((n, 2M)) would draw
                for a in range(dim):
                    z[i, a] = rng.standard_normal()
            ce_sample(mu, cov, z, lo, hi, x, low)
            limit_turns(x, m, max_turn)
        _segments(start, x, m, target, grid, prm, circ, rect, length, cost, mean_cost, end, end_dist, reached,
                  collided)
        iters = it + 1
        # layer 1: the eta_a ends closest to x_rand (C_T); layer 2: the eta_b cheapest of those by the running
        # cost; a collision is a constraint violation, so colliding samples rank after every free one
        _rank(end_dist, collided, all_rows, eta_a, first)
        _rank(cost if rank_by_cost else mean_cost, collided, first, eta_b, elites)
        ce_update(x, elites, mu, cov, it > 0, smoothing, reg, diagonal)
        top = 0.0
        for a in range(dim):
            top = max(top, cov[a, a])
        if math.sqrt(top) < collapse:
            break
    best = elites[0]
    best_val = np.inf
    for i in range(n):  # a sample that reached the goal disk wins; the cheapest of them
        val = cost[i] if rank_by_cost else mean_cost[i]
        if reached[i] and val < best_val:
            best_val = val
            best = i
    return x, length, reached, elites, best, iters


@_jit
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


@_jit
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
        return int(self.prm[_S])

    def args(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return self.grid, self.prm, self.circles, self.rects


def _arg(a, dtype=np.float64) -> np.ndarray:
    """An array as the compiled functions take it: C-contiguous, writeable, of ``dtype`` (a read-only or
    strided array would be a new argument type, i.e. another compilation)."""
    a = np.asarray(a, dtype=dtype)
    return a if a.flags.c_contiguous and a.flags.writeable else np.array(a, dtype=dtype, order="C")


def kernel_problem(objective) -> KernelProblem:
    """The :class:`KernelProblem` of an :class:`~planner.objective.Objective` (built once, kept on it)."""
    cached = objective.__dict__.get("_kernel_problem")
    if cached is not None:
        return cached
    cm, world, car = objective.costmap, objective.world, objective.car
    prm = np.zeros(_NPRM)
    prm[[_CX0, _CX1, _CY0, _CY1]] = cm.extent
    prm[[_HX, _HY, _NX, _NY]] = (cm.hx, cm.hy, cm.nx, cm.ny)
    prm[[_WX0, _WX1, _WY0, _WY1]] = world.free_extent
    prm[[_ZONE, _NU, _ALPHA, _PHIW]] = (world.zone_radius, world.nu, objective.alpha, objective.phi_weight)
    prm[[_GX, _GY, _GR]] = (objective.goal[0], objective.goal[1], objective.goal_radius)
    prm[[_V, _TS, _S]] = (car.speed, car.ts, objective.substeps)
    prob = KernelProblem(_arg(cm.grid), prm, *_obstacle_arrays(world))
    objective.__dict__["_kernel_problem"] = prob  # a frozen dataclass: the cache goes in its __dict__
    return prob


def _obstacle_arrays(world) -> tuple[np.ndarray, np.ndarray]:
    """(circles (Kc, 3), rectangles (Kr, 6)) of a world, as the compiled functions read them."""
    cached = world.__dict__.get("_kernel_obstacles")
    if cached is None:
        cached = (_arg(np.reshape(world.circles, (-1, 3))), _arg(np.reshape(world._rects, (-1, 6))))
        object.__setattr__(world, "_kernel_obstacles", cached)
    return cached


def distance_and_gradient(world, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Signed distance d (m) to the nearest obstacle of ``world`` (World.signed_distance_xy's value) and its
    gradient (dd/dx, dd/dy) (unitless: a unit vector away from that obstacle; zero without obstacles), at
    coordinate arrays x, y of one shape."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.shape != y.shape:
        raise ValueError(f"x, y: expected arrays of one shape, got {x.shape} and {y.shape}")
    d, gx, gy = np.empty(x.size), np.empty(x.size), np.empty(x.size)
    _distance_and_gradient(_arg(x.ravel()), _arg(y.ravel()), *_obstacle_arrays(world), d, gx, gy)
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
    _map_value_and_gradient(_arg(x.ravel()), _arg(y.ravel()), _arg(costmap.grid), float(x0), float(x1),
                            float(y0), float(y1), float(costmap.hx), float(costmap.hy), c, gx, gy)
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


def evaluate(objective, start: np.ndarray, controls: np.ndarray, lengths: np.ndarray | None = None, *,
             stop_at_infeasible: bool = False, stop_at_goal: bool = False, keep_states: bool = True) -> KernelBatch:
    """Roll out controls (N, K) rad/s from start (3,) or (N, 3) and evaluate cost and feasibility, as
    :meth:`Objective.evaluate` does, in one compiled pass per trajectory.

    ``lengths`` (N,) integers in [0, K]: evaluate only the first lengths[i] periods of trajectory i.
    ``stop_at_infeasible``: stop each trajectory at its first infeasible node (that period is not evaluated);
    ``stop_at_goal``: stop after its first period that ends inside the goal disk.
    ``keep_states`` False: return only the per-trajectory results (end state, J, counters), not the states,
    step costs and flags of every period (less memory traffic for large batches).
    """
    x0, u = objective.car.as_batch(start, controls)
    x0, u = _arg(x0), _arg(u)
    n, k = u.shape
    if lengths is None:
        lens = np.full(n, k, dtype=np.int64)
    else:
        lens = np.asarray(lengths)
        if lens.shape != (n,) or not np.issubdtype(lens.dtype, np.integer):
            raise ValueError(f"lengths: expected ({n},) integers (periods per trajectory), got "
                             f"{lens.shape} {lens.dtype}")
        if n and (lens.min() < 0 or lens.max() > k):
            raise ValueError(f"lengths: expected values in [0, {k}] periods, got {lens.min()}..{lens.max()}")
        lens = _arg(lens, np.int64)
    rows = n if keep_states else 1
    states = np.empty((rows, k + 1, 3))
    step_cost = np.empty((rows, k))
    step_free = np.empty((rows, k), dtype=bool)
    info = np.empty((n, 5), dtype=np.int64)
    end = np.empty((n, 3))
    cost = np.empty(n)
    if n:
        _batch(x0, u, lens, *kernel_problem(objective).args(), bool(stop_at_infeasible), bool(stop_at_goal),
               states, step_cost, step_free, info, end, cost)
    out = KernelBatch(info[:, _I_START].astype(bool), info[:, _I_NFREE], info[:, _I_BAD], info[:, _I_GOAL],
                      info[:, _I_EVAL], end, cost)
    if keep_states:
        out.states, out.step_cost, out.step_free = states, step_cost, step_free
    return out


@dataclass
class SegmentBatch:
    """Segment vectors evaluated by :func:`evaluate_segments`: length (N,) periods kept (feasible, cut at the
    first state in the goal disk); cost (N,) J of the kept part (cost x s); mean_cost J / T (inf when
    empty); end (N, 3) the kept part's last state; end_dist (N,) its distance to the target (m); reached
    (N,) whether it entered the goal disk; collided (N,) whether it was cut by an infeasible period."""

    length: np.ndarray
    cost: np.ndarray
    mean_cost: np.ndarray
    end: np.ndarray
    end_dist: np.ndarray
    reached: np.ndarray
    collided: np.ndarray


def _as_segments(x, n_segments: int) -> np.ndarray:
    xs = np.asarray(x, dtype=float)
    if n_segments < 1 or xs.ndim != 2 or xs.shape[1] != 2 * n_segments:
        raise ValueError(f"segments: expected shape (N, {2 * n_segments}) of (u_1..u_M rad/s, d_1..d_M s) with "
                         f"M = {n_segments}, got {xs.shape}")
    if not np.all(np.isfinite(xs)) or (xs.size and xs[:, n_segments:].min() < 0):
        raise ValueError("segments: expected finite controls and non-negative durations (s)")
    return _arg(xs)


def segment_controls(x: np.ndarray, n_segments: int, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Segment vectors (N, 2M) -> controls (N, K_max) rad/s and lengths K (N,), the rule of
    :func:`evaluate_segments` (periods beyond a sample's own length repeat its last control)."""
    return _segment_controls(_as_segments(x, n_segments), n_segments, float(ts))


def evaluate_segments(objective, start: np.ndarray, x: np.ndarray, n_segments: int,
                      target: np.ndarray) -> SegmentBatch:
    """Roll out and score segment vectors (N, 2M) = (u_1..u_M rad/s, d_1..d_M s) from ``start`` (3,): the
    controls of period k are those of the segment containing its midpoint, K = max(1, rint(sum d / t_s));
    each sample is cut at its first infeasible period and at its first state inside the goal disk, and its
    end's distance to ``target`` (x, y) is reported."""
    xs = _as_segments(x, n_segments)
    x0 = _arg(objective.car.as_batch(start, np.zeros(1))[0][0])
    tg = _arg(np.ravel(target)[:2])
    n = len(xs)
    out = SegmentBatch(np.empty(n, np.int64), np.empty(n), np.empty(n), np.empty((n, 3)), np.empty(n),
                       np.empty(n, bool), np.empty(n, bool))
    _segments(x0, xs, n_segments, tg, *kernel_problem(objective).args(), out.length, out.cost, out.mean_cost,
              out.end, out.end_dist, out.reached, out.collided)
    return out


def ce_extension(objective, start: np.ndarray, target: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                 d_init: tuple[float, float], n_segments: int, n_iterations: int, eta_a: int, eta_b: int,
                 smoothing: float, collapse_std: float, rng: np.random.Generator, n_samples: int, *,
                 rank_by_cost: bool = False, diagonal: bool = False, max_turn: float = np.inf,
                 reg: float = 1e-6):
    """The CE extension of CE-RRT (Algorithm 2, step 3), one compiled call: N samples of segment vectors
    per iteration (iteration 0 uniform: u in [lo, hi], d in d_init (s); then the Gaussian), each evaluated
    by :func:`evaluate_segments` towards ``target``; elites: the eta_a ends closest to the target, then the
    eta_b of those with the smallest running cost (J / T, or J with ``rank_by_cost``), colliding samples
    last; smoothed Gaussian update (of the effective samples: clipped to the box, and their total turn
    sum_j |u_j| d_j limited to ``max_turn`` rad); stop after ``n_iterations`` or once every std < ``collapse_std``.

    The random numbers are drawn from ``rng`` as it is needed, in the order of rng.random((N, 2M)) for
    iteration 0 and rng.standard_normal((N, 2M)) for each later one. Returns (samples (N, 2M) of the last
    iteration, their kept lengths (N,), reached (N,), elite indices (eta_b,), index of the chosen sample,
    iterations run): the chosen sample is the cheapest that reached the goal disk, else the first elite.
    """
    dim = 2 * n_segments
    lo, hi = _arg(lo), _arg(hi)
    if lo.shape != (dim,) or hi.shape != (dim,):
        raise ValueError(f"lo, hi: expected shape ({dim},), got {lo.shape} and {hi.shape}")
    if not 1 <= eta_b <= eta_a <= n_samples or n_iterations < 1:
        raise ValueError(f"expected 1 <= eta_b <= eta_a <= n_samples and n_iterations >= 1, got eta_b {eta_b}, "
                         f"eta_a {eta_a}, n_samples {n_samples}, n_iterations {n_iterations}")
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
    x0 = _arg(objective.car.as_batch(start, np.zeros(1))[0][0])
    tg = _arg(np.ravel(target)[:2])
    return _ce_extension(x0, tg, lo, hi, float(d_init[0]), float(d_init[1]), int(n_segments), int(n_samples),
                         int(n_iterations), int(eta_a), int(eta_b), float(smoothing), float(reg), float(collapse_std),
                         bool(rank_by_cost), bool(diagonal), float(max_turn), rng,
                         *kernel_problem(objective).args())


WARM_PARTS = ("rollout", "gradients", "ce")


def warm_up(*parts: str) -> None:
    """Compile (the first time on a machine, ~2-5 s of CPU per part) or load from the cache (~0.1 s) the
    compiled functions of ``parts`` ("rollout": :func:`evaluate`; "gradients": the refinement's distance and
    cost-map gradients; "ce": the CE sampling and extension; none given: all), on a tiny problem, with the
    argument types of the real calls. Our planners call it when they are built, so that the cost is not
    paid inside a planner's deadline (the protocol builds a planner before its clock starts); only the
    refinement's gradients are compiled at their first use (see planner.planners.refined)."""
    todo = [p for p in (parts or WARM_PARTS) if p not in _WARM]
    for part in todo:
        if part not in WARM_PARTS:
            raise ValueError(f"warm_up: unknown part {part!r} (known: {', '.join(WARM_PARTS)})")
    if not todo:
        return
    grid = np.zeros((2, 2))
    prm = np.zeros(_NPRM)
    prm[[_CX0, _CX1, _CY0, _CY1, _HX, _HY, _NX, _NY]] = (0, 1, 0, 1, 1, 1, 2, 2)
    prm[[_WX0, _WX1, _WY0, _WY1, _ZONE, _NU, _GX, _GY, _GR, _V, _TS, _S]] = (0, 1, 0, 1, 0.1, 5, 1, 1, 0.1, 2,
                                                                             0.1, 2)
    circ, rect = np.zeros((0, 3)), np.zeros((0, 6))
    f1, f2 = np.zeros(1), np.zeros((1, 2))
    for part in todo:
        if part == "rollout":
            _batch(np.zeros((1, 3)), np.zeros((1, 1)), np.ones(1, np.int64), grid, prm, circ, rect, True, True,
                   np.empty((1, 2, 3)), np.empty((1, 1)), np.empty((1, 1), np.bool_), np.empty((1, 5), np.int64),
                   np.empty((1, 3)), np.empty(1))
        elif part == "gradients":
            _distance_and_gradient(f1, f1, circ, rect, f1.copy(), f1.copy(), f1.copy())
            _map_value_and_gradient(f1, f1, grid, 0.0, 1.0, 0.0, 1.0, 1.0, 1.0, f1.copy(), f1.copy(), f1.copy())
        else:
            lo, hi = np.array([-1.0, 0.1]), np.array([1.0, 1.0])
            _ce_extension(np.zeros(3), np.ones(2), lo, hi, 0.2, 0.5, 1, 2, 2, 2, 1, 0.7, 1e-6, 0.01, False, False,
                          1.0, np.random.default_rng(0), grid, prm, circ, rect)
            xs = np.full((1, 2), 0.5)
            _segment_controls(xs, 1, 0.1)
            n = 1
            _segments(np.zeros(3), xs, 1, np.zeros(2), grid, prm, circ, rect, np.empty(n, np.int64), np.empty(n),
                      np.empty(n), np.empty((n, 3)), np.empty(n), np.empty(n, np.bool_), np.empty(n, np.bool_))
            ce_update(f2, np.arange(1), np.zeros(2), np.eye(2), True, 0.7, 1e-6, False)
            ce_sample(np.zeros(2), np.eye(2), f2, lo, hi, f2.copy(), np.eye(2))
        _WARM.append(part)


_WARM: list[str] = []
