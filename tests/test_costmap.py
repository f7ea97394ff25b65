"""GP regression (eq. 2-4), hyperparameter fitting, prior sampling and the interpolated map."""

from __future__ import annotations

import numpy as np
import pytest

from planner.maps.cache import cache_dir
from planner.maps.costmap import CostMap
from planner.maps.gp import (
    GaussianProcess,
    Hyperparameters,
    LatticeGaussianProcess,
    fit_hyperparameters,
    sample_prior_lattice,
    se_kernel,
)
from planner.maps.source import build_costmap
from planner.maps.spec import CostMapSpec
from planner.model.scenario import builtin_scenarios, load_scenario

HYPER = Hyperparameters(sigma_f2=1.3, length_scale2=4.0, noise_var=0.05)


def dense_posterior(sites, y, query, hyper, prior_mean=0.0):
    """Eq. (2) and (3) written literally, with a dense solve."""
    k = se_kernel(sites, sites, hyper.sigma_f2, hyper.length_scale2) + hyper.noise_var * np.eye(len(sites))
    ks = se_kernel(sites, query, hyper.sigma_f2, hyper.length_scale2)
    mean = prior_mean + ks.T @ np.linalg.solve(k, y - prior_mean)
    var = hyper.sigma_f2 - np.sum(ks * np.linalg.solve(k, ks), axis=0)
    return mean, var


def test_kernel_is_eq4():
    a = np.array([[0.0, 0.0], [1.0, 2.0]])
    b = np.array([[3.0, -1.0]])
    k = se_kernel(a, b, 2.0, 5.0)
    expected = 2.0 * np.exp(-np.array([10.0, 13.0]) / (2 * 5.0))
    np.testing.assert_allclose(k[:, 0], expected, rtol=1e-14)


def test_scattered_posterior_matches_dense():
    rng = np.random.default_rng(0)
    sites = rng.uniform(-5, 5, (40, 2))
    y = np.sin(sites[:, 0]) + 0.3 * sites[:, 1] + 0.1 * rng.standard_normal(40)
    query = rng.uniform(-6, 6, (25, 2))
    gp = GaussianProcess(sites, y, HYPER, prior_mean=0.2)
    mean, var = dense_posterior(sites, y, query, HYPER, prior_mean=0.2)
    np.testing.assert_allclose(gp.mean(query), mean, atol=1e-10)
    np.testing.assert_allclose(gp.variance(query), var, atol=1e-10)


def test_lattice_posterior_matches_dense():
    rng = np.random.default_rng(1)
    xs, ys = np.linspace(-4, 4, 7), np.linspace(-3, 3, 5)
    values = rng.standard_normal((5, 7))
    gx, gy = np.meshgrid(xs, ys)
    sites = np.column_stack([gx.ravel(), gy.ravel()])
    query = rng.uniform(-5, 5, (30, 2))
    lat = LatticeGaussianProcess(xs, ys, values, HYPER, prior_mean=-0.1)
    mean, var = dense_posterior(sites, values.ravel(), query, HYPER, prior_mean=-0.1)
    np.testing.assert_allclose(lat.mean(query), mean, atol=1e-10)
    np.testing.assert_allclose(lat.variance(query), var, atol=1e-10)
    dense_lml = GaussianProcess(sites, values.ravel(), HYPER, -0.1).log_marginal_likelihood()
    assert lat.log_marginal_likelihood() == pytest.approx(dense_lml, rel=1e-10)


@pytest.mark.parametrize("lattice", [False, True])
def test_mean_on_grid_equals_pointwise_mean(lattice):
    rng = np.random.default_rng(2)
    if lattice:
        gp = LatticeGaussianProcess(np.arange(5.0), np.arange(4.0), rng.standard_normal((4, 5)), HYPER)
    else:
        gp = GaussianProcess(rng.uniform(0, 4, (20, 2)), rng.standard_normal(20), HYPER, prior_mean=0.5)
    xs, ys = np.linspace(-1, 5, 13), np.linspace(-1, 4, 11)
    gx, gy = np.meshgrid(xs, ys)
    pointwise = gp.mean(np.column_stack([gx.ravel(), gy.ravel()])).reshape(gx.shape)
    np.testing.assert_allclose(gp.mean_on_grid(xs, ys), pointwise, atol=1e-12)


