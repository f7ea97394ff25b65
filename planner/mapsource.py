"""The three ways a user gets a cost map, all producing the same :class:`~planner.costmap.CostMap`.

* ``gp-prior``: a draw from the GP prior (synthetic scenarios; the paper uses sigma_f^2 = 1.0,
  sigma_l^2 = 5.0). The prior is sampled exactly at a lattice of sites (or at random sites), and the map
  is the GP posterior mean given those samples.
* ``measurements``: scattered ``x, y, value`` measurements (m, m, cost) in a CSV (comma-separated, an
  optional header line, ``#`` comments), a ``.npy`` array of shape (n, 3) or a ``.npz`` of three equal
  1-D arrays ``x``, ``y`` and ``value``; a million rows read in about a second. Hyperparameters are
  learned by maximising the log marginal likelihood unless the scenario gives all three. Up to
  :data:`~planner.scalable_gp.SCALABLE_ABOVE` measurements (``solver = "auto"``) the exact GP
  regresses them; above, the scalable one of :mod:`planner.scalable_gp` (SKI posterior mean, Vecchia
  hyperparameters); ``solver = "exact"`` or ``"scalable"`` forces either.
* ``raster``: a ``.npy`` array ``grid[iy, ix]`` on a node grid over ``extent``, either smoothed by the same
  GP regression (``interpolation = "gp"``) or used as-is with bilinear interpolation (``"bilinear"``).

A risk-aware map (``risk_kappa`` = kappa > 0, any GP source) is the posterior mean plus kappa posterior
standard deviations, so that a planner avoids ground the data barely constrain; the standard deviation is
evaluated on a sub-grid of the nodes (spacing about sigma_l / 16) and interpolated bilinearly
(:func:`~planner.costmap.std_on_grid`).

Maps are normalised to [0, 1] over the workspace unless the scenario sets ``normalize = false``, and
cached on disk under a key made of the spec and the data files' bytes, so a later command loads a map in
milliseconds. The cache directory is ``$COSTAWARE_CACHE_DIR`` or ``~/.cache/costaware``. Cache policy: a
map whose entry would exceed ``$COSTAWARE_CACHE_MAX_ENTRY_MB`` (default 256) is not cached; after each
write the least recently used entries are removed until the cache holds at most ``$COSTAWARE_CACHE_MAX_MB``
(default 2048; a load counts as a use). :func:`cache_entries` and :func:`clear_cache` list and empty it.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from planner.costmap import (
    EXACT_MAX_SITES,
    CostMap,
    GaussianProcess,
    Hyperparameters,
    LatticeGaussianProcess,
    RiskAdjustedModel,
    fit_hyperparameters,
    sample_prior_lattice,
    sample_prior_sites,
)
from planner.scalable_gp import SCALABLE_ABOVE, SKIGaussianProcess, fit_hyperparameters_vecchia

__all__ = ["CacheConfigError", "CostMapSpec", "MapSourceError", "build_costmap", "cache_dir", "cache_entries",
           "cache_policy", "clear_cache", "read_measurements"]

CACHE_FORMAT = 2  # bump when the map-building code changes what it produces
CACHE_MAX_ENTRY_MB = 256.0  # default per-entry cap: a larger map is rebuilt each time instead of cached
CACHE_MAX_MB = 2048.0  # default total cap, kept by removing the least recently used entries
_ENTRY_GLOB = "costmap-*.npz"
MEASUREMENT_COLUMNS = ("x", "y", "value")


class CacheConfigError(ValueError):
    """A cache setting in the environment is unusable; the message is one line naming the variable."""


class MapSourceError(ValueError):
    """A cost-map data file or parameter is unusable; ``key`` names the scenario key at fault."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(message)
        self.key = key

    def __reduce__(self):  # picklable (a benchmark worker's error reaches its parent process)
        return (type(self), (self.key, str(self)))


