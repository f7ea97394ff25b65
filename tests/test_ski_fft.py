"""The SKI solve on large lattices: the FFT square-root factor, both solve paths against a dense direct
solve, the solve's memory estimate, and the synthetic survey generator.

Tolerances: the factor reproduces the lattice kernel to rounding (measured <= 5e-15, asserted 1e-12); the
solves at a relative residual of 1e-12 match the dense solve to ~1e-10 (asserted 1e-8); the solve's
tracemalloc peak is within 0.5 % of :func:`ski_solve_bytes` (asserted 3 %).
"""

from __future__ import annotations

import math
import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from planner.maps.gp import Hyperparameters, se_kernel_1d
from planner.maps.lattice_factor import LatticeFactor
from planner.maps.readers import read_measurements
from planner.maps.scalable_gp import (
    SKIGaussianProcess,
    _FFTSystem,
    _interpolation_matrix,
    ski_lattice,
    ski_solve_bytes,
)
from planner.maps.synthetic import synthetic_survey

ROOT = Path(__file__).resolve().parents[1]


def dense_factor(f: LatticeFactor) -> np.ndarray:
    """L as a dense (m x N) matrix: L applied to the unit vectors of the period, 1000 at a time."""
    ny, nx = f.period
    cols = []
    for a in range(0, ny * nx, 1000):
        e = np.zeros((min(1000, ny * nx - a), ny * nx))
        e[np.arange(len(e)), a + np.arange(len(e))] = 1.0
        cols.append(f.forward(e.reshape(-1, ny, nx)).reshape(len(e), -1))
    return np.concatenate(cols).T


@pytest.mark.parametrize(("my", "mx", "ratio"), [(7, 9, 4.0), (12, 5, 4.5), (8, 8, 6.0)])
def test_factor_reproduces_the_lattice_kernel(my, mx, ratio):
    f = LatticeFactor(my, mx, ratio, sigma_f=1.5)
    lmat = dense_factor(f)
    ky = se_kernel_1d(np.arange(my), np.arange(my), ratio**2)
    kx = se_kernel_1d(np.arange(mx), np.arange(mx), ratio**2)
    np.testing.assert_allclose(lmat @ lmat.T, 2.25 * np.kron(ky, kx), rtol=0, atol=1e-12)
    v = np.random.default_rng(0).standard_normal((my, mx))
    np.testing.assert_allclose(f.adjoint(v).ravel(), lmat.T @ v.ravel(), rtol=0, atol=1e-12)


