"""The cross-entropy extension of CE-RRT (Suh & Oh, Algorithm 2) and the Gaussian CE update and sampling
that CEPP shares, compiled on the trajectory kernel (:mod:`planner.model.kernel`).

A sample is a sequence of m segments (turn rate u rad/s, duration d s); :func:`segment_controls` turns
samples into controls at t_s, :func:`evaluate_segments` scores them with the kernel, and
:func:`ce_extension` runs one whole extension in a single compiled call: sampling from the run's numpy
``Generator`` in numpy's own order, conversion, evaluation, both elite layers and the Gaussian update.
:func:`limit_turns` scales a sample's total turn back to at most ``max_total`` rad (a sample that circles
in cheap ground is never an extension), like the box clipping of the segment bounds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.model.kernel import PRM_S, PRM_TS, as_arg, jit, tiny_problem, trajectory

__all__ = [
    "SegmentBatch",
    "ce_extension",
    "ce_sample",
    "ce_update",
    "evaluate_segments",
    "limit_turns",
    "segment_controls",
    "warm_up",
]


@jit
def _rint(v):
    """Round half to even, as numpy.rint."""
    f = math.floor(v)
    r = v - f
    if r > 0.5 or (r == 0.5 and f % 2.0 == 1.0):
        f += 1.0
    return f


@jit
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


@jit
def _segment_kmax(xs, m, ts):
    kmax = 1
    for i in range(xs.shape[0]):
        total = 0.0
        for j in range(m):
            total += xs[i, m + j]
        kmax = max(kmax, int(_rint(total / ts)))
    return kmax


@jit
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


@jit
def _segments(start, xs, m, target, grid, prm, circ, rect, length, cost, mean_cost, end, end_dist, reached, collided):
    """Evaluate segment vectors xs (N, 2M) from ``start``: each cut at its first infeasible period and at
    its first state in the goal disk; fills the per-sample outputs (see evaluate_segments)."""
    ts = prm[PRM_TS]
    kmax = _segment_kmax(xs, m, ts)
    u = np.empty(kmax)
    st = np.empty((kmax + 1, 3))
    sc = np.empty(kmax)
    sf = np.zeros(kmax, np.bool_)
    work = np.empty((4, int(prm[PRM_S]) + 1))
    # a run-time True: a constant would be typed Literal[bool] and compile a second copy of trajectory
    stop = xs.shape[0] >= 0
    for i in range(xs.shape[0]):
        k = _fill_segment_controls(xs[i], m, ts, u)
        r = trajectory(start[0], start[1], start[2], u, k, grid, prm, circ, rect, stop, stop, st, sc, sf, work)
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


@jit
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


@jit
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


@jit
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


@jit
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


@jit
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


@jit
def _ce_extension(
    start,
    target,
    lo,
    hi,
    d_init0,
    d_init1,
    m,
    n,
    n_iter,
    eta_a,
    eta_b,
    smoothing,
    reg,
    collapse,
    rank_by_cost,
    diagonal,
    max_turn,
    rng,
    grid,
    prm,
    circ,
    rect,
):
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
        _segments(start, x, m, target, grid, prm, circ, rect, length, cost, mean_cost, end, end_dist, reached, collided)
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
        raise ValueError(
            f"segments: expected shape (N, {2 * n_segments}) of (u_1..u_M rad/s, d_1..d_M s) with "
            f"M = {n_segments}, got {xs.shape}"
        )
    if not np.all(np.isfinite(xs)) or (xs.size and xs[:, n_segments:].min() < 0):
        raise ValueError("segments: expected finite controls and non-negative durations (s)")
    return as_arg(xs)


def segment_controls(x: np.ndarray, n_segments: int, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Segment vectors (N, 2M) -> controls (N, K_max) rad/s and lengths K (N,), the rule of
    :func:`evaluate_segments` (periods beyond a sample's own length repeat its last control)."""
    return _segment_controls(_as_segments(x, n_segments), n_segments, float(ts))