@dataclass(frozen=True)
class CostMapSpec:
    """Where a cost map comes from. Paths are absolute (the scenario loader resolves them)."""

    source: str  # "gp-prior" | "measurements" | "raster"
    resolution: float = 0.1  # m, grid node spacing for interpolation
    normalize: bool = True
    sigma_f2: float | None = None
    length_scale2: float | None = None  # m^2
    noise_var: float | None = None
    seed: int = 0  # prior draw (gp-prior) or hyperparameter-fit restarts (others)
    sites: str = "lattice"  # gp-prior: "lattice" or "random"
    site_spacing: float = 1.0  # m, gp-prior lattice
    n_sites: int = 1500  # gp-prior random sites
    restarts: int = 5
    file: str | None = None
    extent: tuple[float, float, float, float] | None = None  # raster extent; default the workspace
    interpolation: str = "gp"  # raster: "gp" or "bilinear"
    solver: str = "auto"  # measurements: "auto", "exact" or "scalable"
    risk_kappa: float = 0.0  # map = posterior mean + risk_kappa x posterior standard deviation

    @property
    def hyperparameters(self) -> Hyperparameters | None:
        if self.sigma_f2 is None:
            return None
        return Hyperparameters(self.sigma_f2, self.length_scale2, self.noise_var)


def cache_dir() -> Path:
    return Path(os.environ.get("COSTAWARE_CACHE_DIR", Path.home() / ".cache" / "costaware"))


def cache_policy() -> tuple[float, float]:
    """(largest entry, total size) in bytes, from ``$COSTAWARE_CACHE_MAX_ENTRY_MB`` and ``$COSTAWARE_CACHE_MAX_MB``
    (MB = 1e6 bytes; 0 turns caching off). Raises :class:`CacheConfigError` for a value that is not a number >= 0."""
    out = []
    for var, default in (("COSTAWARE_CACHE_MAX_ENTRY_MB", CACHE_MAX_ENTRY_MB),
                         ("COSTAWARE_CACHE_MAX_MB", CACHE_MAX_MB)):
        text = os.environ.get(var)
        try:
            value = default if text is None or not text.strip() else float(text)
        except ValueError:
            value = float("nan")
        if not value >= 0 or value == float("inf"):
            raise CacheConfigError(f"{var}: expected a size in MB (a number >= 0), got {text!r}")
        out.append(value * 1e6)
    return out[0], out[1]


def cache_entries() -> list[dict[str, Any]]:
    """The cached maps, most recently used first: path, size (bytes), last use (mtime, s since the epoch) and
    the map's description (source, resolution, workspace) when the entry records it."""
    folder = cache_dir()
    rows = []
    for path in folder.glob(_ENTRY_GLOB) if folder.is_dir() else []:
        try:
            st = path.stat()
        except OSError:
            continue
        rows.append({"path": str(path), "size_bytes": st.st_size, "last_used": st.st_mtime,
                     "describes": _describe_entry(path)})
    rows.sort(key=lambda r: r["last_used"], reverse=True)
    return rows


def _describe_entry(path: Path) -> str | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            return str(z["describes"]) if "describes" in z.files else None
    except (OSError, ValueError, KeyError, EOFError):
        return None


def clear_cache() -> tuple[int, int]:
    """Remove every cached map (and leftover temporary files); returns (files removed, bytes freed)."""
    folder = cache_dir()
    n = freed = 0
    for path in [*folder.glob(_ENTRY_GLOB), *folder.glob("*.tmp.npz")] if folder.is_dir() else []:
        try:
            size = path.stat().st_size
            path.unlink()
        except OSError:
            continue
        n, freed = n + 1, freed + size
    return n, freed


def _evict(max_total: float, keep: Path | None = None) -> None:
    """Remove least recently used entries until the cache holds at most ``max_total`` bytes."""
    rows = cache_entries()
    total = sum(r["size_bytes"] for r in rows)
    for r in reversed(rows):  # oldest first
        if total <= max_total:
            break
        if keep is not None and r["path"] == str(keep):
            continue
        try:
            Path(r["path"]).unlink()
        except OSError:
            continue
        total -= r["size_bytes"]


