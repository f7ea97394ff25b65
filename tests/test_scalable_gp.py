"""The scalable GP (planner.maps.scalable_gp) against the exact one, and the risk-aware map.

Tolerances: the SKI posterior mean at a lattice spacing of sigma_l / 6 measured 4.4e-4 (normalised, max
over the 901 x 901 node grid) on the 2 000-measurement case below; the bound asserted is the acceptance
criterion, 1e-3. The grouped Vecchia fit measured within 2.1 % of the exact maximum-likelihood
hyperparameters on three 2 000-measurement cases (sparse and dense, 3 block orders each); the bound
asserted is the acceptance criterion, 5 %.
"""

from __future__ import annotations

import numpy as np
import pytest

from planner.maps.costmap import CostMap
from planner.maps.gp import (
    EXACT_MAX_SITES,
    GaussianProcess,
    Hyperparameters,
    RiskAdjustedModel,
    fit_hyperparameters,
    se_kernel,
    se_kernel_1d,
    std_on_grid,
)
from planner.maps.scalable_gp import (
    SKIGaussianProcess,
    fit_hyperparameters_vecchia,
    local_variance,
    vecchia_log_likelihood,
)
from planner.maps.source import build_costmap
from planner.maps.spec import CostMapSpec, MapSourceError

WORKSPACE = (-45.0, 45.0, -45.0, 45.0)
TRUTH = Hyperparameters(sigma_f2=1.0, length_scale2=5.0, noise_var=0.01)  # the paper's prior, 1 % noise


def prior_survey(n: int, half: float, seed: int, length_scale2: float = 5.0):
    """n noisy measurements of one GP-prior draw at uniform random sites of [-half, half]^2.

    The draw is L z with L the Cholesky factor of K + 1e-8 I: the same on every machine to ~1e-11 (an
    eigendecomposition's eigenvector signs are arbitrary, and changed here with the BLAS thread count).
    """
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-half, half, (n, 2))
    gram = se_kernel(pts, pts, 1.0, length_scale2) + 1e-8 * np.eye(n)
    f = np.linalg.cholesky(gram) @ rng.standard_normal(n)
    return pts, 0.5 + f + 0.1 * rng.standard_normal(n)


def normalised_max_diff(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / (np.max(b) - np.min(b)))


def test_ski_mean_matches_exact_on_2000_measurements():
    pts, y = prior_survey(2000, 45.0, 0)
    xs = ys = np.linspace(-45.0, 45.0, 901)
    exact = GaussianProcess(pts, y, TRUTH, prior_mean=float(y.mean()))
    ski = SKIGaussianProcess(pts, y, TRUTH, prior_mean=float(y.mean()), extent=WORKSPACE)
    assert ski.relative_residual <= 1e-8
    assert normalised_max_diff(ski.mean_on_grid(xs, ys), exact.mean_on_grid(xs, ys)) < 1e-3
    q = np.random.default_rng(1).uniform(-45, 45, (2000, 2))
    np.testing.assert_allclose(ski.mean(q), exact.mean(q), atol=1e-3 * np.ptp(y))
    # pointwise and grid evaluation are the same surface
    gx, gy = np.meshgrid(xs[::50], ys[::50])
    grid = ski.mean_on_grid(xs[::50], ys[::50])
    np.testing.assert_allclose(
        ski.mean(np.column_stack([gx.ravel(), gy.ravel()])).reshape(grid.shape), grid, atol=1e-12
    )


def test_ski_handles_noise_free_data_and_few_points():
    """A tiny noise (1e-6 of the signal) and 40 sites: the SKI mean still interpolates the data, less
    closely: the kernel's interpolation error is amplified by up to sigma_f^2 / sigma_w^2 as the noise
    vanishes (measured: 1.3e-3 of the data's range, against 3e-4 at 1 % noise)."""
    rng = np.random.default_rng(2)
    pts = rng.uniform(0, 10, (40, 2))
    y = np.sin(pts[:, 0] / 2) + np.cos(pts[:, 1] / 3)
    hyper = Hyperparameters(1.0, 4.0, 1e-6)
    ski = SKIGaussianProcess(pts, y, hyper, prior_mean=float(y.mean()))
    exact = GaussianProcess(pts, y, hyper, prior_mean=float(y.mean()))
    q = rng.uniform(1, 9, (300, 2))
    np.testing.assert_allclose(ski.mean(q), exact.mean(q), atol=3e-3 * np.ptp(y))


