"""Gaussian-process regression for large surveys: 10^3 to 10^6 scattered measurements in seconds.

The exact solver (:class:`~planner.maps.gp.GaussianProcess`) factorises the n x n kernel matrix: O(n^3)
time, O(n^2) memory, and every step of the hyperparameter fit repeats it. Above :data:`SCALABLE_ABOVE`
measurements the map source uses this module instead; the tests check each piece against the exact GP.
Why each method, and the accuracy and timings measured: docs/design/scalable-gp.md.

* **Posterior mean: structured kernel interpolation** (SKI, Wilson & Nickisch 2015, the "KISS-GP" of
  GPyTorch). The measurements are interpolated onto a regular lattice U by Keys' cubic convolution (16
  weights each: W is n x m and sparse), so K_XX ~ W K_UU W^T with K_UU the exact SE kernel on the
  lattice. The posterior mean at the lattice is K_UU W^T (W K_UU W^T + s I)^-1 y, and pushing W^T
  through the inverse turns it into an m-dimensional problem in S = W^T W and W^T y. It is solved
  whitened, for a factor K_UU = L L^T: (s I + L^T S L) z = L^T W^T y, mean = L z, by preconditioned
  conjugate gradients, S applied as W^T (W .) (16 n multiplications each way). Up to
  :data:`KRONECKER_MAX` nodes a side L = K_UU^1/2 in the Kronecker eigenbasis that
  :class:`~planner.maps.gp.LatticeGaussianProcess` uses (a step costs ~8 m_side^3 flops), preconditioned
  by diag(s + (n / m) Lambda), the exact inverse for a uniform survey. Above, up to :data:`MAX_LATTICE`,
  L is the FFT square-root factor of :mod:`planner.maps.lattice_factor` (a Gaussian convolution from the
  lattice extended by ~6.5 sigma_l / h nodes each side, K_UU to ~1e-17; a step costs four FFTs of the
  extended lattice), preconditioned by a density-weighted circulant inverse (:class:`_FFTSystem`). Off
  the lattice the mean is interpolated like the data (cubic convolution). Lattice spacing sigma_l / 6
  (:data:`LATTICE_RATIO`), relative residual 1e-8 on the Kronecker path and 1e-6 on the FFT path
  (:data:`SKI_TOLERANCE`). Cubic convolution errs to third order in the spacing,
  where binning the measurements to cell centres would err to first order; the error grows as the noise
  vanishes (the kernel's interpolation error is amplified by up to sigma_f^2 / sigma_w^2).
* **Hyperparameters: the grouped Vecchia approximation of the likelihood** (Vecchia 1988; Guinness
  2018): the measurements are cut into blocks of 64 neighbours, the blocks put in maximin order, and
  each block is modelled jointly given the 384 measurements of its 6 nearest earlier blocks, so the log
  likelihood is a sum of Gaussian terms of size 448, batched, deterministic and smooth, O(n) per
  evaluation. sigma_f^2 is profiled out in closed form; scipy's L-BFGS-B works on (sigma_l^2, s / sigma_f^2)
  from the best local minima of a coarse grid search. The likelihood is flat along sigma_f^2 ~ sigma_l^2,
  so the approximation must be close; smaller blocks and one-point Vecchia were less accurate, and the SKI
  likelihood needs a conjugate-gradient solve and a log-determinant estimate per evaluation. Above
  :data:`FIT_POINTS` measurements the fit uses all the measurements of randomly chosen tiles (a sixteenth
  of the survey's extent on a side), as long as that covers an eighth of the survey (beyond, the tiles are
  thinned at random): a uniform thinning would lower the density, and for a real field, to which the SE
  kernel is only an approximation, the maximum-likelihood length scale and noise depend on it.
* **Posterior variance (risk-aware maps): the local exact posterior.** The variance at x is computed
  exactly from the :data:`VARIANCE_NEIGHBOURS` measurements nearest to x. Conditioning on fewer data can
  only increase a Gaussian's variance, so this is an upper bound of the exact posterior variance (the
  cautious side for a risk-aware planner); it is exact where the survey is sparse, which is where the
  variance matters, and too large where the survey is dense and the variance small.

Only numpy and scipy (plus threadpoolctl, one pure-Python module, to hold their BLAS to one thread): GPyTorch and GPflow
would bring PyTorch or TensorFlow (several hundred MB) for the same algorithms.

This module knows points and values, nothing of robots or planners.
"""

from __future__ import annotations

import functools
import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from scipy import optimize, sparse
from scipy.spatial import cKDTree
from threadpoolctl import threadpool_limits

from planner.maps.gp import Hyperparameters, as_points, se_kernel_1d, sym_eig
from planner.maps.lattice_factor import LatticeFactor, factor_period
from planner.util.cpus import usable_cpus
from planner.util.heap import reused_large_blocks
from planner.util.progress import task

__all__ = [
    "FIT_POINTS",
    "LATTICE_RATIO",
    "MAX_LATTICE",
    "SCALABLE_ABOVE",
    "SKI_TOLERANCE",
    "VARIANCE_NEIGHBOURS",
    "SKIGaussianProcess",
    "fit_hyperparameters_vecchia",
    "local_variance",
    "ski_lattice",
    "ski_solve_bytes",
    "vecchia_log_likelihood",
]

