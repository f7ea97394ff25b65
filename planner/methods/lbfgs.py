"""Projected limited-memory BFGS for box-bounded smooth minimisation, stateless and interruptible.

Written for whole-plan refinement (:mod:`planner.methods.refine`): it must stop between two evaluations
when a budget says so and return its last accepted iterate, which scipy's L-BFGS-B cannot do.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["lbfgs"]


def _two_loop(g: np.ndarray, pairs: list[tuple[np.ndarray, np.ndarray, float]]) -> np.ndarray:
    """The L-BFGS direction -H g from the stored (s, y, 1 / y.s) pairs (Nocedal & Wright, Alg. 7.4)."""
    q = g.copy()
    alphas = []
    for s, y, rho in reversed(pairs):
        a = rho * float(s @ q)
        alphas.append(a)
        q -= a * y
    if pairs:
        s, y, _ = pairs[-1]
        q *= float(s @ y) / float(y @ y)
    for (s, y, rho), a in zip(pairs, reversed(alphas), strict=True):
        q += (a - rho * float(y @ q)) * s
    return -q


def lbfgs(
    fg,
    x0: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    max_iter: int,
    stop=None,
    memory: int = 20,
    max_ls: int = 20,
    first_step: float = 0.02,
    ftol: float = 2.2e-9,
    gtol: float = 1e-5,
    on_iteration=None,
) -> tuple[np.ndarray, float, int, str]:
    """Minimise ``fg(x) -> (f, grad)`` from ``x0`` within the box [lower, upper] (inf for no bound).

    Projected limited-memory BFGS: the two-loop direction on the variables not held at a bound, a step
    along it projected onto the box, and a bracketing line search for the weak Wolfe conditions (so every
    stored pair has s.y > 0). ``stop()`` is asked before every evaluation: when it says True the search
    ends with the last accepted iterate (one evaluation is the longest it waits). ``first_step``: the
    length (inf-norm) of the first step, in the units of x. Stops after ``max_iter`` iterations, when the
    relative decrease falls below ``ftol`` or the projected gradient below ``gtol``. ``on_iteration(x,
    it)``: called with each accepted iterate and the number of iterations done. Returns (x, f, iterations,
    status)."""
    x = np.clip(np.asarray(x0, dtype=float), lower, upper)
    f, g = fg(x)
    pairs: list[tuple[np.ndarray, np.ndarray, float]] = []
    it = 0
    status = "iterations"
    c1, c2 = 1e-4, 0.9
    while it < max_iter:
        held = ((x <= lower) & (g > 0)) | ((x >= upper) & (g < 0))
        gf = np.where(held, 0.0, g)
        if not np.any(np.abs(gf) > gtol):
            status = "converged"
            break
        d = _two_loop(gf, pairs)
        d[held] = 0.0
        slope = float(gf @ d)
        if not slope < 0:  # not a descent direction: restart from the gradient
            pairs.clear()
            d, slope = -gf, -float(gf @ gf)
        step = 1.0 if pairs else first_step / float(np.max(np.abs(d)))
        lo, hi = 0.0, math.inf
        accepted = None
        for _ in range(max_ls):
            if stop is not None and stop():
                return x, f, it, "stopped"
            xn = np.clip(x + step * d, lower, upper)
            fn, gn = fg(xn)
            if not (np.isfinite(fn) and fn <= f + c1 * step * slope):
                hi = step
            elif float(gn @ d) < c2 * slope:
                lo = step
            else:
                accepted = (xn, fn, gn)
                break
            step = 0.5 * (lo + hi) if math.isfinite(hi) else 2.0 * step
            if math.isfinite(fn) and fn < f:  # a decrease without the curvature condition: keep the best
                accepted = (xn, fn, gn)
        if accepted is None:
            status = "line search"
            break
        xn, fn, gn = accepted
        s, y = xn - x, gn - g
        sy = float(s @ y)
        if sy > 1e-12 * float(np.sqrt((s @ s) * (y @ y))):
            pairs.append((s, y, 1.0 / sy))
            if len(pairs) > memory:
                pairs.pop(0)
        it += 1
        decrease = f - fn
        x, f, g = xn, fn, gn
        if on_iteration is not None:
            on_iteration(x, it)
        if decrease <= ftol * max(abs(f), abs(fn), 1.0):
            status = "converged"
            break
    return x, f, it, status