def test_ski_refuses_too_short_a_length_scale():
    pts = np.random.default_rng(0).uniform(-45, 45, (100, 2))
    with pytest.raises(ValueError, match="too short"):
        SKIGaussianProcess(pts, np.zeros(100), Hyperparameters(1.0, 0.0025, 0.01))  # 90 m at 0.0125 m: 7 200 a side


def test_vecchia_is_exact_when_every_block_sees_all_earlier_ones():
    """With at most (6 + 1) blocks of 64 every block is conditioned on all earlier points: the chain rule."""
    pts, y = prior_survey(200, 10.0, 3)
    for hyper in (TRUTH, Hyperparameters(0.5, 3.0, 0.02)):
        exact = GaussianProcess(pts, y, hyper, prior_mean=float(y.mean())).log_marginal_likelihood()
        approx = vecchia_log_likelihood(pts, y, hyper, float(y.mean()), np.random.default_rng(0))
        assert approx == pytest.approx(exact, rel=1e-9, abs=1e-7)


def test_vecchia_likelihood_differences_follow_the_exact_ones():
    """On 600 sites the approximation loses ~8 nats, but how it ranks hyperparameters is within 10 %."""
    pts, y = prior_survey(600, 20.0, 4)
    settings = [TRUTH, Hyperparameters(1.0, 3.0, 0.01), Hyperparameters(0.5, 5.0, 0.02)]
    exact = [GaussianProcess(pts, y, h, float(y.mean())).log_marginal_likelihood() for h in settings]
    approx = [vecchia_log_likelihood(pts, y, h, float(y.mean()), np.random.default_rng(0)) for h in settings]
    for k in (1, 2):
        assert approx[k] - approx[0] == pytest.approx(exact[k] - exact[0], rel=0.1)


@pytest.mark.slow
def test_scalable_fit_matches_exact_fit_on_2000_measurements(tmp_path):
    """The acceptance case through the map source: hyperparameters within 5 %; maps within 1e-3 at equal
    hyperparameters (above) and within 5e-3 with each solver's own fit (the fits differ by up to 1 %)."""
    pts, y = prior_survey(2000, 45.0, 0)
    path = tmp_path / "survey.npy"
    np.save(path, np.column_stack([pts, y]))
    maps = {}
    for solver in ("exact", "scalable"):
        spec = CostMapSpec(source="measurements", file=str(path), solver=solver, restarts=0, seed=0)
        maps[solver] = build_costmap(spec, WORKSPACE, use_cache=False)
    he, hs = maps["exact"].model.hyper, maps["scalable"].model.hyper
    assert isinstance(maps["exact"].model, GaussianProcess)
    assert isinstance(maps["scalable"].model, SKIGaussianProcess)
    for name in ("sigma_f2", "length_scale2", "noise_var"):
        assert getattr(hs, name) == pytest.approx(getattr(he, name), rel=0.05), name
    assert np.max(np.abs(maps["scalable"].grid - maps["exact"].grid)) < 5e-3  # measured 1.5e-3


def test_vecchia_fit_recovers_the_truth_quickly():
    """1 500 measurements of the paper's prior on a 30 m square: each hyperparameter within 25 %."""
    pts, y = prior_survey(1500, 15.0, 5)
    fit = fit_hyperparameters_vecchia(pts, y, np.random.default_rng(0), restarts=1)
    assert fit.length_scale2 == pytest.approx(TRUTH.length_scale2, rel=0.25)
    assert fit.sigma_f2 == pytest.approx(TRUTH.sigma_f2, rel=0.25)
    assert fit.noise_var == pytest.approx(TRUTH.noise_var, rel=0.25)


