"""The three ways a user gets a cost map, all producing the same :class:`~planner.costmap.CostMap`.

* ``gp-prior``: a draw from the GP prior (synthetic scenarios; the paper uses sigma_f^2 = 1.0,
  sigma_l^2 = 5.0). The prior is sampled exactly at a lattice of sites (or at random sites), and the map
  is the GP posterior mean given those samples.
* ``measurements``: a CSV of ``x, y, value`` rows; hyperparameters are learned by maximising the log
  marginal likelihood unless the scenario gives all three.
* ``raster``: a ``.npy`` array ``grid[iy, ix]`` on a node grid over ``extent``, either smoothed by the same
  GP regression (``interpolation = "gp"``) or used as-is with bilinear interpolation (``"bilinear"``).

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
import os
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from planner.costmap import (
    CostMap,
    GaussianProcess,
    Hyperparameters,
    LatticeGaussianProcess,
    fit_hyperparameters,
    sample_prior_lattice,
    sample_prior_sites,
)

__all__ = ["CacheConfigError", "CostMapSpec", "MapSourceError", "build_costmap", "cache_dir", "cache_entries",
           "cache_policy", "clear_cache"]

CACHE_FORMAT = 1  # bump when the map-building code changes what it produces
CACHE_MAX_ENTRY_MB = 256.0  # default per-entry cap: a larger map is rebuilt each time instead of cached
CACHE_MAX_MB = 2048.0  # default total cap, kept by removing the least recently used entries
_ENTRY_GLOB = "costmap-*.npz"


class CacheConfigError(ValueError):
    """A cache setting in the environment is unusable; the message is one line naming the variable."""


class MapSourceError(ValueError):
    """A cost-map data file or parameter is unusable; ``key`` names the scenario key at fault."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(message)
        self.key = key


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
        model = _measurement_model(spec)
    elif spec.source == "raster":
        raster, extent = _read_raster(spec, workspace)
        if spec.interpolation == "bilinear":
            raw = CostMap(raster, extent)
            return _normalised(raw.values_xy(*np.meshgrid(xs, ys)), workspace, raw, spec.normalize)
        model = _raster_model(spec, raster, extent)
    else:
        raise MapSourceError("costmap.source", f"unknown source {spec.source!r}")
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
    sites = np.column_stack([rng.uniform(xmin, xmax, spec.n_sites), rng.uniform(ymin, ymax, spec.n_sites)])
    samples = sample_prior_sites(sites, spec.sigma_f2, spec.length_scale2, rng)
    return GaussianProcess(sites, samples, spec.hyperparameters)


def _measurement_model(spec: CostMapSpec) -> GaussianProcess:
    data = read_measurements(spec.file)
    hyper = spec.hyperparameters
    if hyper is None:
        hyper = fit_hyperparameters(data[:, :2], data[:, 2], np.random.default_rng(spec.seed), spec.restarts)
    return GaussianProcess(data[:, :2], data[:, 2], hyper, prior_mean=float(np.mean(data[:, 2])))


def read_measurements(path: str) -> np.ndarray:
    """Read a CSV of x, y, value (m, m, cost) with an optional header; returns (n, 3)."""
    rows = []
    try:
        with open(path, newline="") as fh:
            for lineno, row in enumerate(csv.reader(fh), start=1):
                if not row or all(not c.strip() for c in row) or row[0].lstrip().startswith("#"):
                    continue
                if len(row) != 3:
                    raise MapSourceError("costmap.file", f"{path}: line {lineno}: expected 3 columns "
                                         f"x, y, value, found {len(row)}")
                try:
                    vals = [float(c) for c in row]
                except ValueError:
                    if not rows and lineno == 1:
                        continue  # header
                    raise MapSourceError("costmap.file", f"{path}: line {lineno}: non-numeric value") from None
                if not all(np.isfinite(vals)):
                    raise MapSourceError("costmap.file", f"{path}: line {lineno}: NaN or infinite value")
                rows.append(vals)
    except (OSError, UnicodeDecodeError) as exc:
        raise MapSourceError("costmap.file", f"{path}: cannot read: {exc}") from None
    if len(rows) < 3:
        raise MapSourceError("costmap.file", f"{path}: needs at least 3 measurements, found {len(rows)}")
    data = np.array(rows, dtype=float)
    if np.ptp(data[:, 0]) == 0 and np.ptp(data[:, 1]) == 0:
        raise MapSourceError("costmap.file", f"{path}: all {len(rows)} measurements are at the one point "
                             f"({data[0, 0]:g}, {data[0, 1]:g}); a map needs measurements at distinct places")
    return data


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


def _save(cmap: CostMap, path: Path, policy: tuple[float, float], describes: str = "") -> None:
    """Write a cache entry (atomically, with the user's umask) under ``policy`` (:func:`cache_policy`)."""
    max_entry, max_total = policy
    model = cmap.model
    arrays = {"grid": cmap.grid, "extent": np.array(cmap.extent), "affine": np.array([cmap.offset, cmap.scale]),
              "describes": np.array(describes)}
    if isinstance(model, LatticeGaussianProcess):
        arrays |= {"kind": np.array("lattice"), "xs": model.xs, "ys": model.ys, "values": model.values,
                   "hyper": np.array([model.hyper.sigma_f2, model.hyper.length_scale2, model.hyper.noise_var]),
                   "prior_mean": np.array(model.prior_mean)}
    elif isinstance(model, GaussianProcess):
        arrays |= {"kind": np.array("sites"), "sites": model.sites, "values": model.values,
                   "hyper": np.array([model.hyper.sigma_f2, model.hyper.length_scale2, model.hyper.noise_var]),
                   "prior_mean": np.array(model.prior_mean)}
    elif isinstance(model, CostMap):
        arrays |= {"kind": np.array("raster"), "raw_grid": model.grid, "raw_extent": np.array(model.extent)}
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
        kind = str(z["kind"])
        offset, scale = z["affine"]
        extent = tuple(z["extent"])
        model: GaussianProcess | LatticeGaussianProcess | CostMap | None = None
        if kind == "raster":
            model = CostMap(z["raw_grid"], tuple(z["raw_extent"]))
        elif kind in ("lattice", "sites"):
            hyper = Hyperparameters(*map(float, z["hyper"]))
            if kind == "lattice":
                model = LatticeGaussianProcess(z["xs"], z["ys"], z["values"], hyper, float(z["prior_mean"]))
            else:
                model = GaussianProcess(z["sites"], z["values"], hyper, float(z["prior_mean"]))
        return CostMap(z["grid"], extent, model, float(offset), float(scale))
