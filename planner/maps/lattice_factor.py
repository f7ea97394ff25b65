"""A fast square-root factor of the SE kernel on a regular lattice: K = L L^T by FFT, in O(m log m).

On a regular lattice of spacing h the unit SE kernel is a Kronecker product of two symmetric Toeplitz
matrices, K[i, j] = exp(-(i - j)^2 / (2 r^2)) along each axis (r = sigma_l / h). Its square root is, to
within exp(-pi^2 r^2 / 2), again a Gaussian: the discrete convolution of g[k] = c exp(-k^2 / r^2) with
itself is c^2 exp(-d^2 / (2 r^2)) sum_k exp(-2 (k + d / 2)^2 / r^2), and by Poisson summation that sum is
sqrt(pi / 2) r (1 + 2 sum_j (-1)^(j d) exp(-pi^2 j^2 r^2 / 2)), independent of d up to 2 exp(-pi^2 r^2 / 2)
(5e-35 at r = 4, 1e-77 at r = 6). Cutting g at |k| <= b = ceil(6.5 r) leaves out at most exp(-42) of
either factor's weight. So K = L L^T to ~1e-17 (absolute, unit variance), where L = P G maps white noise
on the lattice extended by b nodes each side to the lattice: G is the separable convolution by g, P
crops the extension. Applied by FFT on a period N = m + 2b (rounded up to a fast length), the crop
never sees the wrap-around: an output node reads inputs within b of it, all inside the period.

A circulant embedding of K itself (period >= 2 m - 1, the eigenvalues' square roots) is the general
alternative: it doubles each side of the arrays the solver carries, this factor adds 2b nodes.

G is applied as F^-1 (g_hat F x) with F the unitary real 2-D FFT and g_hat = sigma_f DFT(g_y) DFT(g_x)
(real and even: G is symmetric, L^T = G P^T). Both the SKI solve (:mod:`planner.maps.scalable_gp`) and the prior sampler
(:mod:`planner.maps.synthetic`) go through it.

This module knows lattices and kernels, nothing of robots or planners.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import fft

from planner.util.cpus import usable_cpus

__all__ = ["BAND_RADII", "LatticeFactor", "factor_period", "gaussian_root_taps"]

FFT_WORKERS = min(4, usable_cpus())  # threads of each FFT: the solve is FFT-bound and its threads do not spin
BAND_RADII = 6.5  # the root filter is cut at ceil(BAND_RADII r) taps each side (r = sigma_l / h)


def gaussian_root_taps(ratio: float) -> np.ndarray:
    """Taps g[-b..b] of the 1-D square-root filter of the unit SE kernel, r = ``ratio`` = sigma_l / h.

    Scaled so that sum_k g[k]^2 = 1 (the kernel's diagonal exactly); g * g is the kernel to ~1e-17.
    """
    b = int(math.ceil(BAND_RADII * ratio))
    k = np.arange(-b, b + 1, dtype=float)
    g = np.exp(-(k * k) / (ratio * ratio))
    return g / math.sqrt(float(np.sum(g * g)))


def factor_period(my: int, mx: int, ratio: float) -> tuple[int, tuple[int, int]]:
    """(b, (Ny, Nx)): the extension and the FFT period of :class:`LatticeFactor` for an (my, mx) lattice."""
    b = int(math.ceil(BAND_RADII * ratio))
    return b, (fft.next_fast_len(my + 2 * b, real=True), fft.next_fast_len(mx + 2 * b, real=True))


class LatticeFactor:
    """L with L L^T = sigma_f^2 (K_y kron K_x) on an (my, mx) lattice of spacing sigma_l / ``ratio``.

    ``band`` (b) extension nodes each side, FFT period ``period`` = (Ny, Nx) >= (my + 2b, mx + 2b);
    ``spectrum`` (Ny, Nx // 2 + 1) is g_hat, real, the symbol of G in the unitary real FFT.
    """

    def __init__(self, my: int, mx: int, ratio: float, sigma_f: float = 1.0) -> None:
        if not (ratio > 0 and math.isfinite(ratio)):
            raise ValueError(f"ratio: expected a finite sigma_l / h > 0, got {ratio}")
        taps = gaussian_root_taps(ratio)
        self.band, self.period = factor_period(my, mx, ratio)
        b = self.band
        self.shape = (int(my), int(mx))
        ny, nx = self.period

        def periodic(n: int) -> np.ndarray:  # the taps placed periodically around index 0
            row = np.zeros(n)
            row[np.arange(-b, b + 1) % n] += taps
            return row

        # DFTs of a real even sequence: real
        self.spectrum = sigma_f * np.outer(fft.fft(periodic(ny)).real, fft.rfft(periodic(nx)).real)

    def multiply(self, x: np.ndarray, multiplier: np.ndarray) -> np.ndarray:
        """The circulant operator whose DFT symbol is ``multiplier`` (Ny, Nx // 2 + 1) applied to real
        period arrays x (..., Ny, Nx)."""
        out = fft.rfft2(x, norm="ortho", workers=FFT_WORKERS)
        out *= multiplier
        return fft.irfft2(out, s=self.period, norm="ortho", overwrite_x=True, workers=FFT_WORKERS)

    def convolve(self, x: np.ndarray) -> np.ndarray:
        """G x: the separable convolution by the root filter (sigma_f g_y g_x) on the period."""
        return self.multiply(x, self.spectrum)

    def pad(self, v: np.ndarray) -> np.ndarray:
        """P^T v: lattice arrays (..., my, mx) placed in zero period arrays (..., Ny, Nx)."""
        b, (my, mx) = self.band, self.shape
        out = np.zeros(v.shape[:-2] + self.period)
        out[..., b : b + my, b : b + mx] = v
        return out

    def crop(self, x: np.ndarray) -> np.ndarray:
        """P x: the lattice parts (..., my, mx) of period arrays, contiguous."""
        b, (my, mx) = self.band, self.shape
        return np.ascontiguousarray(x[..., b : b + my, b : b + mx])

    def forward(self, z: np.ndarray) -> np.ndarray:
        """L z = P G z on the lattice, (my, mx), from a period array z (Ny, Nx)."""
        return self.crop(self.convolve(z))

    def adjoint(self, v: np.ndarray) -> np.ndarray:
        """L^T v = G P^T v on the period, (Ny, Nx), from a lattice array v (my, mx)."""
        return self.convolve(self.pad(v))

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        """One exact draw of N(0, sigma_f^2 K_y kron K_x) on the lattice: L applied to white noise."""
        return self.forward(rng.standard_normal(self.period))
