"""Compiled edge tests of the OMPL peers: a Dubins edge's validity and cost in one numba call each.

OMPL's own motion check calls back into Python for every state along an edge; the peers' motion
validator instead hands the edge's two end states to :func:`edge_free` and the objective's
``motionCost`` to :func:`edge_cost`, which rebuild the shortest Dubins path in compiled code (OMPL's
``DubinsStateSpace::dubins``: the six words LSL, RSR, RSL, LSR, RLR, LRL, the first shortest in that
order) and walk it. The caller compares the length with OMPL's ``distance`` and falls back to OMPL's
``interpolate`` when they differ (a tie between two words), so an edge is never checked along another
path than the one OMPL stores; a test checks the sampled states against ``interpolate``.

Validity (:func:`edge_free`): the states every <= ``step`` m of arc, both ends included (OMPL's discrete
check skips the first, already valid as a state; here it is checked in the same world as the rest),
each inside the free extent and at signed distance > ``zone`` from every obstacle, with the kernel's
Lipschitz screen (:mod:`planner.model.kernel`): after an exact distance with slack d - zone, the next
floor(slack / spacing) states cannot be in a zone and are skipped. With ``zone`` and the extent grown by
step / 2 (``OmplParams.certify_edges``) every point of the continuous edge is within step / 2 of a
checked state (arc length >= chord), so the whole edge is provably free in the real world.

Cost (:func:`edge_cost`): the trapezoid of the running cost alpha + C_map (+ w_Phi Phi) every <= ``step``
m of arc, divided by the speed (cost x s), the same sum as the Python objective's.
"""

from __future__ import annotations

import math

import numpy as np

from planner.model import kernel
from planner.model.kernel import (
    PRM_ALPHA,
    PRM_CX0,
    PRM_CX1,
    PRM_CY0,
    PRM_CY1,
    PRM_HX,
    PRM_HY,
    PRM_NU,
    PRM_PHIW,
    PRM_V,
    PRM_ZONE,
    jit,
)

__all__ = ["dubins_word", "edge_cost", "edge_free", "edge_points", "point_free", "warm_up"]

TWO_PI = 2.0 * math.pi
DUBINS_EPS = 1e-6  # OMPL's DUBINS_EPS: a zero-length path below it
DUBINS_ZERO = -1e-7  # OMPL's DUBINS_ZERO: the square root's argument may dip this far below 0
# segment kinds of each word (0 left, 1 straight, 2 right), in OMPL's order of dubinsPathType
WORDS = np.array([[0, 1, 0], [2, 1, 2], [2, 1, 0], [0, 1, 2], [2, 0, 2], [0, 2, 0]], dtype=np.int64)


@jit
def _mod2pi(a):
    """a wrapped to [0, 2 pi), OMPL's mod2pi (values within its zero tolerances become 0)."""
    if DUBINS_ZERO < a < 0.0:
        return 0.0
    v = a - TWO_PI * math.floor(a / TWO_PI)
    if TWO_PI - v < 0.5 * DUBINS_EPS:
        v = 0.0
    return v


