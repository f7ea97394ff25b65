"""Falsification and the margin to failure.

**Falsification** (``--falsify MEASURE``): a cross-entropy search for the worst case of one measure over the
box of the varied conditions (each uniform key's [LO, HI], each normal key's MU +- 3 SIGMA, fixed keys held),
with exactly as many simulations as the Monte Carlo it is compared with, in ``rounds`` rounds (default
min(8, budget // 25)): round 0 is a Latin hypercube over the box (30 % of the budget); each middle round
draws 80 % from a Gaussian (full covariance, clipped to the box) and 20 % from a fresh Latin hypercube (it
keeps exploring); the Gaussian is fitted to the elites -- the best max(5, 10 %) of all points seen -- and
smoothed (0.7 new + 0.3 old, mean and covariance), each axis' spread kept >= 1 % of the box; the last round
(15 %) refines locally around the best point so far (spread min(5 % of the box, the fitted one)). The best
point ever evaluated is returned. Deterministic for a seed. The measures and their worst direction:
``max_error_m``, ``rms_error_m``, ``energy_j``, ``J_ratio`` maximised, ``min_clearance_m`` minimised.
:func:`cross_entropy_search` works on any batch function (tests plant a worst case in a pure function).

**Margin to failure** (``--margin KEY --level P``): the smallest value of KEY in its range at which the
failure probability's Monte Carlo **point estimate** (failures / N, N = ``--trials``; failure = not success)
exceeds P, found by bisection (``steps`` halvings after both ends), KEY held at each point and the other
keys varied as given; each point uses the same trial seeds (common random numbers). Every point is reported
with its Clopper-Pearson 95 % interval. It assumes failure grows with KEY; if the low end already fails, the
margin is the low end (``below_range``), if the high end does not, there is none in the range (``None``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from sim.validation.conditions import VarySpec
from sim.validation.stats import clopper_pearson

__all__ = ["FALSIFY_MEASURES", "cross_entropy_search", "margin_bisection"]

# measure -> +1 maximised (worse when larger), -1 minimised
FALSIFY_MEASURES = {"max_error_m": 1, "rms_error_m": 1, "min_clearance_m": -1, "energy_j": 1, "J_ratio": 1}
INITIAL_SHARE = 0.3  # round 0: a Latin hypercube over the box of this share of the budget
REFINE_SHARE = 0.15  # the last round: a local Gaussian around the incumbent
UNIFORM_SHARE = 0.2  # of every middle round: fresh Latin-hypercube points (keeps exploring)
ELITE_FRACTION = 0.1  # elites: this share of all points seen, at least ELITE_MIN
ELITE_MIN = 5
SMOOTHING = 0.7  # new = SMOOTHING * elite fit + (1 - SMOOTHING) * previous (mean and covariance)
MIN_SPREAD = 0.01  # each axis' standard deviation >= this share of the box
REFINE_SPREAD = 0.05  # the refinement's standard deviation: this share of the box, at most the elites'


def _lhs(rng: np.random.Generator, m: int, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """A random Latin hypercube of m points in the box (each axis' m strata hit once)."""
    strata = np.argsort(rng.random((m, lo.size)), axis=0)
    return lo + (strata + rng.random((m, lo.size))) / m * (hi - lo)


def cross_entropy_search(
    f: Callable[[np.ndarray], np.ndarray],
    lo: Sequence[float],
    hi: Sequence[float],
    budget: int,
    seed: int = 0,
    rounds: int | None = None,
    maximize: bool = True,
) -> dict[str, Any]:
    """Search the box [lo, hi] for the worst (largest if ``maximize``, else smallest) value of ``f`` with
    exactly ``budget`` evaluations. ``f`` maps an (m, d) array of points to (m,) values (NaN counts as
    not worst). Returns {"x", "value", "index", "xs", "values", "rounds"} (every point evaluated, in
    order; ``rounds`` the size of each round)."""
    lo_a, hi_a = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    if lo_a.ndim != 1 or lo_a.shape != hi_a.shape or np.any(lo_a > hi_a) or budget < 1:
        raise ValueError("cross_entropy_search: expected lo <= hi of one shape and budget >= 1")
    rounds = rounds or max(1, min(8, budget // 25))
    sizes = _round_sizes(budget, rounds)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xCE]))
    d, width = lo_a.size, hi_a - lo_a
    floor = np.diag((MIN_SPREAD * width) ** 2)
    sign = 1.0 if maximize else -1.0
    xs, vals = np.empty((0, d)), np.empty(0)
    mean, cov = (lo_a + hi_a) / 2, np.diag((width / 2) ** 2)
    for r, m in enumerate(sizes):
        if r == 0:
            x = _lhs(rng, m, lo_a, hi_a)
        elif r == len(sizes) - 1 and len(sizes) > 2:
            best = xs[int(np.argmax(np.where(np.isfinite(vals), sign * vals, -np.inf)))]
            spread = np.minimum(REFINE_SPREAD * width, np.sqrt(np.diag(cov)))
            x = np.clip(best + spread * rng.standard_normal((m, d)), lo_a, hi_a)
        else:
            n_u = int(round(UNIFORM_SHARE * m))
            gauss = rng.multivariate_normal(mean, cov, size=m - n_u, method="eigh")
            x = np.vstack([np.clip(gauss, lo_a, hi_a), _lhs(rng, n_u, lo_a, hi_a)])
        v = np.asarray(f(x), dtype=float).reshape(m)
        xs, vals = np.vstack([xs, x]), np.concatenate([vals, v])
        score = np.where(np.isfinite(vals), sign * vals, -np.inf)
        n_elite = min(len(vals), max(ELITE_MIN, int(math.ceil(ELITE_FRACTION * len(vals)))))
        elite = xs[np.argsort(-score, kind="stable")[:n_elite]]
        fit = np.atleast_2d(np.cov(elite, rowvar=False, bias=True))
        mean = SMOOTHING * elite.mean(axis=0) + (1 - SMOOTHING) * mean
        cov = SMOOTHING * fit + (1 - SMOOTHING) * cov + floor
    score = np.where(np.isfinite(vals), sign * vals, -np.inf)
    best = int(np.argmax(score))
    return {"x": xs[best], "value": float(vals[best]), "index": best, "xs": xs, "values": vals, "rounds": sizes}