def survey(kind: str, n: int, sx: float, sy: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    if kind == "uniform":
        pts = np.column_stack([rng.uniform(0, sx, n), rng.uniform(0, sy, n)])
    else:  # sparse: a few clusters and a track, most of the lattice far from any measurement
        centres = rng.uniform(0, [sx, sy], (4, 2))
        pts = np.concatenate([c + 0.3 * rng.standard_normal((n // 8, 2)) for c in centres])
        t = rng.uniform(0, sx, n - len(pts))
        pts = np.clip(np.concatenate([pts, np.column_stack([t, np.full_like(t, sy / 2)])]), 0, [sx, sy])
    return pts, np.sin(pts[:, 0]) + np.cos(pts[:, 1] / 2) + 0.1 * rng.standard_normal(len(pts))


def dense_lattice_mean(ski: SKIGaussianProcess) -> np.ndarray:
    """K W^T (W K W^T + s I)^-1 (y - prior) by dense matrices: the reference."""
    h = ski.hyper
    k = h.sigma_f2 * np.kron(
        se_kernel_1d(ski.uy, ski.uy, h.length_scale2), se_kernel_1d(ski.ux, ski.ux, h.length_scale2)
    )
    w = _interpolation_matrix(ski.sites, ski.ux, ski.uy).toarray()
    gram = w @ k @ w.T + h.noise_var * np.eye(len(ski.values))
    return (k @ w.T @ np.linalg.solve(gram, ski.values - ski.prior_mean)).reshape(len(ski.uy), len(ski.ux))


@pytest.mark.parametrize(
    ("kind", "n", "sx", "sy", "l2", "noise"),
    [
        ("uniform", 300, 10.0, 10.0, 1.0, 0.01),  # odd x odd lattice (65 x 65)
        ("uniform", 1500, 5.0, 3.0, 0.5, 0.05),  # rectangular, dense
        ("sparse", 160, 9.0, 5.0, 1.0, 0.01),  # clusters and a track
        ("sparse", 80, 10.0, 10.0, 4.0, 1e-4),  # nearly noise-free
    ],
)
def test_both_solve_paths_match_the_dense_solve(kind, n, sx, sy, l2, noise):
    pts, y = survey(kind, n, sx, sy, seed=n)
    ski = SKIGaussianProcess(pts, y, Hyperparameters(1.0, l2, noise), float(y.mean()), tol=1e-12)
    ref = dense_lattice_mean(ski)
    scale = float(np.max(np.abs(ref)))
    for method in ("kronecker", "fft"):
        mean, _, res = ski._solve(1e-12, 5000, method)
        assert res <= 1e-12
        assert float(np.max(np.abs(mean - ref))) <= 1e-8 * scale, method


def test_lattice_sizes_odd_and_even():
    """The cases above cover odd and even lattice sides; check they do."""
    sides = set()
    for sx, sy, l2 in [(10.0, 10.0, 1.0), (5.0, 3.0, 0.5), (9.0, 5.0, 1.0), (10.0, 10.0, 4.0)]:
        ux, uy = ski_lattice((0.0, sx, 0.0, sy), Hyperparameters(1.0, l2, 0.01))
        sides |= {len(ux) % 2, len(uy) % 2}
        assert len(ux) != len(uy) or sx == sy
    assert sides == {0, 1}


def test_fft_system_operator_matches_the_dense_one():
    """(s I + L^T W^T W L) z and the preconditioner's symmetry, against dense matrices."""
    pts, y = survey("uniform", 200, 1.5, 1.0, seed=1)
    hyp = Hyperparameters(0.7, 0.5, 0.02)
    ux, uy = ski_lattice((0.0, 1.5, 0.0, 1.0), hyp)
    w = _interpolation_matrix(pts, ux, uy)
    b = (w.T @ y).reshape(len(uy), len(ux))
    system = _FFTSystem(w, b, ux, uy, hyp)
    lmat = dense_factor(system.factor)
    wd = w.toarray()
    rng = np.random.default_rng(2)
    z, u = rng.standard_normal((2,) + system.factor.period)
    expected = hyp.noise_var * z.ravel() + lmat.T @ (wd.T @ (wd @ (lmat @ z.ravel())))
    np.testing.assert_allclose(system.apply(z).ravel(), expected, rtol=0, atol=1e-10 * np.abs(expected).max())
    np.testing.assert_allclose(system.rhs.ravel(), lmat.T @ b.ravel(), rtol=0, atol=1e-12)
    pz, pu = system.precondition(z), system.precondition(u)
    assert float(np.vdot(u, pz)) == pytest.approx(float(np.vdot(z, pu)), rel=1e-10)
    assert float(np.vdot(z, pz)) > 0


@pytest.mark.parametrize("method", ["kronecker", "fft"])
def test_solve_memory_is_as_estimated(method):
    """tracemalloc's peak over the solve (W, the system, the iterations) against ski_solve_bytes."""
    pts, y = survey("uniform", 50_000, 60.0, 20.0, seed=3)
    hyp = Hyperparameters(1.0, 1.0, 0.01)
    ski = SKIGaussianProcess(pts, y, hyp, float(y.mean()), max_iterations=3)
    mx, my = len(ski.ux), len(ski.uy)
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        ski._solve(1e-8, 3, method)
        peak = tracemalloc.get_traced_memory()[1] - base
    finally:
        tracemalloc.stop()
    estimate = ski_solve_bytes(len(y), mx, my, math.sqrt(hyp.length_scale2) / (ski.ux[1] - ski.ux[0]), method)
    assert peak == pytest.approx(estimate, rel=0.03)


def test_synthetic_field_has_the_prior_variance():
    """Field variance over 6 seeds of a 60 m x 60 m field at sigma_l = 2 m: each seed's spatial variance
    scatters by ~10 % (about 200 independent patches), the mean of six within 8 %; the noise too."""
    variances, noise = [], []
    for seed in range(6):
        sv = synthetic_survey(20_000, (0, 60, 0, 60), 1.5, 4.0, 0.01, np.random.default_rng(seed), pattern="uniform")
        variances.append(float(np.mean(sv.field**2)))  # the prior mean is known (0)
        truth = _interpolate(sv, sv.points)
        noise.append(float(np.var(sv.values - truth)))
    assert np.mean(variances) == pytest.approx(1.5, rel=0.08)
    assert np.mean(noise) == pytest.approx(0.01, rel=0.05)


def _interpolate(sv, pts):
    from planner.maps.costmap import CostMap

    return CostMap(sv.field, (sv.xs[0], sv.xs[-1], sv.ys[0], sv.ys[-1]))(pts)


def test_synthetic_field_correlation_follows_the_kernel():
    """The sample correlation at lags of 1, 2 and 4 m against exp(-d^2 / (2 sigma_l^2)), averaged over seeds."""
    lags = {4: math.exp(-1 / 8), 8: math.exp(-0.5), 16: math.exp(-2)}  # nodes (h = sigma_l / 8 = 0.25 m)
    got = {k: [] for k in lags}
    for seed in range(4):
        f = synthetic_survey(100, (0, 60, 0, 60), 1.0, 4.0, 0.0, np.random.default_rng(seed)).field
        for k in lags:
            got[k].append(float(np.mean(f[:, :-k] * f[:, k:])) / float(np.mean(f * f)))
    for k, expected in lags.items():
        assert np.mean(got[k]) == pytest.approx(expected, abs=0.06), k


def test_synthetic_lawnmower_sites_cover_the_extent():
    sv = synthetic_survey(5000, (-50, 50, -20, 20), 1.0, 4.0, 0.01, np.random.default_rng(0))
    assert sv.points.shape == (5000, 2) and sv.values.shape == (5000,)
    assert np.all((sv.points >= [-50, -20]) & (sv.points <= [50, 20]))
    rows = np.unique(np.round((sv.points[:, 1] + 20 - 1.0) / 2.0))
    assert len(rows) >= 19  # lines 2 m apart over 40 m
    again = synthetic_survey(5000, (-50, 50, -20, 20), 1.0, 4.0, 0.01, np.random.default_rng(0))
    np.testing.assert_array_equal(sv.values, again.values)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        (dict(n=0), "n"),
        (dict(n=2.5), "n"),
        (dict(extent=(0, -1, 0, 1)), "extent"),
        (dict(extent=(0, 1, 0)), "extent"),
        (dict(sigma_f2=-1.0), "sigma_f2"),
        (dict(length_scale2=float("nan")), "length_scale2"),
        (dict(noise_var=-0.1), "noise_var"),
        (dict(pattern="spiral"), "pattern"),
        (dict(line_spacing=0.0), "line_spacing"),
    ],
)
def test_synthetic_bad_input_is_one_line_naming_the_argument(kwargs, name):
    args = dict(n=100, extent=(0, 10, 0, 10), sigma_f2=1.0, length_scale2=1.0, noise_var=0.01)
    extra = {k: kwargs.pop(k) for k in ("pattern", "line_spacing") if k in kwargs}
    args.update(kwargs)
    with pytest.raises(ValueError) as err:
        synthetic_survey(**args, rng=np.random.default_rng(0), **extra)
    assert str(err.value).startswith(f"{name}: ") and "\n" not in str(err.value)


def test_make_field_survey_script(tmp_path):
    out = tmp_path / "s.npz"
    run = [sys.executable, str(ROOT / "scripts" / "make_field_survey.py")]
    ok = subprocess.run([*run, str(out), "--n", "2000", "--size", "40"], capture_output=True, text=True, cwd=ROOT)
    assert ok.returncode == 0, ok.stderr
    data = read_measurements(str(out))
    assert data.shape == (2000, 3) and np.all(np.abs(data[:, :2]) <= 20)
    bad = subprocess.run(
        [*run, str(tmp_path / "b.npz"), "--length-scale2", "-4"], capture_output=True, text=True, cwd=ROOT
    )
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "--length-scale2" in bad.stderr
    assert "Traceback" not in bad.stderr and not (tmp_path / "b.npz").exists()


def test_costmap_estimate_is_the_lattice_the_map_source_solves(tmp_path):
    """A survey spanning the workspace's 6 sigma_l reach: the estimate names its lattice and solve bytes."""
    from planner.maps.sizes import costmap_estimates, data_shape
    from planner.maps.source import build_costmap
    from planner.maps.spec import CostMapSpec
    from planner.util.sizes import SizeLimitError, check

    rng = np.random.default_rng(4)
    reach = 6.0
    pts = rng.uniform(-5 - reach, 5 + reach, (3000, 2))
    pts[:4] = [[-11, -11], [11, 11], [-11, 11], [11, -11]]  # the corners of the reach
    path = tmp_path / "s.npy"
    np.save(path, np.column_stack([pts, np.sin(pts[:, 0]) + 0.1 * rng.standard_normal(len(pts))]))
    spec = CostMapSpec(
        source="measurements", file=str(path), resolution=0.1, sigma_f2=1.0, length_scale2=1.0, noise_var=0.01
    )
    workspace = (-5.0, 5.0, -5.0, 5.0)
    (est,) = [e for e in costmap_estimates(spec, workspace, data_shape(spec)) if e.limit == "ski_nodes"]
    model = build_costmap(spec, workspace, use_cache=False).model
    assert isinstance(model, SKIGaussianProcess)
    mx, my = len(model.ux), len(model.uy)
    assert est.count == mx * my
    assert est.bytes == ski_solve_bytes(3000, mx, my, 1.0 / (model.ux[1] - model.ux[0]))
    with pytest.raises(SizeLimitError, match="limits.ski_nodes"):
        check([est], {"ski_nodes": mx * my - 1}, "s.toml")


def test_fft_threads_and_recycled_heap_blocks_change_no_bit(monkeypatch):
    """Threads split an FFT's 1-D transforms among them and each transform is computed alike; recycling
    heap blocks changes where arrays live, not their values: the solve agrees bit for bit either way."""
    import contextlib

    import planner.maps.lattice_factor as lattice_factor
    import planner.maps.scalable_gp as scalable_gp

    pts, y = survey("uniform", 2000, 30.0, 20.0, seed=4)
    hyp = Hyperparameters(1.0, 1.0, 0.01)
    ski = SKIGaussianProcess(pts, y, hyp, float(y.mean()), max_iterations=2)
    results = []
    for workers, heap in [(1, contextlib.nullcontext), (2, scalable_gp.reused_large_blocks)]:
        monkeypatch.setattr(lattice_factor, "FFT_WORKERS", workers)
        monkeypatch.setattr(scalable_gp, "reused_large_blocks", heap)
        results.append(ski._solve(1e-10, 40, "fft"))
    assert results[0][1] == results[1][1] == 40
    assert np.array_equal(results[0][0], results[1][0])


def test_each_solve_path_stops_at_its_own_tolerance():
    """tol=None takes SKI_TOLERANCE of the path that solves."""
    from planner.maps.scalable_gp import SKI_TOLERANCE

    pts, y = survey("uniform", 2000, 30.0, 20.0, seed=5)
    ski = SKIGaussianProcess(pts, y, Hyperparameters(1.0, 1.0, 0.01), float(y.mean()))
    assert ski.relative_residual <= SKI_TOLERANCE["kronecker"]
    _, _, res = ski._solve(None, 5000, "fft")
    assert SKI_TOLERANCE["kronecker"] < res <= SKI_TOLERANCE["fft"]