@jit
def dubins_word(x1, y1, t1, x2, y2, t2, rho):
    """The shortest Dubins path from (x1, y1, t1) to (x2, y2, t2) (m, rad) at turning radius rho (m):
    (word index into WORDS, the three segment lengths in radii)."""
    dx, dy = x2 - x1, y2 - y1
    d = math.sqrt(dx * dx + dy * dy) / rho
    th = math.atan2(dy, dx)
    alpha = _mod2pi(t1 - th)
    beta = _mod2pi(t2 - th)
    if d < DUBINS_EPS and abs(alpha - beta) < DUBINS_EPS:
        return 0, 0.0, d, 0.0
    ca, sa, cb, sb = math.cos(alpha), math.sin(alpha), math.cos(beta), math.sin(beta)
    best, bt, bp, bq, blen = -1, 0.0, 0.0, 0.0, np.inf
    for w in range(6):
        ok = False
        t = p = q = 0.0
        if w == 0:  # LSL
            tmp = 2.0 + d * d - 2.0 * (ca * cb + sa * sb - d * (sa - sb))
            if tmp >= DUBINS_ZERO:
                theta = math.atan2(cb - ca, d + sa - sb)
                t, p, q, ok = _mod2pi(-alpha + theta), math.sqrt(max(tmp, 0.0)), _mod2pi(beta - theta), True
        elif w == 1:  # RSR
            tmp = 2.0 + d * d - 2.0 * (ca * cb + sa * sb - d * (sb - sa))
            if tmp >= DUBINS_ZERO:
                theta = math.atan2(ca - cb, d - sa + sb)
                t, p, q, ok = _mod2pi(alpha - theta), math.sqrt(max(tmp, 0.0)), _mod2pi(-beta + theta), True
        elif w == 2:  # RSL
            tmp = d * d - 2.0 + 2.0 * (ca * cb + sa * sb - d * (sa + sb))
            if tmp >= DUBINS_ZERO:
                p = math.sqrt(max(tmp, 0.0))
                theta = math.atan2(ca + cb, d - sa - sb) - math.atan2(2.0, p)
                t, q, ok = _mod2pi(alpha - theta), _mod2pi(beta - theta), True
        elif w == 3:  # LSR
            tmp = -2.0 + d * d + 2.0 * (ca * cb + sa * sb + d * (sa + sb))
            if tmp >= DUBINS_ZERO:
                p = math.sqrt(max(tmp, 0.0))
                theta = math.atan2(-ca - cb, d + sa + sb) - math.atan2(-2.0, p)
                t, q, ok = _mod2pi(-alpha + theta), _mod2pi(-beta + theta), True
        elif w == 4:  # RLR
            tmp = 0.125 * (6.0 - d * d + 2.0 * (ca * cb + sa * sb + d * (sa - sb)))
            if abs(tmp) < 1.0:
                p = TWO_PI - math.acos(tmp)
                theta = math.atan2(ca - cb, d - sa + sb)
                t = _mod2pi(alpha - theta + 0.5 * p)
                q, ok = _mod2pi(alpha - beta - t + p), True
        else:  # LRL
            tmp = 0.125 * (6.0 - d * d + 2.0 * (ca * cb + sa * sb - d * (sa - sb)))
            if abs(tmp) < 1.0:
                p = TWO_PI - math.acos(tmp)
                theta = math.atan2(-ca + cb, d + sa - sb)
                t = _mod2pi(-alpha + theta + 0.5 * p)
                q, ok = _mod2pi(beta - alpha - t + p), True
        if ok and t + p + q < blen:
            best, bt, bp, bq, blen = w, t, p, q, t + p + q
    return best, bt, bp, bq


@jit
def _advance(x, y, phi, kind, v):
    """Move (x, y, phi) (radii, rad) by v radii along a segment of ``kind`` (0 left, 1 straight, 2 right)."""
    if kind == 0:
        return x + math.sin(phi + v) - math.sin(phi), y - math.cos(phi + v) + math.cos(phi), phi + v
    if kind == 2:
        return x - math.sin(phi - v) + math.sin(phi), y + math.cos(phi - v) - math.cos(phi), phi - v
    return x + v * math.cos(phi), y + v * math.sin(phi), phi


@jit
def _walk(x1, y1, t1, rho, word, segs, n, xs, ys):
    """The n states at equal arc spacing along the path (both ends), positions (m) into xs, ys."""
    total = segs[0] + segs[1] + segs[2]
    # pose at the start of each segment
    px, py, pp = 0.0, 0.0, t1
    sx = np.empty(3)
    sy = np.empty(3)
    sp = np.empty(3)
    for k in range(3):
        sx[k], sy[k], sp[k] = px, py, pp
        px, py, pp = _advance(px, py, pp, WORDS[word, k], segs[k])
    k = 0
    start = 0.0
    for i in range(n):
        s = total * i / (n - 1) if n > 1 else 0.0
        while k < 2 and s > start + segs[k]:
            start += segs[k]
            k += 1
        v = min(max(s - start, 0.0), segs[k])
        x, y, _ = _advance(sx[k], sy[k], sp[k], WORDS[word, k], v)
        xs[i] = x1 + rho * x
        ys[i] = y1 + rho * y


