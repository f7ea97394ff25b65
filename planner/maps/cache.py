"""The on-disk cache of built cost maps, keyed by the spec, the workspace and the data files' bytes.

The directory comes only from what the user set (:func:`cache_dir`): ``$COSTAWARE_CACHE_DIR``, else
``$XDG_CACHE_HOME/costaware``, else ``$HOME/.cache/costaware``; with none of them set there is no cache
(maps are built every time, with one :class:`CacheWarning`), never a folder guessed from the account
database or a shared temporary folder; a folder these lead to that belongs to another user is not used
either (the same warning says so). A map whose entry would exceed
``$COSTAWARE_CACHE_MAX_ENTRY_MB`` (default 256) is not cached; after each write the least recently used
entries are removed until the cache holds at most ``$COSTAWARE_CACHE_MAX_MB`` (default 2048; a load counts
as a use). :func:`cache_entries` and :func:`clear_cache` list and empty it.

An entry that does not load (cut short by a full disk or a copy, overwritten, from a foreign program) is
damaged, not an error of the command: :func:`load_cached` warns once (:class:`CacheWarning`), removes it
and returns None so that the map is rebuilt and cached again; ``cache list`` shows it as damaged.

A tiled map (:mod:`planner.maps.tiled`) is one entry too: a folder ``tiles-<key>-<tile size>`` of files
written as its tiles are first touched, listed, capped, evicted and cleared as a whole.
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
import zipfile
import zlib
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from planner.maps.costmap import CostMap
from planner.maps.gp import GaussianProcess, Hyperparameters, LatticeGaussianProcess, RiskAdjustedModel
from planner.maps.scalable_gp import SKIGaussianProcess
from planner.maps.spec import CostMapSpec
from planner.util.files import atomic_output

__all__ = [
    "CacheConfigError",
    "CacheWarning",
    "cache_choice",
    "cache_dir",
    "cache_entries",
    "cache_key",
    "cache_policy",
    "clear_cache",
    "clear_entry",
    "load_cached",
    "load_entry",
    "save_entry",
]

CACHE_FORMAT = 2  # bump when the map-building code changes what it produces
CACHE_MAX_ENTRY_MB = 256.0  # default per-entry cap: a larger map is rebuilt each time instead of cached
CACHE_MAX_MB = 2048.0  # default total cap, kept by removing the least recently used entries
_ENTRY_GLOB = "costmap-*.npz"
_TILED_GLOB = "tiles-*"  # a tiled map's folder (planner.maps.tiled): its model, pyramid levels and tiles


class CacheConfigError(ValueError):
    """A cache setting in the environment is unusable; the message is one line naming the variable."""


class CacheWarning(UserWarning):
    """A cache problem that does not stop the command: a damaged entry was removed and its map is rebuilt, or
    no cache folder can be derived from the environment (maps are built every time); one line."""


# what reading a damaged .npz raises: a cut zip, a bad member header, a missing array, a cut deflate stream
_DAMAGED = (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error)


NO_CACHE = "no cost-map cache: none of COSTAWARE_CACHE_DIR, XDG_CACHE_HOME or HOME is set"


def _foreign_owner(folder: Path, base: Path) -> int | None:
    """The uid owning the first existing of ``folder`` and its parents up to ``base``, if that is not this
    process's user; else None (also where the platform has no uids)."""
    if not hasattr(os, "geteuid"):
        return None
    for p in (folder, *folder.parents):
        try:
            owner = p.stat().st_uid
        except OSError:
            if p == base:
                return None
            continue
        return owner if owner != os.geteuid() else None
    return None


def cache_choice() -> tuple[Path | None, str | None]:
    """(the cache folder, None), or (None, why there is none) -- see :func:`cache_dir`."""
    own = os.environ.get("COSTAWARE_CACHE_DIR", "")
    if own:
        return Path(own), None
    for var, sub in (("XDG_CACHE_HOME", ("costaware",)), ("HOME", (".cache", "costaware"))):
        value = os.environ.get(var, "")
        if value and os.path.isabs(value):
            folder = Path(value, *sub)
            owner = _foreign_owner(folder, Path(value))
            if owner is not None:
                return None, (
                    f"no cost-map cache: {var}={value} leads to a folder of another user (uid {owner}; this process "
                    f"runs as uid {os.geteuid()}); set COSTAWARE_CACHE_DIR to use one anyway"
                )
            return folder, None
    return None, NO_CACHE