def _cache_key(spec: CostMapSpec, workspace: tuple[float, ...]) -> str:
    h = hashlib.sha256()
    h.update(json.dumps({"format": CACHE_FORMAT, "spec": asdict(spec), "workspace": workspace},
                        sort_keys=True, default=str).encode())
    if spec.file:
        h.update(Path(spec.file).read_bytes())
    return h.hexdigest()[:32]


def build_costmap(spec: CostMapSpec, workspace: tuple[float, float, float, float],
                  use_cache: bool = True) -> CostMap:
    """Build (or load from the cache) the cost map of ``spec`` over ``workspace`` (xmin, xmax, ymin, ymax)."""
    policy = cache_policy() if use_cache else None  # a bad setting is reported before any work
    key = _cache_key(spec, tuple(workspace)) if use_cache else None
    path = cache_dir() / f"costmap-{key}.npz" if key else None
    if path is not None and path.exists():
        try:
            cmap = _load(path)
            try:
                os.utime(path)  # the least recently used entries are evicted first
            except OSError:
                pass
            return cmap
        except (OSError, ValueError, KeyError, EOFError):
            pass  # a damaged cache entry is rebuilt
    cmap = _build_interruptibly(spec, workspace)
    if path is not None:
        _save(cmap, path, policy, describes=f"{spec.source}, {spec.resolution:g} m, workspace {list(workspace)}")
    return cmap


def _build_interruptibly(spec: CostMapSpec, workspace: tuple[float, float, float, float]) -> CostMap:
    """:func:`_build`, in a child process when it takes seconds (see :mod:`planner.interruptible`): the GP
    solves and eigendecompositions hold the GIL, and Ctrl-C must still act at once."""
    from planner import limits
    from planner.interruptible import call_interruptibly

    if limits.is_long(limits.costmap_estimates(spec, workspace, limits.data_shape(spec))):
        return call_interruptibly(_build, spec, workspace)
    return _build(spec, workspace)


def _node_grid(workspace: tuple[float, float, float, float], resolution: float):
    xmin, xmax, ymin, ymax = workspace
    nx = int(np.ceil((xmax - xmin) / resolution - 1e-9)) + 1
    ny = int(np.ceil((ymax - ymin) / resolution - 1e-9)) + 1
    return np.linspace(xmin, xmax, nx), np.linspace(ymin, ymax, ny)


def _build(spec: CostMapSpec, workspace: tuple[float, float, float, float]) -> CostMap:
    xs, ys = _node_grid(workspace, spec.resolution)
    if spec.source == "gp-prior":
        model = _prior_model(spec, workspace)
    elif spec.source == "measurements":
        model = _measurement_model(spec, workspace)
    elif spec.source == "raster":
        raster, extent = _read_raster(spec, workspace)
        if spec.interpolation == "bilinear":
            if spec.risk_kappa:
                raise MapSourceError("costmap.risk_kappa", "needs a GP posterior; a raster used as-is "
                                     "(interpolation = \"bilinear\") has none")
            raw = CostMap(raster, extent)
            return _normalised(raw.values_xy(*np.meshgrid(xs, ys)), workspace, raw, spec.normalize)
        model = _raster_model(spec, raster, extent)
    else:
        raise MapSourceError("costmap.source", f"unknown source {spec.source!r}")
    if spec.risk_kappa:
        model = RiskAdjustedModel(model, spec.risk_kappa)
    return _normalised(model.mean_on_grid(xs, ys), workspace, model, spec.normalize)


def _normalised(grid: np.ndarray, workspace, model, normalize: bool) -> CostMap:
    offset, scale = 0.0, 1.0
    if normalize:
        lo, hi = float(grid.min()), float(grid.max())
        if hi - lo <= 1e-12:
            raise MapSourceError("costmap.normalize", "the map is constant over the workspace; "
                                 "normalisation to [0, 1] is undefined (set normalize = false)")
        scale = 1.0 / (hi - lo)
        offset = -lo * scale
    elif grid.min() < 0:
        raise MapSourceError("costmap.normalize", f"the map takes negative values (min {grid.min():.4g}); "
                             "costs must be >= 0, so normalise it or shift the data")
    return CostMap(scale * grid + offset, workspace, model, offset, scale)