def evaluate_segments(objective, start: np.ndarray, x: np.ndarray, n_segments: int, target: np.ndarray) -> SegmentBatch:
    """Roll out and score segment vectors (N, 2M) = (u_1..u_M rad/s, d_1..d_M s) from ``start`` (3,): the
    controls of period k are those of the segment containing its midpoint, K = max(1, rint(sum d / t_s));
    each sample is cut at its first infeasible period and at its first state inside the goal disk, and its
    end's distance to ``target`` (x, y) is reported."""
    xs = _as_segments(x, n_segments)
    x0 = as_arg(objective.car.as_batch(start, np.zeros(1))[0][0])
    tg = as_arg(np.ravel(target)[:2])
    n = len(xs)
    out = SegmentBatch(
        np.empty(n, np.int64),
        np.empty(n),
        np.empty(n),
        np.empty((n, 3)),
        np.empty(n),
        np.empty(n, bool),
        np.empty(n, bool),
    )
    _segments(
        x0,
        xs,
        n_segments,
        tg,
        *objective.kernel_problem.args(),
        out.length,
        out.cost,
        out.mean_cost,
        out.end,
        out.end_dist,
        out.reached,
        out.collided,
    )
    return out


def ce_extension(
    objective,
    start: np.ndarray,
    target: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    d_init: tuple[float, float],
    n_segments: int,
    n_iterations: int,
    eta_a: int,
    eta_b: int,
    smoothing: float,
    collapse_std: float,
    rng: np.random.Generator,
    n_samples: int,
    *,
    rank_by_cost: bool = False,
    diagonal: bool = False,
    max_turn: float = np.inf,
    reg: float = 1e-6,
):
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
    lo, hi = as_arg(lo), as_arg(hi)
    if lo.shape != (dim,) or hi.shape != (dim,):
        raise ValueError(f"lo, hi: expected shape ({dim},), got {lo.shape} and {hi.shape}")
    if not 1 <= eta_b <= eta_a <= n_samples or n_iterations < 1:
        raise ValueError(
            f"expected 1 <= eta_b <= eta_a <= n_samples and n_iterations >= 1, got eta_b {eta_b}, "
            f"eta_a {eta_a}, n_samples {n_samples}, n_iterations {n_iterations}"
        )
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
    x0 = as_arg(objective.car.as_batch(start, np.zeros(1))[0][0])
    tg = as_arg(np.ravel(target)[:2])
    return _ce_extension(
        x0,
        tg,
        lo,
        hi,
        float(d_init[0]),
        float(d_init[1]),
        int(n_segments),
        int(n_samples),
        int(n_iterations),
        int(eta_a),
        int(eta_b),
        float(smoothing),
        float(reg),
        float(collapse_std),
        bool(rank_by_cost),
        bool(diagonal),
        float(max_turn),
        rng,
        *objective.kernel_problem.args(),
    )


_WARM: list[bool] = []


def warm_up() -> None:
    """Compile (the first time on a machine) or load from the cache the CE functions, on the kernel's
    :func:`~planner.model.kernel.tiny_problem`; CE planners call it when they are built."""
    if _WARM:
        return
    grid, prm, circ, rect = tiny_problem()
    f2 = np.zeros((1, 2))
    lo, hi = np.array([-1.0, 0.1]), np.array([1.0, 1.0])
    _ce_extension(
        np.zeros(3),
        np.ones(2),
        lo,
        hi,
        0.2,
        0.5,
        1,
        2,
        2,
        2,
        1,
        0.7,
        1e-6,
        0.01,
        False,
        False,
        1.0,
        np.random.default_rng(0),
        grid,
        prm,
        circ,
        rect,
    )
    xs = np.full((1, 2), 0.5)
    _segment_controls(xs, 1, 0.1)
    n = 1
    _segments(
        np.zeros(3),
        xs,
        1,
        np.zeros(2),
        grid,
        prm,
        circ,
        rect,
        np.empty(n, np.int64),
        np.empty(n),
        np.empty(n),
        np.empty((n, 3)),
        np.empty(n),
        np.empty(n, np.bool_),
        np.empty(n, np.bool_),
    )
    ce_update(f2, np.arange(1), np.zeros(2), np.eye(2), True, 0.7, 1e-6, False)
    ce_sample(np.zeros(2), np.eye(2), f2, lo, hi, f2.copy(), np.eye(2))
    _WARM.append(True)
