"""The four ways a user gets a cost map, all producing the same :class:`~planner.maps.costmap.CostMap`.

* ``gp-prior``: a draw from the GP prior (synthetic scenarios; the paper uses sigma_f^2 = 1.0,
  sigma_l^2 = 5.0). The prior is sampled exactly at a lattice of sites (or at random sites), and the map
  is the GP posterior mean given those samples.
* ``measurements``: scattered ``x, y, value`` measurements (m, m, cost) in a CSV (comma-separated, an
  optional header line, ``#`` comments), a ``.npy`` array of shape (n, 3) or a ``.npz`` of three equal
  1-D arrays ``x``, ``y`` and ``value``. Hyperparameters are
  learned by maximising the log marginal likelihood unless the scenario gives all three. Up to
  :data:`~planner.maps.scalable_gp.SCALABLE_ABOVE` measurements (``solver = "auto"``) the exact GP
  regresses them; above, the scalable one of :mod:`planner.maps.scalable_gp` (SKI posterior mean, Vecchia
  hyperparameters); ``solver = "exact"`` or ``"scalable"`` forces either.
* ``synthetic-survey``: a drone survey generated at build time, ``n_sites`` noisy measurements of one
  draw of the GP prior along lawnmower lines ``site_spacing`` apart or at uniform points
  (:mod:`planner.maps.synthetic`), then regressed like a measurements file; for large test fields whose
  survey would be tens of MB on disk.
* ``raster``: a ``.npy`` array ``grid[iy, ix]`` on a node grid over ``extent``, either smoothed by the same
  GP regression (``interpolation = "gp"``) or used as-is with bilinear interpolation (``"bilinear"``).

A risk-aware map (``risk_kappa`` = kappa > 0, any GP source) is the posterior mean plus kappa posterior
standard deviations, so that a planner avoids ground the data barely constrain; the standard deviation is
evaluated on a sub-grid of the nodes (spacing about sigma_l / 16) and interpolated bilinearly
(:func:`~planner.maps.costmap.std_on_grid`).

Maps are normalised to [0, 1] over the workspace unless the scenario sets ``normalize = false``, and
cached on disk (:mod:`planner.maps.cache`), so a later command loads a map in milliseconds. The files are
read by :mod:`planner.maps.readers`.
"""

from __future__ import annotations

import warnings

import numpy as np

from planner.maps.cache import CacheWarning, cache_choice, cache_key, cache_policy, load_cached, save_entry
from planner.maps.costmap import CostMap
from planner.maps.gp import (
    EXACT_MAX_SITES,
    GaussianProcess,
    LatticeGaussianProcess,
    RiskAdjustedModel,
    fit_hyperparameters,
    sample_prior_lattice,
    sample_prior_sites,
)
from planner.maps.readers import read_measurements, read_raster
from planner.maps.scalable_gp import SCALABLE_ABOVE, SKIGaussianProcess, fit_hyperparameters_vecchia
from planner.maps.sizes import costmap_estimates, data_shape
from planner.maps.spec import CostMapSpec, MapSourceError
from planner.maps.synthetic import synthetic_survey
from planner.util.interruptible import call_interruptibly
from planner.util.sizes import is_long

__all__ = ["build_costmap", "build_model", "normalisation"]


def build_costmap(spec: CostMapSpec, workspace: tuple[float, float, float, float], use_cache: bool = True) -> CostMap:
    """Build (or load from the cache) the cost map of ``spec`` over ``workspace`` (xmin, xmax, ymin, ymax)."""
    policy = cache_policy() if use_cache else None  # a bad setting is reported before any work
    folder, why = cache_choice() if use_cache else (None, None)
    if why:
        warnings.warn(CacheWarning(f"{why}; cost maps are built every time"), stacklevel=2)
    key = cache_key(spec, tuple(workspace)) if folder is not None else None
    path = folder / f"costmap-{key}.npz" if key else None
    cached = load_cached(path) if path is not None else None  # a damaged entry: None, with a warning
    if cached is not None:
        return cached
    cmap = _build_interruptibly(spec, workspace)
    if path is not None:
        save_entry(cmap, path, policy, describes=f"{spec.source}, {spec.resolution:g} m, workspace {list(workspace)}")
    return cmap


def _build_interruptibly(spec: CostMapSpec, workspace: tuple[float, float, float, float]) -> CostMap:
    """:func:`_build`, in a child process when it takes seconds (see :mod:`planner.util.interruptible`): the GP
    solves and eigendecompositions hold the GIL, and Ctrl-C must still act at once."""
    if is_long(costmap_estimates(spec, workspace, data_shape(spec))):
        return call_interruptibly(_build, spec, workspace)
    return _build(spec, workspace)