SCALABLE_ABOVE = 1000  # measurements; "auto" uses the exact GP up to this many, the scalable one above
LATTICE_RATIO = 6.0  # SKI lattice spacing = sigma_l / LATTICE_RATIO
MAX_LATTICE = 4096  # SKI lattice nodes per side at most (FFT path: a CG step costs six FFTs of ~MAX_LATTICE^2)
KRONECKER_MAX = 700  # SKI lattice nodes a side up to which the Kronecker eigenbasis solves (~8 side^3 flops a step)
# conjugate-gradient relative residual of each path: where the mean is converged well below the SKI
# interpolation error (~4e-4 of the map's range; the FFT path at 1e-6 is within 3.3e-5 of its converged
# mean, measured at 1 km: docs/design/scalable-gp.md), the FFT path's steps costing ~1 s at 3 000 a side
SKI_TOLERANCE = {"kronecker": 1e-8, "fft": 1e-6}
FIT_POINTS = 8000  # measurements used by the hyperparameter fit at most
VECCHIA_BLOCK = 64  # Vecchia fit: points per block
VECCHIA_CONDITIONING = 6  # Vecchia fit: earlier blocks each block is conditioned on (384 points)
VARIANCE_NEIGHBOURS = 64
_GRID_POINTS = 1024  # measurements of the coarse grid search that seeds the fit
_SCREEN_POINTS = 2048  # measurements the fit's starts are screened on before the best is polished on all
_GRID_STEP_L2 = 1.05  # the grid search's step in log(sigma_l^2): a factor 1.7 in sigma_l, whatever the bounds
_CHUNK = 4096  # measurements interpolated at a time (bounds the temporaries of building W to ~1.5 MB)


def _one_blas_thread(fn):
    """Run ``fn`` with one BLAS thread. Its matrices are small (448 x 448 factors, ~250 x 250 products):
    on a loaded machine more BLAS threads make it many times slower, and on an idle one they gain little
    (docs/design/scalable-gp.md)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with threadpool_limits(limits=1, user_api="blas"):
            return fn(*args, **kwargs)

    return wrapper


# ------------------------------------------------------------------------------------ interpolation
def _cubic_weights(t: np.ndarray) -> np.ndarray:
    """Keys' cubic convolution weights (a = -1/2) of the nodes p-1, p, p+1, p+2 for offsets t in [0, 1).

    The interpolant reproduces quadratics exactly and is accurate to third order in the spacing.
    """
    t = np.asarray(t, dtype=float)
    t2, t3 = t * t, t * t * t
    return np.stack(
        [-0.5 * t3 + t2 - 0.5 * t, 1.5 * t3 - 2.5 * t2 + 1.0, -1.5 * t3 + 2.0 * t2 + 0.5 * t, 0.5 * t3 - 0.5 * t2],
        axis=-1,
    )


def _interpolation_1d(coords: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cubic-convolution stencil of each coordinate on the regular axis u: first node index p - 1 (n,) and
    the 4 weights (n, 4). Coordinates are clamped to [u[1], u[-3]], the range where the stencil fits."""
    h = u[1] - u[0]
    f = np.clip((np.asarray(coords, dtype=float) - u[0]) / h, 1.0, len(u) - 3.0)
    p = np.minimum(np.floor(f).astype(np.int64), len(u) - 4)
    return p - 1, _cubic_weights(f - p)


def _interpolation_matrix_1d(coords: np.ndarray, u: np.ndarray) -> sparse.csr_matrix:
    """(len(coords) x len(u)) sparse matrix of the cubic-convolution weights."""
    first, w = _interpolation_1d(coords, u)
    n = len(first)
    cols = first[:, None] + np.arange(4)[None, :]
    return sparse.csr_matrix((w.reshape(-1), cols.reshape(-1), np.arange(0, 4 * n + 1, 4)), shape=(n, len(u)))


def _interpolation_matrix(points: np.ndarray, ux: np.ndarray, uy: np.ndarray) -> sparse.csr_matrix:
    """W (n x m): cubic-convolution weights of every point on the lattice uy x ux (flattened iy * mx + ix).

    Built :data:`_CHUNK` points at a time into its final arrays: 16 float64 weights and 16 int32 (int64
    beyond 2^31 entries) columns a point, and n + 1 row pointers of the same type (:func:`ski_solve_bytes`).
    """
    mx, my, n = len(ux), len(uy), len(points)
    index_dtype = np.int32 if max(mx * my, 16 * n + 1) < 2**31 else np.int64
    vals = np.empty(16 * n)
    cols = np.empty(16 * n, dtype=index_dtype)
    off = np.arange(4)
    for a in range(0, n, _CHUNK):
        chunk = points[a : a + _CHUNK]
        fx, wx = _interpolation_1d(chunk[:, 0], ux)
        fy, wy = _interpolation_1d(chunk[:, 1], uy)
        sl = slice(16 * a, 16 * (a + len(chunk)))
        cols[sl] = ((fy[:, None, None] + off[None, :, None]) * mx + (fx[:, None, None] + off[None, None, :])).ravel()
        vals[sl] = (wy[:, :, None] * wx[:, None, :]).ravel()
    indptr = np.arange(0, 16 * n + 1, 16, dtype=index_dtype)
    return sparse.csr_matrix((vals, cols, indptr), shape=(n, mx * my), copy=False)


