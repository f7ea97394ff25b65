"""The statistics of a validation: exact (Clopper-Pearson) intervals for proportions and quantiles of every
measure."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["QUANTILES", "clopper_pearson", "proportion", "quantiles", "summarise"]

QUANTILES = (0.05, 0.5, 0.95)


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """The exact two-sided interval for a binomial proportion with ``k`` successes in ``n`` trials: the
    alpha/2 quantile of Beta(k, n - k + 1) (0 when k = 0) and the 1 - alpha/2 quantile of Beta(k + 1, n - k)
    (1 when k = n), alpha = 1 - confidence."""
    from scipy.stats import beta

    if n < 1 or not 0 <= k <= n:
        raise ValueError(f"clopper_pearson: expected 0 <= k <= n, n >= 1, got k={k}, n={n}")
    alpha = 1.0 - confidence
    lo = 0.0 if k == 0 else float(beta.ppf(alpha / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1 - alpha / 2, k + 1, n - k))
    return lo, hi


def proportion(flags: Sequence[bool], confidence: float = 0.95) -> dict[str, Any]:
    """{k, n, p, lo, hi} of the True entries of ``flags`` (interval: :func:`clopper_pearson`)."""
    n, k = len(flags), int(sum(bool(f) for f in flags))
    lo, hi = clopper_pearson(k, n, confidence) if n else (math.nan, math.nan)
    return {"k": k, "n": n, "p": k / n if n else math.nan, "lo": lo, "hi": hi, "confidence": confidence}


def quantiles(values: Sequence[float]) -> dict[str, float]:
    """min, q05, q50, q95 (linear interpolation) and max of the finite values; NaN if there are none."""
    x = np.asarray([v for v in values if v is not None], dtype=float)
    x = x[np.isfinite(x)]
    if not x.size:
        return {"min": math.nan, "q05": math.nan, "q50": math.nan, "q95": math.nan, "max": math.nan, "n": 0}
    q = np.quantile(x, QUANTILES)
    return {
        "min": float(x.min()),
        "q05": float(q[0]),
        "q50": float(q[1]),
        "q95": float(q[2]),
        "max": float(x.max()),
        "n": int(x.size),
    }


def summarise(rows: Sequence[Mapping[str, Any]], measures: Sequence[str]) -> tuple[dict, dict]:
    """(intervals, quantiles) of trial rows: success, collision and stall proportions with their intervals,
    and the quantiles of each measure."""
    intervals = {
        "success": proportion([r["success"] for r in rows]),
        "collision": proportion([r["collided"] for r in rows]),
        "stall": proportion([r["stalled"] for r in rows]),
    }
    return intervals, {m: quantiles([r[m] for r in rows]) for m in measures}