def _prior_model(spec: CostMapSpec, workspace) -> GaussianProcess | LatticeGaussianProcess:
    rng = np.random.default_rng(spec.seed)
    xmin, xmax, ymin, ymax = workspace
    if spec.sites == "lattice":
        sx, sy = _node_grid(workspace, spec.site_spacing)
        samples = sample_prior_lattice(sx, sy, spec.sigma_f2, spec.length_scale2, rng)
        return LatticeGaussianProcess(sx, sy, samples, spec.hyperparameters)
    if spec.n_sites > EXACT_MAX_SITES:
        raise MapSourceError("costmap.n_sites", f"random prior sites are regressed by the exact GP, at most "
                             f"{EXACT_MAX_SITES}; got {spec.n_sites} (use sites = \"lattice\" for more)")
    sites = np.column_stack([rng.uniform(xmin, xmax, spec.n_sites), rng.uniform(ymin, ymax, spec.n_sites)])
    samples = sample_prior_sites(sites, spec.sigma_f2, spec.length_scale2, rng)
    return GaussianProcess(sites, samples, spec.hyperparameters)


def _measurement_model(spec: CostMapSpec, workspace) -> GaussianProcess | SKIGaussianProcess:
    data = read_measurements(spec.file)
    n = len(data)
    xmin, xmax, ymin, ymax = workspace
    inside = (data[:, 0] >= xmin) & (data[:, 0] <= xmax) & (data[:, 1] >= ymin) & (data[:, 1] <= ymax)
    if not inside.any():  # e.g. a survey in map coordinates (UTM) and a workspace in local ones
        raise MapSourceError("costmap.file", f"{spec.file}: no measurement lies inside the workspace "
                             f"{tuple(workspace)} (they span x [{data[:, 0].min():.6g}, {data[:, 0].max():.6g}], "
                             f"y [{data[:, 1].min():.6g}, {data[:, 1].max():.6g}])")
    if np.ptp(data[:, 0]) == 0 and np.ptp(data[:, 1]) == 0:
        raise MapSourceError("costmap.file", f"{spec.file}: all {n} measurements are at one point; a GP needs "
                             "measurements spread over the workspace")
    scalable = spec.solver == "scalable" or (spec.solver == "auto" and n > SCALABLE_ABOVE)
    if not scalable and n > EXACT_MAX_SITES:
        raise MapSourceError("costmap.solver", f"the exact GP takes at most {EXACT_MAX_SITES} measurements, "
                             f"{spec.file} has {n} (use solver = \"auto\" or \"scalable\")")
    rng = np.random.default_rng(spec.seed)
    sites, values, prior_mean = data[:, :2], data[:, 2], float(np.mean(data[:, 2]))
    hyper = spec.hyperparameters
    if hyper is None and np.ptp(values) == 0:
        raise MapSourceError("costmap.file", f"{spec.file}: all {n} measurements have the value {values[0]:g}: "
                             "there is nothing to learn hyperparameters from (give sigma_f2, length_scale2 "
                             "and noise_var)")
    try:
        if not scalable:
            if hyper is None:
                hyper = fit_hyperparameters(sites, values, rng, spec.restarts)
            return GaussianProcess(sites, values, hyper, prior_mean=prior_mean)
        if hyper is None:
            hyper = fit_hyperparameters_vecchia(sites, values, rng, spec.restarts)
    except ValueError as exc:
        raise MapSourceError("costmap.file", f"{spec.file}: {exc}") from None
    # Measurements farther than 6 sigma_l from the workspace change the map there by < 2e-8 of their
    # weight: leave them out, so that a regional survey does not stretch the lattice beyond the workspace.
    reach = 6.0 * float(np.sqrt(hyper.length_scale2))
    near = ((data[:, 0] >= xmin - reach) & (data[:, 0] <= xmax + reach)
            & (data[:, 1] >= ymin - reach) & (data[:, 1] <= ymax + reach))
    try:
        return SKIGaussianProcess(sites[near], values[near], hyper, prior_mean=prior_mean, extent=tuple(workspace))
    except ValueError as exc:
        raise MapSourceError("costmap.length_scale2", str(exc)) from None