def _lattice_axis(lo: float, hi: float, h: float) -> np.ndarray:
    """Lattice nodes of spacing h covering [lo, hi] with two spare nodes each side (the cubic stencil)."""
    start = lo - 2.0 * h
    count = int(math.ceil((hi - start) / h)) + 3
    return start + h * np.arange(count)


def ski_lattice(
    bounds: tuple[float, float, float, float], hyper: Hyperparameters, ratio: float = LATTICE_RATIO
) -> tuple[np.ndarray, np.ndarray]:
    """The SKI lattice axes (ux, uy) covering ``bounds`` (xmin, xmax, ymin, ymax; m): spacing sigma_l /
    ``ratio``, coarsened to fit :data:`MAX_LATTICE` nodes a side down to sigma_l / 4 (the coarsest the map
    accuracy allows); ValueError beyond."""
    xmin, xmax, ymin, ymax = bounds
    ell = math.sqrt(hyper.length_scale2)
    span = max(xmax - xmin, ymax - ymin)
    h = ell / ratio
    if span / h + 6 > MAX_LATTICE:
        h = span / (MAX_LATTICE - 6)
        if h > ell / 4:
            raise ValueError(
                f"length_scale2: sigma_l = {ell:.3g} m is too short for the SKI lattice over "
                f"{span:.3g} m (at most {MAX_LATTICE} nodes per side at sigma_l / 4)"
            )
    return _lattice_axis(xmin, xmax, h), _lattice_axis(ymin, ymax, h)