def test_large_survey_fit_uses_a_density_preserving_subset():
    """20 000 measurements (above FIT_POINTS): the fit runs on tiles of the survey and still finds sigma_l."""
    rng = np.random.default_rng(6)
    g = np.linspace(-45, 45, 451)
    chol = np.linalg.cholesky(se_kernel_1d(g, g, 5.0) + 1e-9 * np.eye(len(g)))  # a machine-independent draw
    field = chol @ rng.standard_normal((len(g), len(g))) @ chol.T

    pts = rng.uniform(-45, 45, (20_000, 2))
    y = CostMap(field, WORKSPACE)(pts) + 0.1 * rng.standard_normal(len(pts))
    fit = fit_hyperparameters_vecchia(pts, y, np.random.default_rng(0), restarts=0)
    assert fit.length_scale2 == pytest.approx(5.0, rel=0.15)
    assert fit.noise_var == pytest.approx(0.01, rel=0.3)


def test_local_variance_is_an_upper_bound_and_exact_with_all_sites():
    pts, y = prior_survey(300, 15.0, 7)
    gp = GaussianProcess(pts, y, TRUTH)
    q = np.random.default_rng(8).uniform(-16, 16, (500, 2))
    exact = gp.variance(q)
    np.testing.assert_allclose(local_variance(pts, TRUTH, q, neighbours=300), exact, atol=1e-10)
    local = local_variance(pts, TRUTH, q, neighbours=64)
    assert np.all(local >= exact - 1e-10)
    # 300 sites on a 30 m square: 64 neighbours see nearly all that matters (measured 0.0072 sigma_f)
    assert np.max(np.abs(np.sqrt(local) - np.sqrt(np.clip(exact, 0, None)))) < 0.01


def test_std_on_grid_matches_pointwise_exact_sd():
    """sigma_l = 5 m, sigma_w / sigma_f = 0.1: the sd is evaluated every 5th node of a 0.025 m grid."""
    hyper = Hyperparameters(1.0, 25.0, 0.01)
    rng = np.random.default_rng(9)
    pts = rng.uniform(-10, 10, (60, 2))
    gp = GaussianProcess(pts, np.zeros(60), hyper)
    xs = ys = np.linspace(-10, 10, 801)
    sd = std_on_grid(gp, xs, ys)
    pick = rng.integers(0, 801, (3000, 2))
    exact = np.sqrt(np.clip(gp.variance(np.column_stack([xs[pick[:, 0]], ys[pick[:, 1]]])), 0, None))
    err = np.abs(sd[pick[:, 1], pick[:, 0]] - exact)
    assert np.max(err) < 2e-3  # sigma_f = 1; measured 3.3e-4


def test_risk_adjusted_map_is_mean_plus_kappa_sd(tmp_path):
    pts, y = prior_survey(200, 10.0, 10)
    path = tmp_path / "m.csv"
    path.write_text("\n".join(f"{a},{b},{c}" for (a, b), c in zip(pts, y, strict=True)))
    extent = (-10.0, 10.0, -10.0, 10.0)
    base = dict(source="measurements", file=str(path), resolution=0.1, sigma_f2=1.0, length_scale2=5.0, noise_var=0.01)
    plain = build_costmap(CostMapSpec(**base), extent, use_cache=False)
    risky = build_costmap(CostMapSpec(**base, risk_kappa=2.0), extent, use_cache=False)
    assert isinstance(risky.model, RiskAdjustedModel) and risky.model.kappa == 2.0
    gp = plain.model
    raw = gp.mean_on_grid(plain.xs, plain.ys) + 2.0 * std_on_grid(gp, plain.xs, plain.ys)
    np.testing.assert_allclose(risky.grid, (raw - raw.min()) / (raw.max() - raw.min()), atol=1e-12)
    q = np.random.default_rng(0).uniform(-10, 10, (400, 2))
    assert risky.interpolation_error(np.random.default_rng(1), 2000) < 1e-3
    # far from the data the risk term dominates: the risk-aware map rises relative to the plain one
    far = np.array([[9.9, 9.9], [-9.9, -9.9], [9.9, -9.9], [-9.9, 9.9]])
    near = pts[:4]
    assert np.mean(risky(far) - plain(far)) > np.mean(risky(near) - plain(near))
    # a cached risk map reloads with its model
    again = build_costmap(CostMapSpec(**base, risk_kappa=2.0), extent)
    again = build_costmap(CostMapSpec(**base, risk_kappa=2.0), extent)
    np.testing.assert_allclose(again.exact(q), risky.exact(q), atol=1e-12)