def read_measurements(path: str) -> np.ndarray:
    """Measurements x, y, value (m, m, cost) as an (n, 3) float array, n >= 3.

    ``.npy``: an array of shape (n, 3); ``.npz``: three equal 1-D arrays ``x``, ``y``, ``value``; any
    other name: CSV, comma-separated x, y, value, an optional header line, blank lines and ``#`` comments
    (to the end of a line) ignored. Raises :class:`MapSourceError` (key ``costmap.file``) whose message
    names the file, the line or row and field, and the problem.
    """
    suffix = Path(path).suffix.lower()
    if suffix == ".npy":
        data = _read_npy_measurements(path)
    elif suffix == ".npz":
        data = _read_npz_measurements(path)
    else:
        data = _read_csv_measurements(path)
    if len(data) < 3:
        raise MapSourceError("costmap.file", f"{path}: needs at least 3 measurements, found {len(data)}")
    return data


def _file_error(path: str, where: str, problem: str) -> MapSourceError:
    return MapSourceError("costmap.file", f"{path}: {where}{': ' if where else ''}{problem}")


def _check_finite(path: str, data: np.ndarray, row_label: str = "row {} (0-based)") -> np.ndarray:
    bad = ~np.isfinite(data)
    if bad.any():
        r, c = (int(i) for i in np.argwhere(bad)[0])
        raise _file_error(path, f"{row_label.format(r)}, field {MEASUREMENT_COLUMNS[c]}",
                          f"NaN or infinite value ({data[r, c]})")
    return data


def _read_npy_measurements(path: str) -> np.ndarray:
    try:
        arr = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise _file_error(path, "", f"not a readable .npy array: {exc}") from None
    if not isinstance(arr, np.ndarray) or arr.ndim != 2 or arr.shape[1] != 3 \
            or not np.issubdtype(arr.dtype, np.number):
        raise _file_error(path, "", f"expected a numeric array of shape (n, 3) with columns x, y, value, got "
                          f"shape {getattr(arr, 'shape', '?')} dtype {getattr(arr, 'dtype', '?')}")
    return _check_finite(path, arr.astype(float))


def _read_npz_measurements(path: str) -> np.ndarray:
    try:
        with np.load(path, allow_pickle=False) as z:
            names = list(z.keys())
            missing = [c for c in MEASUREMENT_COLUMNS if c not in names]
            if missing:
                raise _file_error(path, f"array {missing[0]}", f"missing (expected arrays x, y, value; found "
                                  f"{', '.join(names) or 'none'})")
            cols = [z[c] for c in MEASUREMENT_COLUMNS]
    except MapSourceError:
        raise
    except (OSError, ValueError, EOFError) as exc:
        raise _file_error(path, "", f"not a readable .npz archive: {exc}") from None
    for name, col in zip(MEASUREMENT_COLUMNS, cols, strict=True):
        if col.ndim != 1 or not np.issubdtype(col.dtype, np.number):
            raise _file_error(path, f"array {name}", f"expected a numeric 1-D array, got shape {col.shape} "
                              f"dtype {col.dtype}")
        if len(col) != len(cols[0]):
            raise _file_error(path, f"array {name}", f"has {len(col)} entries, x has {len(cols[0])}")
    return _check_finite(path, np.column_stack(cols).astype(float))