def test_fit_recovers_kernel_parameters():
    """Tolerance: sigma_l^2 within 20 %, sigma_f^2 within 50 %, sigma_w^2 within 50 % on 30 x 30 sites.

    sigma_f^2 is the least identified (a 30 m square holds only ~ (30 / 2.2)^2 independent length
    scales), hence the wider bound; sigma_l^2 is what shapes the map and is recovered tightly.
    """
    truth = Hyperparameters(sigma_f2=1.0, length_scale2=5.0, noise_var=0.01)
    rng = np.random.default_rng(7)
    xs = ys = np.arange(30.0)
    f = sample_prior_lattice(xs, ys, truth.sigma_f2, truth.length_scale2, rng)
    y = f + np.sqrt(truth.noise_var) * rng.standard_normal(f.shape)
    fit = fit_hyperparameters((xs, ys), y, np.random.default_rng(0), restarts=3)
    assert fit.length_scale2 == pytest.approx(truth.length_scale2, rel=0.2)
    assert fit.sigma_f2 == pytest.approx(truth.sigma_f2, rel=0.5)
    assert fit.noise_var == pytest.approx(truth.noise_var, rel=0.5)


def test_fit_scattered_sites_recovers_length_scale():
    truth = Hyperparameters(sigma_f2=1.0, length_scale2=5.0, noise_var=0.01)
    rng = np.random.default_rng(11)
    sites = rng.uniform(0, 25, (400, 2))
    k = se_kernel(sites, sites, truth.sigma_f2, truth.length_scale2)
    y = np.linalg.cholesky(k + 1e-9 * np.eye(400)) @ rng.standard_normal(400)
    y += np.sqrt(truth.noise_var) * rng.standard_normal(400)
    fit = fit_hyperparameters(sites, y, np.random.default_rng(0), restarts=2)
    assert fit.length_scale2 == pytest.approx(truth.length_scale2, rel=0.3)


def test_prior_sampler_covariance_matches_kernel():
    """Empirical covariance of 20000 draws on a 4 x 5 lattice is within 0.05 of the kernel."""
    xs, ys = np.linspace(0, 6, 5), np.linspace(0, 4, 4)
    rng = np.random.default_rng(5)
    draws = np.array([sample_prior_lattice(xs, ys, 1.0, 5.0, rng).ravel() for _ in range(20000)])
    gx, gy = np.meshgrid(xs, ys)
    sites = np.column_stack([gx.ravel(), gy.ravel()])
    np.testing.assert_allclose(np.cov(draws.T), se_kernel(sites, sites, 1.0, 5.0), atol=0.05)
    np.testing.assert_allclose(draws.mean(axis=0), 0.0, atol=0.05)


def test_bilinear_map_and_gradient():
    grid = np.array([[0.0, 1.0, 2.0], [1.0, 3.0, 5.0]])  # grid[iy, ix] on x in {0,1,2}, y in {0,1}
    cmap = CostMap(grid, (0.0, 2.0, 0.0, 1.0))
    assert cmap(np.array([[0.5, 0.5]]))[0] == pytest.approx((0 + 1 + 1 + 3) / 4)
    assert cmap(np.array([[2.0, 1.0]]))[0] == pytest.approx(5.0)
    assert cmap(np.array([[9.0, -3.0]]))[0] == pytest.approx(2.0)  # clamped to the corner (2, 0)
    rng = np.random.default_rng(3)
    pts = rng.uniform([0.01, 0.01], [1.99, 0.99], (50, 2))
    eps = 1e-6
    fd = np.column_stack(
        [
            (cmap(pts + [eps, 0]) - cmap(pts - [eps, 0])) / (2 * eps),
            (cmap(pts + [0, eps]) - cmap(pts - [0, eps])) / (2 * eps),
        ]
    )
    np.testing.assert_allclose(cmap.gradient(pts), fd, atol=1e-6)
    with pytest.raises(ValueError, match="shape"):
        cmap(np.zeros((3, 3)))