def ski_solve_bytes(n: int, mx: int, my: int, ratio: float, method: str = "auto") -> int:
    """Peak bytes the SKI solve allocates for ``n`` measurements on an (my, mx) lattice of spacing
    sigma_l / ``ratio`` (``method`` as :meth:`SKIGaussianProcess._solve` chooses it): W (16 weights and
    16 column indices a measurement, :func:`_interpolation_matrix`) and the solver's arrays at their peak.
    FFT path, in real (R) and half-spectrum complex (C) arrays of the period: the factor's symbol and the
    preconditioner's (C), its two weights (2 R), the iterate, residual and direction (3 R) and, inside a
    step, one FFT's input, spectrum and output (2 R + C) next to one lattice array. Kronecker path: the
    two eigenbases and ten lattice arrays (the spectrum and preconditioner, the three CG vectors and a
    step's five temporaries). Not counted: the ~1.5 MB of temporaries of building W a chunk at a time."""
    m = mx * my
    index = 4 if max(m, 16 * n + 1) < 2**31 else 8
    w_bytes = 16 * n * (8 + index) + (n + 1) * index
    if method == "auto":
        method = "kronecker" if max(mx, my) <= KRONECKER_MAX else "fft"
    if method == "kronecker":
        return int(w_bytes + 8 * (mx * mx + my * my) + 8 * m * 10)
    _, (ny, nx) = factor_period(my, mx, ratio)
    real, half = 8 * ny * nx, 16 * ny * (nx // 2 + 1)
    return int(w_bytes + 2 * half + 7 * real + 8 * m)


def _conjugate_gradients(system, tol: float, max_iterations: int) -> tuple[np.ndarray, int, float]:
    """Preconditioned conjugate gradients on ``system`` (``rhs``, ``apply``, ``precondition``) from zero, to
    the relative residual ``tol``: (solution, iterations, relative residual)."""
    r = system.rhs  # the residual from here: the system keeps no copy
    system.rhs = None
    z = np.zeros_like(r)
    p = system.precondition(r)
    ry = float(np.vdot(r, p))
    norm_rhs = float(np.linalg.norm(r)) or 1.0
    it = 0
    res = float(np.linalg.norm(r)) / norm_rhs
    with task("cost map: SKI solve", None, "iterations") as bar:  # the count to convergence is not known
        while res > tol and it < max_iterations:
            ap = system.apply(p)
            step = ry / float(np.vdot(p, ap))
            z += step * p
            ap *= step
            r -= ap
            del ap
            y = system.precondition(r)
            ry_new = float(np.vdot(r, y))
            p *= ry_new / ry
            p += y
            del y
            ry = ry_new
            it += 1
            res = float(np.linalg.norm(r)) / norm_rhs
            bar.update()
            bar.describe(f"relative residual {res:.1e} (to {tol:.0e})")
    return z, it, res


class _KroneckerSystem:
    """The whitened SKI system with L = K_UU^1/2 = (Q_y kron Q_x) Lambda^1/2 (Q_y kron Q_x)^T, held in the
    rotated basis, where the uniform-survey preconditioner diag(s + (n / m) Lambda) is the exact inverse
    for a uniform survey. A step costs ~8 m_side^3 flops: the small-lattice path."""

    def __init__(self, w: sparse.csr_matrix, b: np.ndarray, ux: np.ndarray, uy: np.ndarray, hyp: Hyperparameters):
        self.w, self.noise = w, hyp.noise_var
        self.lx, self.qx = sym_eig(se_kernel_1d(ux, ux, hyp.length_scale2))
        self.ly, self.qy = sym_eig(se_kernel_1d(uy, uy, hyp.length_scale2))
        self.root = np.sqrt(hyp.sigma_f2 * np.outer(self.ly, self.lx))  # Lambda^1/2, (my, mx)
        # sum(W^T W) = n (each point's weights sum to 1): n / m is the density of a uniform survey
        self.precond = 1.0 / (self.noise + (w.shape[0] / b.size) * self.root**2)
        self.rhs = self.root * (self.qy.T @ b @ self.qx)

    def mean(self, z: np.ndarray) -> np.ndarray:  # L z: K_UU^1/2 z = K_UU W^T alpha
        return self.qy @ (self.root * z) @ self.qx.T

    def apply(self, z: np.ndarray) -> np.ndarray:
        v = self.mean(z)
        sv = (self.w.T @ (self.w @ v.reshape(-1))).reshape(v.shape)
        return self.noise * z + self.root * (self.qy.T @ sv @ self.qx)

    def precondition(self, r: np.ndarray) -> np.ndarray:
        return self.precond * r


class _FFTSystem:
    """The whitened SKI system with the FFT factor L = P G of :class:`~planner.maps.lattice_factor.LatticeFactor`
    (z on the lattice extended by b nodes each side): a step costs four FFTs of the extended lattice, and
    W^T W is applied through W (16 n multiplications each way).

    Preconditioner, density-weighted: M^-1 = X G_rho X + (I - X^2) / s, where G_rho is the circulant
    (s I + rho G^2)^-1 (the exact inverse for a uniform survey of rho measurements a node over the whole
    period), rho the highest local density (measurements a node, W^T 1 smoothed by G^2 over the kernel's
    footprint), and X = diag(sqrt(local density / rho)): where there are no measurements, the extension
    included, the system is s I. Measured iterations: docs/design/scalable-gp.md.
    """

    def __init__(self, w: sparse.csr_matrix, b: np.ndarray, ux: np.ndarray, uy: np.ndarray, hyp: Hyperparameters):
        self.w, self.noise = w, hyp.noise_var
        my, mx = b.shape
        ratio = math.sqrt(hyp.length_scale2) / float(ux[1] - ux[0])
        self.factor = f = LatticeFactor(my, mx, ratio, math.sqrt(hyp.sigma_f2))
        counts = (w.T @ np.ones(w.shape[0])).reshape(my, mx)
        gain = float(f.spectrum[0, 0]) ** 2  # G^2's weights sum to sigma_f^2 g_hat(0)^2: normalise it away
        density = np.clip(f.convolve(f.convolve(f.pad(counts))) / gain, 0.0, None)
        rho = float(density.max())
        self.chi = np.sqrt(density / rho)
        self.gap = (1.0 - density / rho) / self.noise
        del density
        self.symbol = 1.0 / (self.noise + rho * f.spectrum**2)
        self.rhs = f.adjoint(b)

    def mean(self, z: np.ndarray) -> np.ndarray:
        return self.factor.forward(z)

    def apply(self, z: np.ndarray) -> np.ndarray:
        v = self.factor.forward(z).reshape(-1)
        v = self.w.T @ (self.w @ v)
        out = self.factor.adjoint(v.reshape(self.factor.shape))
        del v
        out += self.noise * z
        return out

    def precondition(self, r: np.ndarray) -> np.ndarray:
        out = self.factor.multiply(self.chi * r, self.symbol)
        out *= self.chi
        out += self.gap * r
        return out


class SKIGaussianProcess:
    """GP posterior mean on scattered sites by structured kernel interpolation (see the module docstring).

    Same interface as :class:`~planner.maps.costmap.GaussianProcess` (``mean``, ``mean_on_grid``,
    ``variance``). The mean is the SKI posterior mean, W_* K_UU W^T (W K_UU W^T + s I)^-1 (y - prior):
    the solved lattice mean ``lattice_mean`` (centred, (my, mx)) interpolated like the data, over the
    lattice, which covers the sites and ``extent`` (xmin, xmax, ymin, ymax; points beyond are clamped to
    it). The variance is the local exact posterior variance (:func:`local_variance`). ``iterations`` and
    ``relative_residual`` report the conjugate-gradient solve. Raises ValueError if the length scale is
    too short for :data:`MAX_LATTICE` nodes per side at a spacing of sigma_l / 4 (the coarsest the map
    accuracy allows).
    """

    def __init__(
        self,
        sites: np.ndarray,
        values: np.ndarray,
        hyper: Hyperparameters,
        prior_mean: float = 0.0,
        extent: tuple[float, float, float, float] | None = None,
        *,
        ratio: float = LATTICE_RATIO,
        tol: float | None = None,
        max_iterations: int = 5000,
    ) -> None:
        self.sites = as_points(sites, "sites")
        self.values = np.asarray(values, dtype=float).ravel()
        if self.values.shape[0] != self.sites.shape[0]:
            raise ValueError(f"values: expected {self.sites.shape[0]} values, got {self.values.shape[0]}")
        self.hyper = hyper
        self.prior_mean = float(prior_mean)
        lo, hi = self.sites.min(axis=0), self.sites.max(axis=0)
        if extent is not None:
            lo = np.minimum(lo, [extent[0], extent[2]])
            hi = np.maximum(hi, [extent[1], extent[3]])
        self.ux, self.uy = ski_lattice((float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])), hyper, ratio)
        self.lattice_mean, self.iterations, self.relative_residual = self._solve(tol, max_iterations)

    @classmethod
    def from_state(
        cls,
        sites: np.ndarray,
        values: np.ndarray,
        hyper: Hyperparameters,
        prior_mean: float,
        ux: np.ndarray,
        uy: np.ndarray,
        lattice_mean: np.ndarray,
    ) -> SKIGaussianProcess:
        """Rebuild a solved model (e.g. from the map cache) without solving again."""
        self = cls.__new__(cls)
        self.sites = as_points(sites, "sites")
        self.values = np.asarray(values, dtype=float).ravel()
        self.hyper, self.prior_mean = hyper, float(prior_mean)
        self.ux, self.uy = np.asarray(ux, dtype=float), np.asarray(uy, dtype=float)
        self.lattice_mean = np.asarray(lattice_mean, dtype=float).reshape(len(self.uy), len(self.ux))
        self.iterations, self.relative_residual = 0, float("nan")
        return self

    @_one_blas_thread
    def _solve(self, tol: float | None, max_iterations: int, method: str = "auto") -> tuple[np.ndarray, int, float]:
        """The centred SKI mean at the lattice nodes, K_UU W^T (W K_UU W^T + s I)^-1 (y - prior), by
        preconditioned conjugate gradients on the whitened system (s I + L^T W^T W L) z = L^T W^T (y - prior),
        mean = L z, for a factor K_UU = L L^T: the dense Kronecker eigenbasis up to :data:`KRONECKER_MAX`
        nodes a side (``method`` "kronecker"), the FFT factor above ("fft"). Returns the mean,
        iterations and relative residual."""
        mx, my = len(self.ux), len(self.uy)
        if method == "auto":
            method = "kronecker" if max(mx, my) <= KRONECKER_MAX else "fft"
        if tol is None:
            tol = SKI_TOLERANCE[method]
        w = _interpolation_matrix(self.sites, self.ux, self.uy)
        b = (w.T @ (self.values - self.prior_mean)).reshape(my, mx)
        if method == "kronecker":
            system = _KroneckerSystem(w, b, self.ux, self.uy, self.hyper)
        else:
            system = _FFTSystem(w, b, self.ux, self.uy, self.hyper)
        del b
        with reused_large_blocks():  # a step's FFT temporaries are period-sized: recycled, not mapped afresh
            z, it, res = _conjugate_gradients(system, tol, max_iterations)
            return system.mean(z), it, res

    def mean(self, points: np.ndarray) -> np.ndarray:
        p = as_points(points)
        fx, wx = _interpolation_1d(p[:, 0], self.ux)
        fy, wy = _interpolation_1d(p[:, 1], self.uy)
        off = np.arange(4)
        vals = self.lattice_mean[(fy[:, None, None] + off[None, :, None]), (fx[:, None, None] + off[None, None, :])]
        return self.prior_mean + np.einsum("nj,nji,ni->n", wy, vals, wx)

    def mean_on_grid(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """Posterior mean on the node grid ys x xs, shape (len(ys), len(xs)), by separability."""
        wy = _interpolation_matrix_1d(ys, self.uy)
        wx = _interpolation_matrix_1d(xs, self.ux)
        return self.prior_mean + (wy @ (wx @ self.lattice_mean.T).T)

    def variance(self, points: np.ndarray) -> np.ndarray:
        """Local exact posterior variance (an upper bound of the exact one, see :func:`local_variance`)."""
        return local_variance(self.sites, self.hyper, points)


# ------------------------------------------------------------------------------------ local variance
@_one_blas_thread
def local_variance(
    sites: np.ndarray,
    hyper: Hyperparameters,
    points: np.ndarray,
    neighbours: int = VARIANCE_NEIGHBOURS,
    chunk: int = 2048,
) -> np.ndarray:
    """Posterior variance at ``points`` (N, 2) given only the ``neighbours`` sites nearest to each point.

    Exact when a point has at most ``neighbours`` sites in its reach, an upper bound otherwise (conditioning
    on fewer observations never lowers a Gaussian's variance). Shape (N,), cost units^2.
    """
    sites = as_points(sites, "sites")
    p = as_points(points)
    k = min(int(neighbours), len(sites))
    _, idx = cKDTree(sites).query(p, k=k)
    idx = np.asarray(idx).reshape(len(p), k)
    sf2, l2, noise = hyper.sigma_f2, hyper.length_scale2, hyper.noise_var
    out = np.empty(len(p))
    eye = np.eye(k)
    with task("cost map: local variance", len(p), "points") as bar:
        for a in range(0, len(p), chunk):
            nb = sites[idx[a : a + chunk]]  # (c, k, 2)
            d2 = np.sum((nb[:, :, None, :] - nb[:, None, :, :]) ** 2, axis=-1)
            gram = sf2 * np.exp(-d2 / (2 * l2)) + noise * eye
            ks = sf2 * np.exp(-np.sum((nb - p[a : a + chunk, None, :]) ** 2, axis=-1) / (2 * l2))  # (c, k)
            sol = np.linalg.solve(gram, ks[..., None])[..., 0]
            out[a : a + chunk] = sf2 - np.einsum("ck,ck->c", ks, sol)
            bar.update(len(sol))
    return np.clip(out, 0.0, None)


# ------------------------------------------------------------------------------------ Vecchia fit
def _morton_key(points: np.ndarray, bits: int = 16) -> np.ndarray:
    """Z-order (Morton) key of each point: sorting by it puts points that are close in space together."""
    lo = points.min(axis=0)
    span = max(float(np.max(np.ptp(points, axis=0))), 1e-12)
    q = np.minimum(((points - lo) / span * (2**bits - 1)).astype(np.uint64), np.uint64(2**bits - 1))

    def spread(v: np.ndarray) -> np.ndarray:  # insert a zero bit between the 16 low bits of v
        v = (v | (v << np.uint64(8))) & np.uint64(0x00FF00FF)
        v = (v | (v << np.uint64(4))) & np.uint64(0x0F0F0F0F)
        v = (v | (v << np.uint64(2))) & np.uint64(0x33333333)
        return (v | (v << np.uint64(1))) & np.uint64(0x55555555)

    return spread(q[:, 0]) | (spread(q[:, 1]) << np.uint64(1))


def _maxmin_order(points: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Maximin ordering: a random first point, then always the point farthest from all chosen ones.

    Early points then cover the survey coarsely and late ones fill it in, so the earlier neighbours of
    each see both the large-scale and the fine-scale correlation (Guinness 2018: a far more accurate
    Vecchia approximation than a random order). O(n^2) time, O(n) memory (n = blocks here).
    """
    n = len(points)
    order = np.empty(n, dtype=np.int64)
    order[0] = int(rng.integers(n))
    dist = np.sum((points - points[order[0]]) ** 2, axis=1)
    for k in range(1, n):
        order[k] = i = int(np.argmax(dist))
        np.minimum(dist, np.sum((points - points[i]) ** 2, axis=1), out=dist)
    return order


class _BlockVecchia:
    """Grouped Vecchia approximation (Guinness 2018) of the likelihood of centred values.

    The points are cut into blocks of ``block`` consecutive points in Morton order (compact in space), the
    blocks put in maximin order of their centroids, and each block is modelled jointly, conditioned on all
    points of its ``conditioning`` nearest earlier blocks: log p(y) ~ sum_b log p(y_b | y_N(b)). One
    Cholesky factor of size (conditioning + 1) x block per block, batched; padding entries are decoupled.
    """

    def __init__(
        self,
        points: np.ndarray,
        centred: np.ndarray,
        rng: np.random.Generator,
        block: int = VECCHIA_BLOCK,
        conditioning: int = VECCHIA_CONDITIONING,
    ) -> None:
        n = len(points)
        count = -(-n // block)
        members = np.full((count, block), -1, dtype=np.int64)
        members.reshape(-1)[:n] = np.argsort(_morton_key(points), kind="stable")
        valid_m = members >= 0
        centroids = (
            np.where(valid_m[..., None], points[np.maximum(members, 0)], 0.0).sum(axis=1) / valid_m.sum(axis=1)[:, None]
        )
        order = _maxmin_order(centroids, rng)
        members, centroids = members[order], centroids[order]
        earlier = np.full((count, conditioning), -1, dtype=np.int64)
        for b in range(1, count):  # nearest earlier blocks by centroid (count is at most a few thousand)
            d = np.sum((centroids[:b] - centroids[b]) ** 2, axis=1)
            k = min(conditioning, b)
            earlier[b, :k] = np.argpartition(d, k - 1)[:k] if b > k else np.arange(b)
        cond = np.where(earlier[:, :, None] >= 0, members[np.maximum(earlier, 0)], -1)
        idx = np.concatenate([cond.reshape(count, -1), members], axis=1)  # own block last
        valid = idx >= 0
        safe = np.where(valid, idx, 0)
        pts = points[safe]
        d2 = np.sum((pts[:, :, None, :] - pts[:, None, :, :]) ** 2, axis=-1)
        d2[~(valid[:, :, None] & valid[:, None, :])] = np.inf  # padding: uncorrelated entries
        size = idx.shape[1]
        self.diag = np.arange(size)
        d2[:, self.diag, self.diag] = 0.0
        self.d2 = d2
        self.y = np.where(valid, centred[safe], 0.0)
        self.own = valid[:, size - block :]  # the rows whose conditional densities are summed
        self.first_own = size - block

    def terms(self, length_scale2: float, ratio: float, blocks: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """log of the conditional standard deviations (unit sigma_f^2) and standardised residuals of the
        blocks' own points, flattened over the first ``blocks`` blocks (all by default)."""
        sl = slice(None, blocks)
        c = np.exp(self.d2[sl] * (-0.5 / length_scale2))
        c[:, self.diag, self.diag] += ratio
        low = np.linalg.cholesky(c)
        y = self.y[sl]
        e = np.empty_like(y)
        for k in range(y.shape[1]):  # forward substitution, batched over blocks
            e[:, k] = (y[:, k] - np.einsum("nj,nj->n", low[:, k, :k], e[:, :k])) / low[:, k, k]
        own = self.own[sl]
        rows = self.diag[self.first_own :]
        return np.log(low[:, rows, rows])[own], e[:, self.first_own :][own]

    def profile(self, log_theta: np.ndarray, blocks: int | None = None) -> tuple[float, float]:
        """(-log likelihood at the maximising sigma_f^2, that sigma_f^2), for (log sigma_l^2, log s/sigma_f^2)."""
        try:
            log_sd, e = self.terms(math.exp(log_theta[0]), math.exp(log_theta[1]), blocks)
        except np.linalg.LinAlgError:
            return math.inf, math.nan
        sf2 = float(np.mean(e * e))  # e is standardised by the unit-variance factor already
        if not (sf2 > 0 and np.all(np.isfinite(log_sd))):
            return math.inf, math.nan
        n = len(e)
        return float(np.sum(log_sd)) + 0.5 * n * (math.log(sf2) + 1.0 + math.log(2 * math.pi)), sf2


def _tile_subset(
    points: np.ndarray, count: int, rng: np.random.Generator, tiles: int = 16, min_share: float = 1 / 8
) -> np.ndarray:
    """About ``count`` point indices that keep the survey's local density where possible.

    The bounding box is cut into ``tiles`` x ``tiles`` tiles; tiles are taken in random order until they
    hold ``count`` points and at least ``min_share`` of the occupied tiles; if they then hold more than
    ``count`` points, a uniform random thinning keeps ``count``. So up to count / min_share measurements
    the fit sees the survey's full density on randomly placed tiles; beyond, a thinned density on at
    least an eighth of the area (fewer tiles would leave sigma_f^2 to a handful of patches).
    """
    lo = points.min(axis=0)
    side = max(float(np.max(np.ptp(points, axis=0))) / tiles, 1e-12)
    cell = np.minimum(np.floor((points - lo) / side).astype(np.int64), tiles - 1)
    key = cell[:, 0] * tiles + cell[:, 1]
    order = np.argsort(key, kind="stable")
    uniq, start, sizes = np.unique(key[order], return_index=True, return_counts=True)
    need_tiles = math.ceil(min_share * len(uniq))
    chosen: list[np.ndarray] = []
    total = 0
    for k, t in enumerate(rng.permutation(len(uniq)), start=1):
        chosen.append(order[start[t] : start[t] + sizes[t]])
        total += sizes[t]
        if total >= count and k >= need_tiles:
            break
    picked = np.concatenate(chosen)
    if len(picked) > count:
        picked = rng.choice(picked, count, replace=False)
    return np.sort(picked)


def vecchia_log_likelihood(
    sites: np.ndarray, values: np.ndarray, hyper: Hyperparameters, prior_mean: float, rng: np.random.Generator
) -> float:
    """Grouped Vecchia approximation of the log marginal likelihood (block order seeded by ``rng``)."""
    pts = as_points(sites, "sites")
    vec = _BlockVecchia(pts, np.asarray(values, float).ravel() - prior_mean, rng)
    log_sd, e = vec.terms(hyper.length_scale2, hyper.noise_var / hyper.sigma_f2)
    n = len(e)
    return float(
        -np.sum(log_sd)
        - 0.5 * n * math.log(hyper.sigma_f2)
        - 0.5 * np.sum(e * e) / hyper.sigma_f2
        - 0.5 * n * math.log(2 * math.pi)
    )


@_one_blas_thread
def fit_hyperparameters_vecchia(
    sites: np.ndarray,
    values: np.ndarray,
    rng: np.random.Generator,
    restarts: int = 5,
    bounds: dict[str, tuple[float, float]] | None = None,
    max_points: int = FIT_POINTS,
) -> Hyperparameters:
    """Maximise the grouped Vecchia likelihood over (sigma_f^2, sigma_l^2, sigma_w^2): the scalable fit.

    Default bounds are those of :func:`~planner.maps.costmap.fit_hyperparameters` (relative to the data), with
    sigma_l raised to at least LATTICE_RATIO spacings of a MAX_LATTICE lattice over the survey (the SKI
    solver's limit). sigma_f^2 is profiled out; a grid search over (sigma_l^2, sigma_w^2 / sigma_f^2)
    (at least 10 x 6 points, a factor 1.7 or less apart in sigma_l however wide the bounds, on the first
    blocks, about 1 000 measurements) seeds L-BFGS-B from its best local minima, at most ``1 + restarts``
    of them, run side by side on the first blocks (about 2 000 measurements); the best result is then
    polished on all blocks. Above ``max_points`` measurements the fit uses all the measurements of
    randomly chosen tiles (see the module docstring). ``rng`` draws the tiles and the first block of the
    maximin order.
    """
    pts = as_points(sites, "sites")
    vals = np.asarray(values, dtype=float).ravel()
    if len(vals) != len(pts):
        raise ValueError(f"values: expected {len(pts)} values, got {len(vals)}")
    var_y = float(np.var(vals)) or 1.0
    prior_mean = float(np.mean(vals))
    extent = float(max(np.ptp(pts[:, 0]), np.ptp(pts[:, 1])))
    subset = _tile_subset(pts, max_points, rng) if len(pts) > max_points else np.arange(len(pts))
    dist, _ = cKDTree(pts[subset]).query(pts[subset], k=2)
    positive = dist[:, 1][dist[:, 1] > 0]
    spacing = max(float(positive.min()) if positive.size else 1e-6, 1e-6)
    floor_l = LATTICE_RATIO * extent / (MAX_LATTICE - 6)
    b = {
        "sigma_f2": (1e-3 * var_y, 1e2 * var_y),
        "length_scale2": (max(spacing / 2, floor_l) ** 2, max(extent, spacing) ** 2),
        "noise_var": (1e-8 * var_y, var_y),
    }
    if bounds:
        b.update(bounds)
    vec = _BlockVecchia(pts[subset], vals[subset] - prior_mean, rng)
    lo_l, hi_l = np.log(b["length_scale2"])
    lo_r = math.log(b["noise_var"][0] / b["sigma_f2"][1])
    hi_r = math.log(b["noise_var"][1] / b["sigma_f2"][0])
    grid_l = np.linspace(lo_l, hi_l, max(10, int(math.ceil((hi_l - lo_l) / _GRID_STEP_L2)) + 1))
    grid_r = np.clip(np.log(np.logspace(-6, 0, 6)), lo_r, hi_r)
    blocks = max(1, _GRID_POINTS // VECCHIA_BLOCK)
    with task("cost map: likelihood grid", len(grid_l) * len(grid_r), "evaluations") as bar:

        def on_grid(a: float, c: float) -> float:
            value = vec.profile(np.array([a, c]), blocks)[0]
            bar.update()
            return value

        table = np.array([[on_grid(a, c) for c in grid_r] for a in grid_l])
    starts = []
    for i, j in sorted(np.ndindex(table.shape), key=lambda ij: table[ij]):
        if not np.isfinite(table[i, j]) or len(starts) > restarts:
            break
        if table[i, j] <= table[max(i - 1, 0) : i + 2, max(j - 1, 0) : j + 2].min():  # a local minimum
            starts.append(np.array([grid_l[i], grid_r[j]]))
    best: optimize.OptimizeResult | None = None
    evaluations = 0
    screen = max(blocks, _SCREEN_POINTS // VECCHIA_BLOCK)
    polish = screen < len(vec.y)
    # L-BFGS-B from each start on the first `screen` blocks (spread over the survey by the maximin order),
    # then from the best of them on all the blocks: a start in a poor basin crawls for ~100 evaluations
    # before it reaches the best one, and costs a quarter of that on a quarter of the blocks
    with task("cost map: hyperparameter fit", len(starts) + polish, "starts") as bar:

        def objective(th: np.ndarray, use: int | None) -> float:
            nonlocal evaluations
            evaluations += 1  # counted from the starts' threads: a progress figure, not an exact one
            return vec.profile(th, use)[0]

        box = [(lo_l, hi_l), (lo_r, hi_r)]

        def descend(x0: np.ndarray, use: int | None) -> optimize.OptimizeResult:
            return optimize.minimize(objective, x0, args=(use,), method="L-BFGS-B", bounds=box)

        # the starts side by side (LAPACK releases the GIL), their results taken in start order
        with ThreadPoolExecutor(max_workers=max(1, min(len(starts), usable_cpus()))) as pool:
            futures = [pool.submit(descend, x0, screen) for x0 in starts]
            for future in futures:
                res = future.result()
                if np.isfinite(res.fun) and (best is None or res.fun < best.fun):
                    best = res
                bar.update()
                bar.describe(f"{evaluations} likelihood evaluations")
        if best is not None and polish:
            res = descend(best.x, None)
            best = res if np.isfinite(res.fun) else None
            bar.update()
    if best is None:
        raise ValueError("hyperparameter fit failed: the Vecchia likelihood is not finite anywhere")
    sf2 = float(np.clip(vec.profile(best.x)[1], *b["sigma_f2"]))
    noise = float(np.clip(math.exp(best.x[1]) * sf2, *b["noise_var"]))
    return Hyperparameters(sf2, float(math.exp(best.x[0])), noise)