@jit
def _count(length, step):
    return max(2, int(math.ceil(length / step)) + 1)


@jit
def edge_points(x1, y1, t1, x2, y2, t2, rho, step):
    """(xs, ys, length m) of the states every <= step m of arc along the edge, both ends included."""
    word, t, p, q = dubins_word(x1, y1, t1, x2, y2, t2, rho)
    segs = np.array([t, p, q])
    length = rho * (t + p + q)
    n = _count(length, step)
    xs, ys = np.empty(n), np.empty(n)
    _walk(x1, y1, t1, rho, word, segs, n, xs, ys)
    return xs, ys, length


@jit
def point_free(x, y, circ, rect, zone, wx0, wx1, wy0, wy1):
    """True when (x, y) (m) is inside [wx0, wx1] x [wy0, wy1] and at signed distance > zone (m) from every
    obstacle (World.is_free_xy's rule)."""
    if x < wx0 or x > wx1 or y < wy0 or y > wy1:
        return False
    return kernel._obstacle_distance(x, y, circ, rect) > zone


@jit
def edge_free(x1, y1, t1, x2, y2, t2, rho, step, circ, rect, zone, wx0, wx1, wy0, wy1):
    """(free, length m, distances evaluated): whether every state every <= step m of arc along the edge,
    both ends included, passes :func:`point_free` (module docstring: the Lipschitz screen)."""
    xs, ys, length = edge_points(x1, y1, t1, x2, y2, t2, rho, step)
    n = len(xs)
    h = length / (n - 1)
    skip_until = -1
    evaluated = 0
    for i in range(n):
        x, y = xs[i], ys[i]
        if x < wx0 or x > wx1 or y < wy0 or y > wy1:
            return False, length, evaluated
        if i <= skip_until:
            continue
        slack = kernel._obstacle_distance(x, y, circ, rect) - zone
        evaluated += 1
        if slack <= 0.0:
            return False, length, evaluated
        if h > 0.0:
            skip_until = i + int((slack - kernel.ZONE_EPS_M) / h)
    return True, length, evaluated


@jit
def edge_cost(x1, y1, t1, x2, y2, t2, rho, step, grid, prm, circ, rect):
    """(cost x s, length m): the edge's running-cost integral, the trapezoid every <= step m of arc
    divided by the speed, and the edge's length."""
    xs, ys, length = edge_points(x1, y1, t1, x2, y2, t2, rho, step)
    n = len(xs)
    inv_hx, inv_hy = 1.0 / prm[PRM_HX], 1.0 / prm[PRM_HY]
    phiw = prm[PRM_PHIW]
    acc = 0.0
    for i in range(n):
        d = kernel._obstacle_distance(xs[i], ys[i], circ, rect) if phiw != 0.0 else 0.0
        c = kernel._running_cost(
            xs[i],
            ys[i],
            d,
            grid,
            prm[PRM_CX0],
            prm[PRM_CX1],
            prm[PRM_CY0],
            prm[PRM_CY1],
            inv_hx,
            inv_hy,
            prm[PRM_ALPHA],
            phiw,
            prm[PRM_ZONE],
            prm[PRM_NU],
        )
        acc += 0.5 * c if i == 0 or i == n - 1 else c
    return acc * (length / (n - 1)) / prm[PRM_V], length


def warm_up() -> None:
    """Compile (first time on a machine) or load from numba's cache every function here, on a tiny
    problem: the forkserver calls it once, so that no child pays it inside its budget."""
    grid, prm, circ, rect = kernel.tiny_problem()
    point_free(0.0, 0.0, circ, rect, 0.1, -1.0, 1.0, -1.0, 1.0)
    edge_free(0.0, 0.0, 0.0, 1.0, 0.5, 1.0, 0.5, 0.05, circ, rect, 0.1, -1.0, 1.0, -1.0, 1.0)
    edge_cost(0.0, 0.0, 0.0, 1.0, 0.5, 1.0, 0.5, 0.05, grid, prm, circ, rect)