def _round_sizes(budget: int, rounds: int) -> list[int]:
    """Round 0 INITIAL_SHARE of the budget, the last (with >= 3 rounds) REFINE_SHARE, the rest even."""
    if rounds == 1:
        return [budget]
    first = max(1, int(round(INITIAL_SHARE * budget)))
    last = max(1, int(round(REFINE_SHARE * budget))) if rounds > 2 else 0
    middle = rounds - 1 - (1 if last else 0)
    rest = budget - first - last
    if rest < middle:  # a tiny budget: even rounds
        return [s for s in (budget // rounds + (1 if r < budget % rounds else 0) for r in range(rounds)) if s]
    sizes = [first] + [rest // middle + (1 if r < rest % middle else 0) for r in range(middle)]
    return sizes + ([last] if last else [])


def search_box(specs: Sequence[VarySpec]) -> tuple[list[VarySpec], np.ndarray, np.ndarray, dict[str, float]]:
    """(searched specs, lo, hi, fixed values): the keys with a non-empty range are searched."""
    searched = [s for s in specs if s.bounds[1] > s.bounds[0]]
    fixed = {s.key: s.cast(s.a) for s in specs if s.bounds[1] <= s.bounds[0]}
    lo = np.array([s.bounds[0] for s in searched], dtype=float)
    hi = np.array([s.bounds[1] for s in searched], dtype=float)
    return searched, lo, hi, fixed


def margin_bisection(
    failures_at: Callable[[float], tuple[int, int]], lo: float, hi: float, level: float, steps: int = 6
) -> dict[str, Any]:
    """The smallest x in [lo, hi] with failures / n > ``level`` (see the module docstring), by bisection.
    ``failures_at(x)`` returns (failures, n). Returns {"margin", "below_range", "points": [{x, k, n, p, lo,
    hi}] in evaluation order, "bracket": (last passing x, first failing x)}."""
    points: list[dict[str, Any]] = []

    def fails(x: float) -> bool:
        k, n = failures_at(x)
        ci = clopper_pearson(k, n)
        points.append({"x": float(x), "k": k, "n": n, "p": k / n, "lo": ci[0], "hi": ci[1]})
        return k / n > level

    if fails(lo):
        return {"margin": float(lo), "below_range": True, "points": points, "bracket": (None, float(lo))}
    if not fails(hi):
        return {"margin": None, "below_range": False, "points": points, "bracket": (float(hi), None)}
    a, b = float(lo), float(hi)
    for _ in range(steps):
        mid = 0.5 * (a + b)
        if fails(mid):
            b = mid
        else:
            a = mid
    return {"margin": b, "below_range": False, "points": points, "bracket": (a, b)}
