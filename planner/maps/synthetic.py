"""Synthetic surveys: a GP-prior field over a large area and noisy measurements of it at drone-like points.

The field is one exact draw of the zero-mean SE-kernel prior, sampled on a regular lattice of spacing
sigma_l / :data:`FIELD_RATIO` by the FFT square-root factor of
:class:`~planner.maps.lattice_factor.LatticeFactor` (covariance exact to ~1e-17; O(m log m), a 3000 x 3000
lattice in about a second), plus a constant ``level``. Measurements read the field by Keys' cubic
convolution between lattice nodes (third-order accurate, about 1e-4 sigma_f at this spacing) and add white
noise of variance ``noise_var``. Sites: ``"lawnmower"``, the boustrophedon flight lines of a survey drone
(lines ``line_spacing`` apart along y, a point every ``len / n`` m of track, GNSS jitter of standard
deviation ``jitter`` in both axes), or ``"uniform"``, independent uniform points. Both are clipped to the
extent.

This module knows points and values, nothing of robots or planners.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.maps.lattice_factor import LatticeFactor, factor_period
from planner.maps.scalable_gp import _interpolation_1d, _lattice_axis

__all__ = ["FIELD_RATIO", "PATTERNS", "SyntheticSurvey", "field_lattice", "survey_bytes", "synthetic_survey"]

FIELD_RATIO = 8.0  # the field's lattice spacing = sigma_l / FIELD_RATIO
PATTERNS = ("lawnmower", "uniform")


@dataclass(frozen=True)
class SyntheticSurvey:
    """Measurements (``points`` (n, 2) in m, ``values`` (n,)) of the field ``field`` (len(ys), len(xs)),
    the true surface on the lattice ``xs`` x ``ys`` (m)."""

    points: np.ndarray
    values: np.ndarray
    xs: np.ndarray
    ys: np.ndarray
    field: np.ndarray


def field_lattice(extent: tuple[float, float, float, float], length_scale2: float) -> tuple[np.ndarray, np.ndarray]:
    """The axes (xs, ys; m) of the lattice the field is drawn on over ``extent``: spacing sigma_l / FIELD_RATIO."""
    h = math.sqrt(length_scale2) / FIELD_RATIO
    return _lattice_axis(extent[0], extent[1], h), _lattice_axis(extent[2], extent[3], h)


def survey_bytes(n: int, extent: tuple[float, float, float, float], length_scale2: float) -> int:
    """Peak bytes :func:`synthetic_survey` allocates: drawing the field, the factor's real symbol (half a
    period), the white noise, its half spectrum and the filtered period (3.5 real period arrays), then the
    lattice cut from it; measuring it, the field beside the survey's sites, their jitter, track coordinates,
    interpolation indices and weights and the sums (26 doubles a measurement)."""
    xs, ys = field_lattice(extent, length_scale2)
    _, (ny, nx) = factor_period(len(ys), len(xs), FIELD_RATIO)
    real, lattice = 8 * ny * nx, 8 * len(xs) * len(ys)
    return int(max(3.5 * real, 2.5 * real + lattice, lattice + 26 * 8 * n))


def _positive(name: str, value: float, allow_zero: bool = False) -> float:
    value = float(value)
    if not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        raise ValueError(f"{name}: expected a finite number {'>=' if allow_zero else '>'} 0, got {value:g}")
    return value


def synthetic_survey(
    n: int,
    extent: tuple[float, float, float, float],
    sigma_f2: float,
    length_scale2: float,
    noise_var: float,
    rng: np.random.Generator,
    *,
    level: float = 0.0,
    pattern: str = "lawnmower",
    line_spacing: float | None = None,
    jitter: float = 0.5,
) -> SyntheticSurvey:
    """``n`` noisy measurements of one prior draw over ``extent`` (xmin, xmax, ymin, ymax; m), seeded by ``rng``.

    sigma_f2 (cost units^2), length_scale2 (m^2) and noise_var (cost units^2) are the kernel and noise; the
    field is ``level`` plus the draw. ``line_spacing`` (m) defaults to sigma_l (lawnmower), ``jitter`` (m)
    is the sites' position noise. Raises ValueError naming the bad argument, in one line.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n: expected a whole number of measurements >= 1, got {n!r}")
    if len(extent) != 4 or not all(math.isfinite(float(v)) for v in extent):
        raise ValueError(f"extent: expected four finite numbers xmin, xmax, ymin, ymax, got {extent!r}")
    xmin, xmax, ymin, ymax = map(float, extent)
    if not (xmax > xmin and ymax > ymin):
        raise ValueError(f"extent: expected xmin < xmax and ymin < ymax, got {extent!r}")
    sigma_f2 = _positive("sigma_f2", sigma_f2)
    length_scale2 = _positive("length_scale2", length_scale2)
    noise_var = _positive("noise_var", noise_var, allow_zero=True)
    jitter = _positive("jitter", jitter, allow_zero=True)
    if not math.isfinite(float(level)):
        raise ValueError(f"level: expected a finite number, got {level!r}")
    if pattern not in PATTERNS:
        raise ValueError(f"pattern: expected one of {', '.join(PATTERNS)}, got {pattern!r}")
    ell = math.sqrt(length_scale2)
    spacing = ell if line_spacing is None else _positive("line_spacing", line_spacing)
    xs, ys = field_lattice((xmin, xmax, ymin, ymax), length_scale2)
    if len(xs) * len(ys) > 4e8:
        raise ValueError(
            f"length_scale2: sigma_l = {ell:.3g} m needs a field lattice of {len(xs)} x {len(ys)} nodes over "
            "the extent (at most 4e8)"
        )
    field = LatticeFactor(len(ys), len(xs), FIELD_RATIO, math.sqrt(sigma_f2)).sample(rng)
    if pattern == "uniform":
        pts = np.column_stack([rng.uniform(xmin, xmax, n), rng.uniform(ymin, ymax, n)])
    else:
        lines = max(1, int(math.floor((ymax - ymin) / spacing)) + 1)
        width = xmax - xmin
        s = (np.arange(n) + 0.5) * (lines * width / n)  # arc length along the whole track
        line = np.minimum((s // width).astype(np.int64), lines - 1)
        along = s - line * width
        x = np.where(line % 2 == 0, xmin + along, xmax - along)
        y = ymin + (line + 0.5) * ((ymax - ymin) / lines)
        pts = np.column_stack([x, y]) + jitter * rng.standard_normal((n, 2))
        pts = np.clip(pts, [xmin, ymin], [xmax, ymax])
    fx, wx = _interpolation_1d(pts[:, 0], xs)
    fy, wy = _interpolation_1d(pts[:, 1], ys)
    values = np.zeros(n)
    for j in range(4):
        for i in range(4):
            values += wy[:, j] * wx[:, i] * field[fy + j, fx + i]
    values += level + math.sqrt(noise_var) * rng.standard_normal(n)
    return SyntheticSurvey(pts, values, xs, ys, field + level)