def _read_csv_measurements(path: str) -> np.ndarray:
    """Fast path: numpy's C parser; on anything it cannot take, the line-by-line reader decides (and
    names the offending line)."""
    try:
        with open(path, encoding="utf-8-sig", newline="") as fh:
            skip = 0
            for line in fh:  # the first line that holds data: a header if it is not numeric
                skip += 1
                text = line.split("#", 1)[0].strip()
                if text:
                    try:
                        [float(c) for c in text.split(",")]
                    except ValueError:
                        break  # a header: skip through it
                    skip -= 1
                    break
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "input contained no data": the slow path reports it
            data = np.loadtxt(path, delimiter=",", comments="#", skiprows=skip, ndmin=2, dtype=float,
                              encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError, ValueError):
        return _read_csv_lines(path)
    if data.shape[1] != 3 or not np.all(np.isfinite(data)):
        return _read_csv_lines(path)
    return data


def _read_csv_lines(path: str) -> np.ndarray:
    """The reference CSV reader: line by line, with the error messages."""
    rows = []
    header_allowed = True
    try:
        with open(path, encoding="utf-8-sig", newline="") as fh:
            for lineno, line in enumerate(fh, start=1):
                text = line.split("#", 1)[0]
                row = next(csv.reader([text]), [])
                if not row or all(not c.strip() for c in row):
                    continue
                if len(row) != 3:
                    raise _file_error(path, f"line {lineno}", f"expected 3 columns x, y, value, found {len(row)}")
                vals = []
                for name, cell in zip(MEASUREMENT_COLUMNS, row, strict=True):
                    try:
                        vals.append(float(cell))
                    except ValueError:
                        if header_allowed:
                            vals = None
                            break
                        raise _file_error(path, f"line {lineno}, field {name}",
                                          f"non-numeric value {cell.strip()!r}") from None
                    if not math.isfinite(vals[-1]):
                        raise _file_error(path, f"line {lineno}, field {name}",
                                          f"NaN or infinite value ({cell.strip()})")
                header_allowed = False
                if vals is not None:
                    rows.append(vals)
    except (OSError, UnicodeDecodeError) as exc:
        raise MapSourceError("costmap.file", f"{path}: cannot read: {exc}") from None
    return np.array(rows, dtype=float).reshape(-1, 3)


