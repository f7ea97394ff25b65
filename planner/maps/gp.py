"""Gaussian-process regression of a cost field (Suh & Oh, eq. 2-4): kernels, posteriors, fitting, prior draws.

A cost map is a continuous function C_map(x, y) over the workspace. It is the posterior mean of a
Gaussian process with the squared-exponential kernel

    k(p, p') = sigma_f^2 exp(-|p - p'|^2 / (2 sigma_l^2)),   observations y_i = f(p_i) + w_i,
    w_i ~ N(0, sigma_w^2),

so it has "infinite resolution" (:class:`~planner.maps.costmap.CostMap` evaluates it on a node grid).

Two posterior solvers give the same numbers (a test checks both against a dense computation):

* :class:`GaussianProcess` for scattered sites: Cholesky factorisation of K + sigma_w^2 I.
* :class:`LatticeGaussianProcess` for sites on a regular lattice: the SE kernel is separable,
  K = sigma_f^2 (K_y kron K_x), so K + sigma_w^2 I is diagonalised by the eigenvectors of the two 1-D
  kernels. The solve costs O(n_x^3 + n_y^3) instead of O((n_x n_y)^3); nothing is inverted explicitly.

Grid evaluation uses separability for both solvers: mean[j, i] = sum_s a_s k_y(y_j, y_s) k_x(x_i, x_s),
one matrix product. The exact scattered-site solver is capped at :data:`EXACT_MAX_SITES`; large surveys
use :mod:`planner.maps.scalable_gp` (structured kernel interpolation), checked against it in the tests.

A risk-aware map plans on :class:`RiskAdjustedModel`, the posterior mean plus kappa posterior standard
deviations (:func:`std_on_grid` evaluates the latter on the node grid).

This module knows points and values, nothing of robots or planners.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import linalg, optimize
from scipy.spatial import cKDTree

from planner.util.progress import task

__all__ = [
    "EXACT_MAX_SITES",
    "GaussianProcess",
    "Hyperparameters",
    "LatticeGaussianProcess",
    "RiskAdjustedModel",
    "as_points",
    "dense_neg_lml_and_gradient",
    "fit_hyperparameters",
    "sample_prior_lattice",
    "sample_prior_sites",
    "se_kernel",
    "se_kernel_1d",
    "sq_dist_1d",
    "std_on_grid",
    "sym_eig",
]


@dataclass(frozen=True)
class Hyperparameters:
    """Squared-exponential kernel and noise parameters.

    sigma_f2: signal variance sigma_f^2 (cost units^2).
    length_scale2: squared length scale sigma_l^2 (m^2); the paper uses 5.0.
    noise_var: observation noise variance sigma_w^2 (cost units^2).
    """

    sigma_f2: float
    length_scale2: float
    noise_var: float

    def as_log_vector(self) -> np.ndarray:
        return np.log([self.sigma_f2, self.length_scale2, self.noise_var])

    @classmethod
    def from_log_vector(cls, log_theta: np.ndarray) -> Hyperparameters:
        sf2, l2, sn2 = np.exp(np.asarray(log_theta, dtype=float))
        return cls(float(sf2), float(l2), float(sn2))


def sq_dist_1d(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a[:, None] - b[None, :]) ** 2


def se_kernel_1d(a: np.ndarray, b: np.ndarray, length_scale2: float) -> np.ndarray:
    """Unit-variance 1-D SE kernel matrix exp(-(a_i - b_j)^2 / (2 l^2)), shape (len(a), len(b))."""
    return np.exp(-sq_dist_1d(np.asarray(a, float), np.asarray(b, float)) / (2.0 * length_scale2))


def se_kernel(a: np.ndarray, b: np.ndarray, sigma_f2: float, length_scale2: float) -> np.ndarray:
    """SE kernel matrix of eq. (4) between point sets a (n, 2) and b (m, 2), shape (n, m)."""
    a = as_points(a, "a")
    b = as_points(b, "b")
    d2 = sq_dist_1d(a[:, 0], b[:, 0]) + sq_dist_1d(a[:, 1], b[:, 1])
    return sigma_f2 * np.exp(-d2 / (2.0 * length_scale2))


def as_points(points: np.ndarray, name: str = "points") -> np.ndarray:
    arr = np.asarray(points, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name}: expected an array of shape (N, 2) of (x, y) in m, got shape {arr.shape}")
    return arr


EXACT_MAX_SITES = 10_000  # the exact solver's cap: its n x n kernel matrix takes 8 n^2 bytes (0.8 GB here)


class GaussianProcess:
    """GP posterior on scattered sites, eq. (2) and (3), by Cholesky solves.

    The prior mean is the constant ``prior_mean`` (for measurements, their sample mean, so the map reverts
    to the data's level away from the data instead of to zero; the paper's eq. 2 is the special case 0).
    At most :data:`EXACT_MAX_SITES` sites (ValueError above; :mod:`planner.maps.scalable_gp` scales further).
    """

    def __init__(self, sites: np.ndarray, values: np.ndarray, hyper: Hyperparameters, prior_mean: float = 0.0) -> None:
        self.sites = as_points(sites, "sites")
        if len(self.sites) > EXACT_MAX_SITES:
            raise ValueError(f"sites: the exact GP takes at most {EXACT_MAX_SITES} sites, got {len(self.sites)}")
        self.values = np.asarray(values, dtype=float).ravel()
        if self.values.shape[0] != self.sites.shape[0]:
            raise ValueError(f"values: expected {self.sites.shape[0]} values, got {self.values.shape[0]}")
        self.hyper = hyper
        self.prior_mean = float(prior_mean)
        gram = se_kernel(self.sites, self.sites, hyper.sigma_f2, hyper.length_scale2)
        gram[np.diag_indices_from(gram)] += hyper.noise_var
        self._chol = linalg.cho_factor(gram, lower=True)
        self.weights = linalg.cho_solve(self._chol, self.values - self.prior_mean)

    def mean(self, points: np.ndarray) -> np.ndarray:
        k_star = se_kernel(as_points(points), self.sites, self.hyper.sigma_f2, self.hyper.length_scale2)
        return self.prior_mean + k_star @ self.weights

    def variance(self, points: np.ndarray, chunk: int = 4096) -> np.ndarray:
        p = as_points(points)
        out = np.empty(len(p))
        for a in range(0, len(p), chunk):  # chunks bound the (chunk x n) cross-kernel's memory
            k_star = se_kernel(p[a : a + chunk], self.sites, self.hyper.sigma_f2, self.hyper.length_scale2)
            v = linalg.solve_triangular(self._chol[0], k_star.T, lower=True)
            out[a : a + chunk] = self.hyper.sigma_f2 - np.sum(v * v, axis=0)
        return out

    def mean_on_grid(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """Posterior mean on the node grid ys x xs, shape (len(ys), len(xs)), by separability."""
        l2 = self.hyper.length_scale2
        ky = se_kernel_1d(ys, self.sites[:, 1], l2)
        kx = se_kernel_1d(xs, self.sites[:, 0], l2)
        return self.prior_mean + self.hyper.sigma_f2 * (ky * self.weights[None, :]) @ kx.T

    def log_marginal_likelihood(self) -> float:
        return _dense_lml(self.sites, self.values - self.prior_mean, self.hyper)


def dense_neg_lml_and_gradient(d2: np.ndarray, centred: np.ndarray, log_theta: np.ndarray) -> tuple[float, np.ndarray]:
    """-log marginal likelihood and its gradient in log(sigma_f^2, sigma_l^2, sigma_w^2).

    ``d2`` is the sites' squared-distance matrix. d(-LML)/d theta = -1/2 tr((a a^T - K^-1) dK/d theta) with
    a = K^-1 y; dK/d log sigma_f^2 = sigma_f^2 R, dK/d log sigma_l^2 = sigma_f^2 R * d2 / (2 sigma_l^2),
    dK/d log sigma_w^2 = sigma_w^2 I, where R is the unit-variance kernel matrix.
    """
    sf2, l2, sn2 = np.exp(log_theta)
    unit = np.exp(-d2 / (2.0 * l2))
    gram = sf2 * unit
    gram[np.diag_indices_from(gram)] += sn2
    try:  # in place where possible: four n x n arrays at most (d2, unit, the factor, a a^T - K^-1)
        chol = linalg.cholesky(gram, lower=True, overwrite_a=True, check_finite=False)
    except linalg.LinAlgError:
        return np.inf, np.zeros(3)
    alpha = linalg.cho_solve((chol, True), centred, check_finite=False)
    n = centred.size
    nll = float(0.5 * centred @ alpha + np.sum(np.log(np.diag(chol))) + 0.5 * n * np.log(2 * np.pi))
    inv, info = linalg.lapack.dpotri(chol, lower=1, overwrite_c=1)  # K^-1, lower triangle
    if info != 0:
        return np.inf, np.zeros(3)
    inner = np.outer(alpha, alpha)
    lower = np.tril_indices(n)
    inner[lower] -= inv[lower]
    inner.T[lower] = inner[lower]  # a a^T - K^-1, symmetric
    grad = -0.5 * np.array(
        [
            sf2 * np.einsum("ij,ij->", inner, unit),
            sf2 * np.einsum("ij,ij,ij->", inner, unit, d2) / (2.0 * l2),
            sn2 * np.trace(inner),
        ]
    )
    return nll, grad


def _dense_lml(sites: np.ndarray, centred: np.ndarray, hyper: Hyperparameters) -> float:
    gram = se_kernel(sites, sites, hyper.sigma_f2, hyper.length_scale2)
    gram[np.diag_indices_from(gram)] += hyper.noise_var
    try:
        chol = linalg.cholesky(gram, lower=True)
    except linalg.LinAlgError:
        return -np.inf
    alpha = linalg.cho_solve((chol, True), centred)
    n = centred.size
    return float(-0.5 * centred @ alpha - np.sum(np.log(np.diag(chol))) - 0.5 * n * np.log(2 * np.pi))


class LatticeGaussianProcess:
    """GP posterior for observations on the regular lattice ys x xs (values[j, i] at (xs[i], ys[j])).

    Same posterior as :class:`GaussianProcess` on the flattened lattice, solved in the Kronecker
    eigenbasis: K + s I = (Q_y kron Q_x)(sigma_f^2 L_y kron L_x + s I)(Q_y kron Q_x)^T.
    """

    def __init__(
        self, xs: np.ndarray, ys: np.ndarray, values: np.ndarray, hyper: Hyperparameters, prior_mean: float = 0.0
    ) -> None:
        self.xs = np.asarray(xs, dtype=float)
        self.ys = np.asarray(ys, dtype=float)
        self.values = np.asarray(values, dtype=float)
        if self.values.shape != (self.ys.size, self.xs.size):
            raise ValueError(
                f"values: expected shape (len(ys), len(xs)) = ({self.ys.size}, {self.xs.size}), got {self.values.shape}"
            )
        self.hyper = hyper
        self.prior_mean = float(prior_mean)
        self._lx, self._qx = sym_eig(se_kernel_1d(self.xs, self.xs, hyper.length_scale2))
        self._ly, self._qy = sym_eig(se_kernel_1d(self.ys, self.ys, hyper.length_scale2))
        self._spectrum = hyper.sigma_f2 * np.outer(self._ly, self._lx) + hyper.noise_var
        centred = self.values - self.prior_mean
        rotated = self._qy.T @ centred @ self._qx
        self._rotated = rotated
        self.weights = self._qy @ (rotated / self._spectrum) @ self._qx.T  # (ny, nx)

    def mean(self, points: np.ndarray) -> np.ndarray:
        p = as_points(points)
        l2 = self.hyper.length_scale2
        ky = se_kernel_1d(p[:, 1], self.ys, l2)
        kx = se_kernel_1d(p[:, 0], self.xs, l2)
        return self.prior_mean + self.hyper.sigma_f2 * np.einsum("nj,ji,ni->n", ky, self.weights, kx)

    def variance(self, points: np.ndarray) -> np.ndarray:
        p = as_points(points)
        l2 = self.hyper.length_scale2
        a = se_kernel_1d(p[:, 1], self.ys, l2) @ self._qy  # (N, ny)
        b = se_kernel_1d(p[:, 0], self.xs, l2) @ self._qx  # (N, nx)
        sf2 = self.hyper.sigma_f2
        quad = np.einsum("nj,ji,ni->n", a * a, 1.0 / self._spectrum, b * b)
        return sf2 - sf2 * sf2 * quad

    def mean_on_grid(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        l2 = self.hyper.length_scale2
        ky = se_kernel_1d(ys, self.ys, l2)
        kx = se_kernel_1d(xs, self.xs, l2)
        return self.prior_mean + self.hyper.sigma_f2 * ky @ self.weights @ kx.T

    def log_marginal_likelihood(self) -> float:
        return _lattice_lml(self._rotated, self._lx, self._ly, self.hyper)


def sym_eig(matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    vals, vecs = linalg.eigh(matrix)
    return np.clip(vals, 0.0, None), vecs


def _lattice_lml(rotated: np.ndarray, lx: np.ndarray, ly: np.ndarray, hyper: Hyperparameters) -> float:
    spectrum = hyper.sigma_f2 * np.outer(ly, lx) + hyper.noise_var
    n = spectrum.size
    return float(-0.5 * np.sum(rotated**2 / spectrum) - 0.5 * np.sum(np.log(spectrum)) - 0.5 * n * np.log(2 * np.pi))


def fit_hyperparameters(
    sites: np.ndarray | tuple[np.ndarray, np.ndarray],
    values: np.ndarray,
    rng: np.random.Generator,
    restarts: int = 5,
    bounds: dict[str, tuple[float, float]] | None = None,
) -> Hyperparameters:
    """Maximise the log marginal likelihood over (sigma_f^2, sigma_l^2, sigma_w^2) with L-BFGS-B.

    ``sites`` is either scattered points (n, 2) with ``values`` (n,), or a lattice ``(xs, ys)`` with
    ``values`` (len(ys), len(xs)). The optimisation runs in log-parameters from one data-driven start
    (the data variance, a tenth of the extent, one percent noise) and ``restarts`` starts drawn uniformly
    in the log-bounds from ``rng``; the best optimum wins. Default bounds, relative to the data:
    sigma_f^2 in [1e-3, 1e2] var(y); sigma_l^2 in [(spacing / 2)^2, extent^2]; sigma_w^2 in
    [1e-8, 1] var(y), where spacing is the smallest site spacing and extent the largest side. For
    scattered sites the gradient is analytic (one Cholesky factor and inverse per step); at most
    :data:`EXACT_MAX_SITES` sites (:func:`planner.maps.scalable_gp.fit_hyperparameters_vecchia` scales further).
    """
    values = np.asarray(values, dtype=float)
    var_y = float(np.var(values)) or 1.0
    prior_mean = float(np.mean(values))
    if isinstance(sites, tuple):
        xs, ys = (np.asarray(s, dtype=float) for s in sites)
        spacing = min(np.min(np.diff(xs)), np.min(np.diff(ys)))
        extent = max(np.ptp(xs), np.ptp(ys))
        qx_cache: dict[float, tuple] = {}
        jac = False

        def neg_lml(log_theta: np.ndarray) -> float:
            hyper = Hyperparameters.from_log_vector(log_theta)
            key = round(float(log_theta[1]), 12)
            if key not in qx_cache:
                lx, qx = sym_eig(se_kernel_1d(xs, xs, hyper.length_scale2))
                ly, qy = sym_eig(se_kernel_1d(ys, ys, hyper.length_scale2))
                qx_cache.clear()
                qx_cache[key] = (lx, ly, qy.T @ (values - prior_mean) @ qx)
            lx, ly, rotated = qx_cache[key]
            return -_lattice_lml(rotated, lx, ly, hyper)
    else:
        pts = as_points(sites, "sites")
        if len(pts) > EXACT_MAX_SITES:
            raise ValueError(f"sites: the exact fit takes at most {EXACT_MAX_SITES} sites, got {len(pts)}")
        d2 = sq_dist_1d(pts[:, 0], pts[:, 0]) + sq_dist_1d(pts[:, 1], pts[:, 1])
        spacing = float(cKDTree(pts).query(pts, k=2)[0][:, 1].min())
        extent = float(max(np.ptp(pts[:, 0]), np.ptp(pts[:, 1])))
        centred = values.ravel() - prior_mean
        jac = True

        def neg_lml(log_theta: np.ndarray) -> tuple[float, np.ndarray]:
            return dense_neg_lml_and_gradient(d2, centred, log_theta)

    spacing = max(spacing, 1e-6)
    b = {
        "sigma_f2": (1e-3 * var_y, 1e2 * var_y),
        "length_scale2": ((spacing / 2) ** 2, max(extent, spacing) ** 2),
        "noise_var": (1e-8 * var_y, var_y),
    }
    if bounds:
        b.update(bounds)
    log_bounds = [tuple(np.log(b[k])) for k in ("sigma_f2", "length_scale2", "noise_var")]
    starts = [
        np.clip(
            np.log([var_y, (extent / 10) ** 2, 0.01 * var_y]),
            [lo for lo, _ in log_bounds],
            [hi for _, hi in log_bounds],
        )
    ]
    for _ in range(restarts):
        starts.append(np.array([rng.uniform(lo, hi) for lo, hi in log_bounds]))
    best: optimize.OptimizeResult | None = None
    with task("cost map: hyperparameter fit", len(starts), "starts") as bar:
        for x0 in starts:
            res = optimize.minimize(neg_lml, x0, method="L-BFGS-B", jac=jac, bounds=log_bounds)
            if np.isfinite(res.fun) and (best is None or res.fun < best.fun):
                best = res
            bar.update()
            if best is not None:
                bar.describe(f"best log likelihood {-best.fun:.6g}")
    if best is None:
        raise ValueError("hyperparameter fit failed: the log marginal likelihood is not finite anywhere")
    return Hyperparameters.from_log_vector(best.x)


def sample_prior_lattice(
    xs: np.ndarray, ys: np.ndarray, sigma_f2: float, length_scale2: float, rng: np.random.Generator
) -> np.ndarray:
    """One exact draw of the zero-mean SE-kernel GP prior on the lattice ys x xs, shape (ny, nx).

    cov(vec F) = sigma_f^2 (K_y kron K_x) is factored as (A_y kron A_x)(A_y kron A_x)^T with
    A = Q sqrt(L) from each 1-D kernel's eigendecomposition, so F = sqrt(sigma_f^2) A_y Z A_x^T.
    """
    ly, qy = sym_eig(se_kernel_1d(ys, ys, length_scale2))
    lx, qx = sym_eig(se_kernel_1d(xs, xs, length_scale2))
    z = rng.standard_normal((len(ys), len(xs)))
    return np.sqrt(sigma_f2) * (qy * np.sqrt(ly)) @ z @ (qx * np.sqrt(lx)).T


def sample_prior_sites(
    sites: np.ndarray, sigma_f2: float, length_scale2: float, rng: np.random.Generator
) -> np.ndarray:
    """One exact draw of the zero-mean SE-kernel GP prior at scattered sites (n, 2), shape (n,)."""
    vals, vecs = sym_eig(se_kernel(sites, sites, sigma_f2, length_scale2))
    return (vecs * np.sqrt(vals)) @ rng.standard_normal(len(vals))


def _linear_weights(fine: np.ndarray, coarse: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For sorted coarse indices into the fine axis (first and last included): cell index and weight."""
    c = np.clip(np.searchsorted(coarse, fine, side="right") - 1, 0, len(coarse) - 2)
    return c, (fine - coarse[c]) / (coarse[c + 1] - coarse[c])