@pytest.mark.parametrize("name", list(builtin_scenarios()))
def test_builtin_maps_normalised_and_interpolation_bounded(name):
    """The bilinear node grid (<= 0.1 m) is within 1e-3 of the exact GP surface on every built-in GP map of
    90 m or less; the 1 km field maps use 0.5 m nodes, within 2e-2 (measured 9.8e-3 at sigma_l = 2 m).

    A raster used as-is (``terrain-slope``, ``field-dem``) has no GP: its node grid resamples the raster's
    own bilinear surface, whose kinks every raster cell cost up to about 0.015 at 0.05 m nodes (cells of
    0.5-0.6 m) and 0.025 at 0.5 m nodes (cells of 2.5-3.1 m): bound 0.03.
    """
    sc = load_scenario(name)
    cmap = sc.costmap
    lo, hi = cmap.value_range
    assert lo == pytest.approx(0.0, abs=1e-12) and hi == pytest.approx(1.0, abs=1e-12)
    large = max(sc.workspace.size) > 100
    assert cmap.hx <= (0.5 if large else 0.1) + 1e-12
    as_is = sc.costmap_spec.source == "raster" and sc.costmap_spec.interpolation == "bilinear"
    bound = 3e-2 if as_is else 2e-2 if large else 1e-3
    assert cmap.interpolation_error(np.random.default_rng(0), 5000) < bound


def test_measurement_csv_source(tmp_path):
    rng = np.random.default_rng(4)
    pts = rng.uniform(-10, 10, (60, 2))
    vals = np.sin(pts[:, 0] / 3) + np.cos(pts[:, 1] / 4)
    path = tmp_path / "m.csv"
    path.write_text("x,y,value\n" + "\n".join(f"{x},{y},{v}" for (x, y), v in zip(pts, vals, strict=True)))
    spec = CostMapSpec(source="measurements", file=str(path), resolution=0.25, seed=0, restarts=2)
    cmap = build_costmap(spec, (-10.0, 10.0, -10.0, 10.0), use_cache=False)
    assert cmap.value_range == pytest.approx((0.0, 1.0))
    # the fitted posterior mean reproduces the (noise-free) data closely at the sites
    raw = cmap.model.mean(pts)
    assert np.max(np.abs(raw - vals)) < 0.05
    np.testing.assert_allclose(cmap.exact(pts), cmap(pts), atol=2e-3)


def test_raster_sources(tmp_path):
    xs = np.linspace(-5, 5, 21)
    gx, gy = np.meshgrid(xs, xs)
    raster = np.exp(-(gx**2 + gy**2) / 8)
    path = tmp_path / "r.npy"
    np.save(path, raster)
    extent = (-5.0, 5.0, -5.0, 5.0)
    bil = build_costmap(
        CostMapSpec(source="raster", file=str(path), interpolation="bilinear", resolution=0.1, normalize=False),
        extent,
        use_cache=False,
    )
    pts = np.random.default_rng(0).uniform(-5, 5, (200, 2))
    np.testing.assert_allclose(bil.exact(pts), CostMap(raster, extent)(pts), atol=1e-12)
    np.testing.assert_allclose(bil(pts), bil.exact(pts), atol=1e-12)  # resampling a bilinear surface
    gp = build_costmap(
        CostMapSpec(source="raster", file=str(path), interpolation="gp", resolution=0.1, normalize=False, restarts=2),
        extent,
        use_cache=False,
    )
    assert np.max(np.abs(gp(pts) - np.exp(-(pts**2).sum(1) / 8))) < 0.02


def test_map_cache_roundtrip():
    spec = CostMapSpec(source="gp-prior", sigma_f2=1.0, length_scale2=5.0, noise_var=1e-4, seed=999, resolution=0.2)
    extent = (-10.0, 10.0, -10.0, 10.0)
    first = build_costmap(spec, extent)
    files = list(cache_dir().glob("costmap-*.npz"))
    assert files
    second = build_costmap(spec, extent)
    np.testing.assert_array_equal(first.grid, second.grid)
    pts = np.random.default_rng(0).uniform(-10, 10, (50, 2))
    np.testing.assert_allclose(first.exact(pts), second.exact(pts), atol=1e-12)