def _node_grid(workspace: tuple[float, float, float, float], resolution: float):
    xmin, xmax, ymin, ymax = workspace
    nx = int(np.ceil((xmax - xmin) / resolution - 1e-9)) + 1
    ny = int(np.ceil((ymax - ymin) / resolution - 1e-9)) + 1
    return np.linspace(xmin, xmax, nx), np.linspace(ymin, ymax, ny)


def build_model(spec: CostMapSpec, workspace: tuple[float, float, float, float]):
    """The model whose posterior mean (``.mean(points)``, ``.mean_on_grid(xs, ys)``) the map of ``spec`` samples:
    a GP (risk-adjusted when ``risk_kappa`` > 0), or the raw raster as a bilinear CostMap (``interpolation =
    "bilinear"``)."""
    if spec.source == "gp-prior":
        model = _prior_model(spec, workspace)
    elif spec.source == "measurements":
        model = _measurement_model(spec, workspace)
    elif spec.source == "synthetic-survey":
        model = _synthetic_model(spec, workspace)
    elif spec.source == "raster":
        raster, extent = read_raster(spec, workspace)
        if spec.interpolation == "bilinear":
            if spec.risk_kappa:
                raise MapSourceError(
                    "costmap.risk_kappa",
                    'needs a GP posterior; a raster used as-is (interpolation = "bilinear") has none',
                )
            return CostMap(raster, extent)
        model = _raster_model(spec, raster, extent)
    else:
        raise MapSourceError("costmap.source", f"unknown source {spec.source!r}")
    if spec.risk_kappa:
        model = RiskAdjustedModel(model, spec.risk_kappa)
    return model


def _build(spec: CostMapSpec, workspace: tuple[float, float, float, float]) -> CostMap:
    xs, ys = _node_grid(workspace, spec.resolution)
    model = build_model(spec, workspace)
    if isinstance(model, CostMap):  # a raster used as-is
        return _normalised(model.values_xy(*np.meshgrid(xs, ys)), workspace, model, spec.normalize)
    return _normalised(model.mean_on_grid(xs, ys), workspace, model, spec.normalize)


def _normalised(grid: np.ndarray, workspace, model, normalize: bool) -> CostMap:
    offset, scale = normalisation(float(grid.min()), float(grid.max()), normalize)
    return CostMap(scale * grid + offset, workspace, model, offset, scale)


def normalisation(lo: float, hi: float, normalize: bool) -> tuple[float, float]:
    """(offset, scale) of the map's affine normalisation ``scale * raw + offset`` for raw values in [lo, hi]: onto
    [0, 1] with ``normalize``, else the identity; a constant map to normalise, or negative costs kept as they
    are, is a MapSourceError (key ``costmap.normalize``)."""
    if normalize:
        if hi - lo <= 1e-12:
            raise MapSourceError(
                "costmap.normalize",
                "the map is constant over the workspace; normalisation to [0, 1] is undefined (set normalize = false)",
            )
        scale = 1.0 / (hi - lo)
        return -lo * scale, scale
    if lo < 0:
        raise MapSourceError(
            "costmap.normalize",
            f"the map takes negative values (min {lo:.4g}); costs must be >= 0, so normalise it or shift the data",
        )
    return 0.0, 1.0


def _prior_model(spec: CostMapSpec, workspace) -> GaussianProcess | LatticeGaussianProcess:
    rng = np.random.default_rng(spec.seed)
    xmin, xmax, ymin, ymax = workspace
    if spec.sites == "lattice":
        sx, sy = _node_grid(workspace, spec.site_spacing)
        samples = sample_prior_lattice(sx, sy, spec.sigma_f2, spec.length_scale2, rng)
        return LatticeGaussianProcess(sx, sy, samples, spec.hyperparameters)
    if spec.n_sites > EXACT_MAX_SITES:
        raise MapSourceError(
            "costmap.n_sites",
            f"random prior sites are regressed by the exact GP, at most "
            f'{EXACT_MAX_SITES}; got {spec.n_sites} (use sites = "lattice" for more)',
        )
    sites = np.column_stack([rng.uniform(xmin, xmax, spec.n_sites), rng.uniform(ymin, ymax, spec.n_sites)])
    samples = sample_prior_sites(sites, spec.sigma_f2, spec.length_scale2, rng)
    return GaussianProcess(sites, samples, spec.hyperparameters)