def test_scalable_map_cache_roundtrip(tmp_path):
    pts, y = prior_survey(1500, 15.0, 11)
    path = tmp_path / "s.npz"
    np.savez(path, x=pts[:, 0], y=pts[:, 1], value=y)
    spec = CostMapSpec(
        source="measurements", file=str(path), resolution=0.1, sigma_f2=1.0, length_scale2=5.0, noise_var=0.01
    )
    extent = (-15.0, 15.0, -15.0, 15.0)
    first = build_costmap(spec, extent)
    assert isinstance(first.model, SKIGaussianProcess)  # 1 500 > SCALABLE_ABOVE: "auto" scales
    second = build_costmap(spec, extent)
    assert isinstance(second.model, SKIGaussianProcess)
    np.testing.assert_array_equal(first.grid, second.grid)
    q = np.random.default_rng(0).uniform(-15, 15, (100, 2))
    np.testing.assert_allclose(first.exact(q), second.exact(q), atol=1e-12)
    assert first.interpolation_error(np.random.default_rng(2), 2000) < 1e-3


def test_exact_solver_cap(tmp_path):
    with pytest.raises(ValueError, match="at most"):
        GaussianProcess(np.zeros((EXACT_MAX_SITES + 1, 2)), np.zeros(EXACT_MAX_SITES + 1), TRUTH)
    path = tmp_path / "big.npy"
    rng = np.random.default_rng(0)
    np.save(path, np.column_stack([rng.uniform(0, 1, (EXACT_MAX_SITES + 1, 2)), rng.random(EXACT_MAX_SITES + 1)]))
    with pytest.raises(MapSourceError, match="at most") as err:
        build_costmap(
            CostMapSpec(source="measurements", file=str(path), solver="exact"), (0.0, 1.0, 0.0, 1.0), use_cache=False
        )
    assert err.value.key == "costmap.solver"


def test_exact_fit_gradient_is_analytic_and_right():
    """The exact fit's analytic gradient of -LML against central differences."""
    from planner.maps.gp import dense_neg_lml_and_gradient, sq_dist_1d

    pts, y = prior_survey(80, 8.0, 12)
    d2 = sq_dist_1d(pts[:, 0], pts[:, 0]) + sq_dist_1d(pts[:, 1], pts[:, 1])
    theta = np.log([1.3, 2.0, 0.05])
    _, grad = dense_neg_lml_and_gradient(d2, y - y.mean(), theta)
    eps = 1e-6
    fd = [
        (
            dense_neg_lml_and_gradient(d2, y - y.mean(), theta + e)[0]
            - dense_neg_lml_and_gradient(d2, y - y.mean(), theta - e)[0]
        )
        / (2 * eps)
        for e in np.eye(3) * eps
    ]
    np.testing.assert_allclose(grad, fd, rtol=1e-5)
    fit = fit_hyperparameters(pts, y, np.random.default_rng(0), restarts=0)
    assert np.isfinite(fit.length_scale2)


def test_regional_survey_is_cropped_to_the_workspace_reach(tmp_path):
    """A 400 m survey around a 20 m workspace: measurements beyond 6 sigma_l are left out (without the
    crop the lattice would need ~1 070 nodes a side); the map is the GP of the nearby ones."""
    rng = np.random.default_rng(13)
    pts = rng.uniform(-200, 200, (3000, 2))
    pts[:400] = rng.uniform(-12, 12, (400, 2))
    y = np.sin(pts[:, 0] / 3) + np.cos(pts[:, 1] / 4) + 0.1 * rng.standard_normal(len(pts))
    path = tmp_path / "regional.npy"
    np.save(path, np.column_stack([pts, y]))
    spec = CostMapSpec(
        source="measurements", file=str(path), resolution=0.1, sigma_f2=1.0, length_scale2=5.0, noise_var=0.01
    )
    cmap = build_costmap(spec, (-10.0, 10.0, -10.0, 10.0), use_cache=False)
    model = cmap.model
    assert isinstance(model, SKIGaussianProcess) and len(model.ux) < 150  # (20 + 12 sigma_l) / (sigma_l / 6)
    reach = 10.0 + 6 * np.sqrt(5.0)
    assert np.all(np.abs(model.sites) <= reach) and len(model.sites) == int(np.sum(np.all(np.abs(pts) <= reach, 1)))