def std_on_grid(model, xs: np.ndarray, ys: np.ndarray, spacing: float | None = None) -> np.ndarray:
    """Posterior standard deviation of a GP ``model`` on the node grid ys x xs, shape (len(ys), len(xs)).

    The variance is evaluated by ``model.variance`` on every k-th node in each direction (and the last
    one), k = floor(spacing / node spacing), and the standard deviation is interpolated bilinearly in
    between: a pointwise variance costs O(n^2) for the exact GP. The standard deviation varies on the
    scale of sigma_l, except in the dip at each measurement, about sigma_l sigma_w / sigma_f wide, so the
    default ``spacing`` (m) is sigma_l / 16 x min(1, 4 sigma_w / sigma_f) (a test measures the error).
    """
    xs, ys = np.asarray(xs, dtype=float), np.asarray(ys, dtype=float)
    if spacing is None:
        h = model.hyper
        spacing = math.sqrt(h.length_scale2) / 16 * min(1.0, 4 * math.sqrt(h.noise_var / h.sigma_f2))
    hx = (xs[-1] - xs[0]) / max(len(xs) - 1, 1)
    hy = (ys[-1] - ys[0]) / max(len(ys) - 1, 1)
    cx = np.unique(np.append(np.arange(0, len(xs), max(1, int(spacing / hx))), len(xs) - 1))
    cy = np.unique(np.append(np.arange(0, len(ys), max(1, int(spacing / hy))), len(ys) - 1))
    gx, gy = np.meshgrid(xs[cx], ys[cy])
    coarse = np.sqrt(np.clip(model.variance(np.column_stack([gx.ravel(), gy.ravel()])), 0.0, None))
    coarse = coarse.reshape(len(cy), len(cx))
    if len(cx) > 1:
        c, t = _linear_weights(np.arange(len(xs)), cx)
        coarse = coarse[:, c] * (1 - t) + coarse[:, c + 1] * t
    if len(cy) > 1:
        c, t = _linear_weights(np.arange(len(ys)), cy)
        coarse = coarse[c, :] * (1 - t)[:, None] + coarse[c + 1, :] * t[:, None]
    return coarse


class RiskAdjustedModel:
    """mean + kappa x standard deviation of a GP model: the raw surface of a risk-aware cost map.

    Planning on it (Suh & Oh plan on the mean only) makes ground that the data barely constrain look
    expensive in proportion to kappa (dimensionless, >= 0). ``mean`` is the pointwise exact surface,
    ``mean_on_grid`` uses :func:`std_on_grid`.
    """

    def __init__(self, base, kappa: float) -> None:
        if not (math.isfinite(kappa) and kappa >= 0):
            raise ValueError(f"kappa: expected a finite number >= 0, got {kappa}")
        self.base = base
        self.kappa = float(kappa)
        self.hyper = base.hyper

    def mean(self, points: np.ndarray) -> np.ndarray:
        return self.base.mean(points) + self.kappa * np.sqrt(np.clip(self.base.variance(points), 0.0, None))

    def variance(self, points: np.ndarray) -> np.ndarray:
        return self.base.variance(points)

    def mean_on_grid(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        return self.base.mean_on_grid(xs, ys) + self.kappa * std_on_grid(self.base, xs, ys)