def _measurement_model(spec: CostMapSpec, workspace) -> GaussianProcess | SKIGaussianProcess:
    data = read_measurements(spec.file)
    n = len(data)
    xmin, xmax, ymin, ymax = workspace
    inside = (data[:, 0] >= xmin) & (data[:, 0] <= xmax) & (data[:, 1] >= ymin) & (data[:, 1] <= ymax)
    if not inside.any():  # e.g. a survey in map coordinates (UTM) and a workspace in local ones
        raise MapSourceError(
            "costmap.file",
            f"{spec.file}: no measurement lies inside the workspace "
            f"{tuple(workspace)} (they span x [{data[:, 0].min():.6g}, {data[:, 0].max():.6g}], "
            f"y [{data[:, 1].min():.6g}, {data[:, 1].max():.6g}])",
        )
    if np.ptp(data[:, 0]) == 0 and np.ptp(data[:, 1]) == 0:
        raise MapSourceError(
            "costmap.file",
            f"{spec.file}: all {n} measurements are at one point; a GP needs measurements spread over the workspace",
        )
    return _regression(spec, workspace, data, "costmap.file", spec.file)


def _synthetic_model(spec: CostMapSpec, workspace) -> GaussianProcess | SKIGaussianProcess:
    """The map of a synthetic survey: ``n_sites`` noisy measurements of one draw of the prior (``sigma_f2``,
    ``length_scale2``, ``noise_var``) over the workspace (:func:`~planner.maps.synthetic.synthetic_survey`),
    regressed like a measurements file: the hyperparameters learned from the survey (``fit``) or the true ones."""
    try:
        survey = synthetic_survey(
            spec.n_sites,
            tuple(workspace),
            spec.sigma_f2,
            spec.length_scale2,
            spec.noise_var,
            np.random.default_rng(spec.seed),
            pattern=spec.sites,
            line_spacing=spec.site_spacing,
        )
    except ValueError as exc:
        name, _, rest = str(exc).partition(": ")
        key = {"n": "n_sites", "pattern": "sites", "line_spacing": "site_spacing"}.get(name, name)
        raise MapSourceError(f"costmap.{key}", rest or str(exc)) from None
    data = np.column_stack([survey.points, survey.values])
    return _regression(spec, workspace, data, "costmap.n_sites", f"the synthetic survey of {spec.n_sites} measurements")


def _regression(
    spec: CostMapSpec, workspace, data: np.ndarray, key: str, what: str
) -> GaussianProcess | SKIGaussianProcess:
    """The GP of the (n, 3) measurements ``data`` (x, y m; value): the exact GP or the scalable one by
    ``spec.solver`` and n, hyperparameters given or fitted. ``key`` and ``what`` name the data in errors."""
    n = len(data)
    scalable = spec.solver == "scalable" or (spec.solver == "auto" and n > SCALABLE_ABOVE)
    if not scalable and n > EXACT_MAX_SITES:
        raise MapSourceError(
            "costmap.solver",
            f"the exact GP takes at most {EXACT_MAX_SITES} measurements, "
            f'{what} has {n} (use solver = "auto" or "scalable")',
        )
    rng = np.random.default_rng(spec.seed)
    sites, values, prior_mean = data[:, :2], data[:, 2], float(np.mean(data[:, 2]))
    hyper = spec.regression_hyperparameters
    if hyper is None and np.ptp(values) == 0:
        raise MapSourceError(
            key,
            f"{what}: all {n} measurements have the value {values[0]:g}: "
            "there is nothing to learn hyperparameters from (give sigma_f2, length_scale2 "
            "and noise_var)",
        )
    try:
        if not scalable:
            if hyper is None:
                hyper = fit_hyperparameters(sites, values, rng, spec.restarts)
            return GaussianProcess(sites, values, hyper, prior_mean=prior_mean)
        if hyper is None:
            hyper = fit_hyperparameters_vecchia(sites, values, rng, spec.restarts)
    except ValueError as exc:
        raise MapSourceError(key, f"{what}: {exc}") from None
    # Measurements farther than 6 sigma_l from the workspace change the map there by < 2e-8 of their
    # weight: leave them out, so that a regional survey does not stretch the lattice beyond the workspace.
    xmin, xmax, ymin, ymax = workspace
    reach = 6.0 * float(np.sqrt(hyper.length_scale2))
    near = (
        (data[:, 0] >= xmin - reach)
        & (data[:, 0] <= xmax + reach)
        & (data[:, 1] >= ymin - reach)
        & (data[:, 1] <= ymax + reach)
    )
    try:
        return SKIGaussianProcess(sites[near], values[near], hyper, prior_mean=prior_mean, extent=tuple(workspace))
    except ValueError as exc:
        raise MapSourceError("costmap.length_scale2", str(exc)) from None


def _raster_model(spec: CostMapSpec, raster: np.ndarray, extent) -> LatticeGaussianProcess:
    xs = np.linspace(extent[0], extent[1], raster.shape[1])
    ys = np.linspace(extent[2], extent[3], raster.shape[0])
    hyper = spec.regression_hyperparameters
    if hyper is None:
        hyper = fit_hyperparameters((xs, ys), raster, np.random.default_rng(spec.seed), spec.restarts)
    return LatticeGaussianProcess(xs, ys, raster, hyper, prior_mean=float(np.mean(raster)))