def _read_raster(spec: CostMapSpec, workspace):
    try:
        with open(spec.file, "rb") as fh:
            magic = fh.read(6)
    except OSError as exc:
        raise MapSourceError("costmap.file", f"{spec.file}: cannot read: {exc.strerror}") from None
    if magic != b"\x93NUMPY":
        raise MapSourceError("costmap.file", f"{spec.file}: not a readable .npy array: no NumPy header (a text "
                             "file?); save the raster with numpy.save")
    try:
        raster = np.load(spec.file, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise MapSourceError("costmap.file", f"{spec.file}: not a readable .npy array: {exc}") from None
    if raster.ndim != 2 or min(raster.shape) < 2 or not np.issubdtype(raster.dtype, np.number):
        raise MapSourceError("costmap.file", f"{spec.file}: expected a numeric 2-D array grid[iy, ix] with "
                             f"at least 2 x 2 nodes, got shape {raster.shape} dtype {raster.dtype}")
    raster = raster.astype(float)
    if not np.all(np.isfinite(raster)):
        raise MapSourceError("costmap.file", f"{spec.file}: contains NaN or infinite values")
    extent = tuple(spec.extent) if spec.extent is not None else tuple(workspace)
    return raster, extent


def _raster_model(spec: CostMapSpec, raster: np.ndarray, extent) -> LatticeGaussianProcess:
    xs = np.linspace(extent[0], extent[1], raster.shape[1])
    ys = np.linspace(extent[2], extent[3], raster.shape[0])
    hyper = spec.hyperparameters
    if hyper is None:
        hyper = fit_hyperparameters((xs, ys), raster, np.random.default_rng(spec.seed), spec.restarts)
    return LatticeGaussianProcess(xs, ys, raster, hyper, prior_mean=float(np.mean(raster)))


def _hyper_array(hyper: Hyperparameters) -> np.ndarray:
    return np.array([hyper.sigma_f2, hyper.length_scale2, hyper.noise_var])


def _model_arrays(model, prefix: str) -> dict[str, np.ndarray]:
    """The arrays that rebuild ``model`` without recomputation, keys prefixed (nested models nest)."""
    if isinstance(model, RiskAdjustedModel):
        return {prefix + "kind": np.array("risk"), prefix + "kappa": np.array(model.kappa),
                **_model_arrays(model.base, prefix + "base_")}
    if isinstance(model, LatticeGaussianProcess):
        out = {"kind": np.array("lattice"), "xs": model.xs, "ys": model.ys, "values": model.values,
               "hyper": _hyper_array(model.hyper), "prior_mean": np.array(model.prior_mean)}
    elif isinstance(model, GaussianProcess):
        out = {"kind": np.array("sites"), "sites": model.sites, "values": model.values,
               "hyper": _hyper_array(model.hyper), "prior_mean": np.array(model.prior_mean)}
    elif isinstance(model, SKIGaussianProcess):
        out = {"kind": np.array("ski"), "sites": model.sites, "values": model.values,
               "hyper": _hyper_array(model.hyper), "prior_mean": np.array(model.prior_mean),
               "ux": model.ux, "uy": model.uy, "lattice_mean": model.lattice_mean}
    elif isinstance(model, CostMap):
        out = {"kind": np.array("raster"), "raw_grid": model.grid, "raw_extent": np.array(model.extent)}
    else:
        out = {"kind": np.array("none")}
    return {prefix + k: v for k, v in out.items()}


def _model_from(z, prefix: str):
    kind = str(z[prefix + "kind"])
    if kind == "risk":
        return RiskAdjustedModel(_model_from(z, prefix + "base_"), float(z[prefix + "kappa"]))
    if kind == "raster":
        return CostMap(z[prefix + "raw_grid"], tuple(z[prefix + "raw_extent"]))
    if kind == "none":
        return None
    hyper = Hyperparameters(*map(float, z[prefix + "hyper"]))
    mean = float(z[prefix + "prior_mean"])
    if kind == "lattice":
        return LatticeGaussianProcess(z[prefix + "xs"], z[prefix + "ys"], z[prefix + "values"], hyper, mean)
    if kind == "sites":
        return GaussianProcess(z[prefix + "sites"], z[prefix + "values"], hyper, mean)
    if kind == "ski":
        return SKIGaussianProcess.from_state(z[prefix + "sites"], z[prefix + "values"], hyper, mean,
                                             z[prefix + "ux"], z[prefix + "uy"], z[prefix + "lattice_mean"])
    raise ValueError(f"unknown cached model kind {kind!r}")


def _save(cmap: CostMap, path: Path, policy: tuple[float, float], describes: str = "") -> None:
    """Write a cache entry (atomically, with the user's umask) under ``policy`` (:func:`cache_policy`)."""
    max_entry, max_total = policy
    arrays = {"grid": cmap.grid, "extent": np.array(cmap.extent), "affine": np.array([cmap.offset, cmap.scale]),
              "describes": np.array(describes)}
    arrays |= _model_arrays(cmap.model, "model_")
    size = sum(np.asarray(a).nbytes for a in arrays.values())
    if size > min(max_entry, max_total):
        return  # too large to keep: rebuilt by each command instead
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp.npz")
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **arrays)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
        tmp = None
        _evict(max_total, keep=path)
    except OSError:
        pass  # the cache is an optimisation; an unwritable cache directory only costs rebuild time
    finally:
        if tmp is not None:  # a failed write or Ctrl-C leaves no temporary file
            Path(tmp).unlink(missing_ok=True)


def _load(path: Path) -> CostMap:
    with np.load(path, allow_pickle=False) as z:
        offset, scale = z["affine"]
        model = _model_from(z, "model_")
        return CostMap(z["grid"], tuple(z["extent"]), model, float(offset), float(scale))