def cache_dir() -> Path | None:
    """The cache folder: ``$COSTAWARE_CACHE_DIR`` (as given), else ``$XDG_CACHE_HOME/costaware``, else
    ``$HOME/.cache/costaware`` (each if set and not empty; the last two only if absolute, as the XDG
    specification asks, and only if the folder, or its nearest existing parent up to that variable's
    folder, belongs to this process's user); None otherwise (:func:`cache_choice` says why). Never
    ``pwd``'s home nor a shared folder: a process whose HOME is unset (a service, ``env -i``) or another
    user's (``sudo`` without ``-H``) would otherwise read and write a folder it does not own."""
    return cache_choice()[0]


def cache_policy() -> tuple[float, float]:
    """(largest entry, total size) in bytes, from ``$COSTAWARE_CACHE_MAX_ENTRY_MB`` and ``$COSTAWARE_CACHE_MAX_MB``
    (MB = 1e6 bytes; 0 turns caching off). Raises :class:`CacheConfigError` for a value that is not a number >= 0."""
    out = []
    for var, default in (
        ("COSTAWARE_CACHE_MAX_ENTRY_MB", CACHE_MAX_ENTRY_MB),
        ("COSTAWARE_CACHE_MAX_MB", CACHE_MAX_MB),
    ):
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
    the map's description (source, resolution, workspace) when the entry records it. A tiled map's folder is
    one entry (its size the sum of its files')."""
    folder = cache_dir()
    rows = []
    present = folder is not None and folder.is_dir()
    for path in folder.glob(_ENTRY_GLOB) if present else []:
        try:
            st = path.stat()
        except OSError:
            continue
        rows.append(
            {"path": str(path), "size_bytes": st.st_size, "last_used": st.st_mtime, "describes": _describe_entry(path)}
        )
    for path in folder.glob(_TILED_GLOB) if present else []:
        try:
            if not path.is_dir():
                continue
            size = sum(e.stat().st_size for e in os.scandir(path) if e.is_file())
            used = path.stat().st_mtime
        except OSError:
            continue
        model = path / "model.npz"
        rows.append(
            {
                "path": str(path),
                "size_bytes": size,
                "last_used": used,
                "describes": _describe_entry(model) if model.exists() else None,
            }
        )
    rows.sort(key=lambda r: r["last_used"], reverse=True)
    return rows


def _describe_entry(path: Path) -> str | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            return str(z["describes"]) if "describes" in z.files else None
    except _DAMAGED as exc:
        return f"damaged ({_reason(exc)}): removed and rebuilt on its next use"


def _reason(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {(str(exc).splitlines() or [''])[0]}"


def clear_cache() -> tuple[int, int]:
    """Remove every cached map (and leftover temporary files); returns (files removed, bytes freed)."""
    folder = cache_dir()
    n = freed = 0
    present = folder is not None and folder.is_dir()
    for path in [*folder.glob(_ENTRY_GLOB), *folder.glob("*.tmp.npz")] if present else []:
        try:
            size = path.stat().st_size
            path.unlink()
        except OSError:
            continue
        n, freed = n + 1, freed + size
    for path in folder.glob(_TILED_GLOB) if present else []:
        files, size = _remove_folder(path)
        n, freed = n + files, freed + size
    return n, freed


def clear_entry(path: Path) -> tuple[int, int]:
    """Remove one cache entry, a map's ``.npz`` or a tiled map's folder; returns (files removed, bytes freed)."""
    path = Path(path)
    if path.is_dir():
        return _remove_folder(path)
    try:
        size = path.stat().st_size
        path.unlink()
    except OSError:
        return 0, 0
    return 1, size


def _remove_folder(path: Path) -> tuple[int, int]:
    """Remove a tiled map's folder and its files; (files removed, bytes freed)."""
    n = freed = 0
    try:
        entries = [e for e in os.scandir(path) if e.is_file()] if path.is_dir() else []
    except OSError:
        return 0, 0
    for e in entries:
        try:
            size = e.stat().st_size
            os.unlink(e.path)
        except OSError:
            continue
        n, freed = n + 1, freed + size
    try:
        path.rmdir()
    except OSError:
        pass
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
        path = Path(r["path"])
        if path.is_dir():
            _remove_folder(path)
        else:
            try:
                path.unlink()
            except OSError:
                continue
        total -= r["size_bytes"]


def cache_key(spec: CostMapSpec, workspace: tuple[float, ...]) -> str:
    h = hashlib.sha256()
    h.update(
        json.dumps(
            {"format": CACHE_FORMAT, "spec": asdict(spec), "workspace": workspace}, sort_keys=True, default=str
        ).encode()
    )
    if spec.file:
        h.update(Path(spec.file).read_bytes())
    return h.hexdigest()[:32]


def _hyper_array(hyper: Hyperparameters) -> np.ndarray:
    return np.array([hyper.sigma_f2, hyper.length_scale2, hyper.noise_var])


def _model_arrays(model, prefix: str) -> dict[str, np.ndarray]:
    """The arrays that rebuild ``model`` without recomputation, keys prefixed (nested models nest)."""
    if isinstance(model, RiskAdjustedModel):
        return {
            prefix + "kind": np.array("risk"),
            prefix + "kappa": np.array(model.kappa),
            **_model_arrays(model.base, prefix + "base_"),
        }
    if isinstance(model, LatticeGaussianProcess):
        out = {
            "kind": np.array("lattice"),
            "xs": model.xs,
            "ys": model.ys,
            "values": model.values,
            "hyper": _hyper_array(model.hyper),
            "prior_mean": np.array(model.prior_mean),
        }
    elif isinstance(model, GaussianProcess):
        out = {
            "kind": np.array("sites"),
            "sites": model.sites,
            "values": model.values,
            "hyper": _hyper_array(model.hyper),
            "prior_mean": np.array(model.prior_mean),
        }
    elif isinstance(model, SKIGaussianProcess):
        out = {
            "kind": np.array("ski"),
            "sites": model.sites,
            "values": model.values,
            "hyper": _hyper_array(model.hyper),
            "prior_mean": np.array(model.prior_mean),
            "ux": model.ux,
            "uy": model.uy,
            "lattice_mean": model.lattice_mean,
        }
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
        return SKIGaussianProcess.from_state(
            z[prefix + "sites"],
            z[prefix + "values"],
            hyper,
            mean,
            z[prefix + "ux"],
            z[prefix + "uy"],
            z[prefix + "lattice_mean"],
        )
    raise ValueError(f"unknown cached model kind {kind!r}")


def save_entry(cmap: CostMap, path: Path, policy: tuple[float, float], describes: str = "") -> None:
    """Write a cache entry (atomically, with the user's umask) under ``policy`` (:func:`cache_policy`)."""
    max_entry, max_total = policy
    arrays = {
        "grid": cmap.grid,
        "extent": np.array(cmap.extent),
        "affine": np.array([cmap.offset, cmap.scale]),
        "describes": np.array(describes),
    }
    arrays |= _model_arrays(cmap.model, "model_")
    size = sum(np.asarray(a).nbytes for a in arrays.values())
    if size > min(max_entry, max_total):
        return  # too large to keep: rebuilt by each command instead
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_output(path, suffix=".tmp.npz") as out, open(out.tmp, "wb") as fh:
            np.savez(fh, **arrays)
        _evict(max_total, keep=path)
    except OSError:
        pass  # the cache is an optimisation; an unwritable cache directory only costs rebuild time


def load_cached(path: Path) -> CostMap | None:
    """The map cached at ``path``, or None if there is none or it is damaged (then removed, with one
    :class:`CacheWarning`); a load counts as a use (for the eviction order)."""
    if not path.exists():
        return None
    try:
        cmap = load_entry(path)
    except _DAMAGED as exc:
        warnings.warn(
            CacheWarning(f"the cached cost map {path} is damaged ({_reason(exc)}); removed, rebuilding it"),
            stacklevel=2,
        )
        try:
            path.unlink()
        except OSError:
            pass  # e.g. a read-only cache: the map is rebuilt each time
        return None
    try:
        os.utime(path)  # the least recently used entries are evicted first
    except OSError:
        pass
    return cmap


def load_entry(path: Path) -> CostMap:
    with np.load(path, allow_pickle=False) as z:
        offset, scale = z["affine"]
        model = _model_from(z, "model_")
        return CostMap(z["grid"], tuple(z["extent"]), model, float(offset), float(scale))
