"""Cost maps too large for one node grid: full-resolution tiles evaluated on first touch, a coarse pyramid.

A 1 km x 1 km field at 0.1 m has 1e8 nodes (800 MB). :class:`TiledCostMap` has the continuous-map interface
of :class:`~planner.maps.costmap.CostMap` (``values_xy``, calling, ``gradient``, ``value_range``, ``exact``,
``mean``, ``extent``) over the same node grid, but evaluates the model only on the square tiles of nodes a
query touches (one vectorised evaluation per tile), keeps them in a least-recently-used set capped in bytes
and stores them in the on-disk cache (:class:`TileStore`), from where later commands map them back
(``np.load(mmap_mode="r")``) instead of evaluating the model again. Tiles do not overlap; a cell on a seam
reads each of its four nodes from the tile holding it, so interpolation is CostMap's formula on the same
nodes, bit for bit. Beside the tiles, a pyramid of coarse levels (2x, 4x, ... the node spacing), each a
plain CostMap evaluated from the model, covers the whole field at once, and :meth:`TiledCostMap.window`
assembles a full-resolution CostMap of a sub-rectangle: a planner can run coarse everywhere, then fine
in a corridor.

A tiled entry of the cache is a folder ``tiles-<key>-<tile size>`` (the key of
:func:`~planner.maps.cache.cache_key`) holding ``model.npz`` (the model and the affine normalisation),
``level-<k>.npy`` per pyramid level and ``tile-<row>-<column>.npy`` per tile. Each ``.npy`` file ends
with the CRC-32 of its values, so that a damaged file is recognised, removed with one
:class:`~planner.maps.cache.CacheWarning` and evaluated again. The folder grows file by file up to the
cache's per-entry cap (later tiles are then evaluated each time they are needed), and the least recently
used entries are removed to keep the cache's total cap, as for every cache entry.
"""

from __future__ import annotations

import math
import os
import warnings
import zlib
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from planner.maps import cache
from planner.maps.cache import CacheWarning
from planner.maps.costmap import BilinearMap, CostMap
from planner.maps.sizes import costmap_estimates, data_shape, tiled_estimates
from planner.maps.source import build_model, normalisation
from planner.maps.spec import CostMapSpec, MapSourceError
from planner.maps.tile_layout import CRC_BYTES, level_shape, tile_file_bytes
from planner.util import sizes as size_limits
from planner.util.files import atomic_output
from planner.util.sizes import axis_nodes

__all__ = [
    "TileSpec",
    "TileStore",
    "TiledCostMap",
    "build_tiled_costmap",
    "level_shape",
    "tile_file_bytes",
]

_CHUNK_POINTS = 1 << 20  # points per call of a model's mean() when it has no mean_on_grid()


class MeanModel(Protocol):
    def mean(self, points: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class TileSpec:
    """How a map is tiled: ``tile_size`` nodes along each side of a tile, ``memory_mb`` the byte cap of the
    tiles held in memory (MB = 1e6 bytes), ``levels`` the pyramid levels k (spacing 2**k times the node
    spacing; None: 1, 2, ... up to the first level that fits in one tile)."""

    tile_size: int = 256
    memory_mb: float = 256.0
    levels: tuple[int, ...] | None = None

    def validated(self) -> TileSpec:
        """The spec itself; raises :class:`~planner.maps.spec.MapSourceError` naming the field at fault."""
        t = self.tile_size
        if isinstance(t, bool) or not isinstance(t, (int, np.integer)) or t < 1:
            raise MapSourceError("tiles.tile_size", f"expected a whole number of nodes >= 1, got {t!r}")
        m = self.memory_mb
        if isinstance(m, bool) or not isinstance(m, (int, float, np.number)) or not 0 < m < math.inf:
            raise MapSourceError("tiles.memory_mb", f"expected a size in MB > 0, got {m!r}")
        if m * 1e6 < 8.0 * t * t:
            raise MapSourceError(
                "tiles.memory_mb",
                f"{m:g} MB holds less than one tile of {t} x {t} nodes ({8.0 * t * t / 1e6:.3g} MB)",
            )
        for k in self.levels or ():
            if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= k <= 30:
                raise MapSourceError("tiles.levels", f"expected pyramid levels 1 to 30 (spacing 2**k), got {k!r}")
        return self

    def pyramid(self, nx: int, ny: int) -> tuple[int, ...]:
        """The pyramid levels of an ``nx`` x ``ny`` node grid, sorted and without repeats."""
        if self.levels is not None:
            return tuple(sorted(set(int(k) for k in self.levels)))
        out = [1]
        while max(level_shape(nx, ny, out[-1])) > self.tile_size and out[-1] < 30:
            out.append(out[-1] + 1)
        return tuple(out)


def _evaluate(model: MeanModel, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """The model on the node grid ys x xs, shape (len(ys), len(xs)): its ``mean_on_grid`` when it has one (the
    GPs' separable evaluation), else ``mean`` on the nodes, row blocks of about a million points at a time."""
    on_grid = getattr(model, "mean_on_grid", None)
    if on_grid is not None:
        return np.asarray(on_grid(xs, ys), dtype=float).reshape(len(ys), len(xs))
    out = np.empty((len(ys), len(xs)))
    rows = max(1, _CHUNK_POINTS // len(xs))
    for j in range(0, len(ys), rows):
        gx, gy = np.meshgrid(xs, ys[j : j + rows])
        out[j : j + rows] = np.asarray(model.mean(np.column_stack([gx.ravel(), gy.ravel()])), dtype=float).reshape(
            gx.shape
        )
    return out


class TileStore:
    """One tiled entry of the on-disk cost-map cache: a folder of ``.npy`` files, each ending with its CRC-32.

    ``policy`` is :func:`~planner.maps.cache.cache_policy`'s (largest entry, total) in bytes: a file that
    would take the folder beyond the per-entry cap is not written, and after writes the least recently used
    entries of the cache are removed down to the total cap. Opening a store counts as a use.
    """

    def __init__(self, folder: Path, policy: tuple[float, float]) -> None:
        self.folder = Path(folder)
        self.max_entry, self.max_total = policy
        self.bytes = 0
        if self.folder.is_dir():
            for entry in os.scandir(self.folder):
                if entry.is_file():
                    self.bytes += entry.stat().st_size
            try:
                os.utime(self.folder)
            except OSError:
                pass
        self._pending_evict = False

    def path(self, name: str) -> Path:
        return self.folder / name

    def load(self, name: str, shape: tuple[int, int]) -> np.ndarray | None:
        """The array stored as ``name`` (memory-mapped, then copied), or None if absent or damaged (then removed,
        with one CacheWarning)."""
        path = self.path(name)
        if not path.exists():
            return None
        try:
            size = path.stat().st_size
            mapped = np.load(path, mmap_mode="r", allow_pickle=False)
            if mapped.shape != tuple(shape) or mapped.dtype != np.float64:
                raise ValueError(f"holds a {mapped.dtype} array of shape {mapped.shape}, expected float64 {shape}")
            if size != tile_file_bytes(shape):
                raise ValueError(f"{size} bytes, expected {tile_file_bytes(shape)}")
            values = np.array(mapped)
            del mapped
            with open(path, "rb") as fh:
                fh.seek(-CRC_BYTES, os.SEEK_END)
                stored = int.from_bytes(fh.read(CRC_BYTES), "little")
            if stored != zlib.crc32(values):
                raise ValueError("its values do not match their checksum")
        except (OSError, ValueError, EOFError) as exc:
            warnings.warn(
                CacheWarning(f"the cached cost-map tile {path} is damaged ({_reason(exc)}); removed, rebuilding it"),
                stacklevel=3,
            )
            self._remove(path)
            return None
        return values

    def save(self, name: str, values: np.ndarray) -> bool:
        """Store ``values`` (float64, C order) as ``name`` if the entry stays within the per-entry cap; True if
        written. An unwritable cache only costs evaluation time."""
        size = tile_file_bytes(values.shape)
        path = self.path(name)
        old = path.stat().st_size if path.is_file() else 0
        if self.bytes - old + size > min(self.max_entry, self.max_total):
            return False
        values = np.ascontiguousarray(values, dtype=np.float64)
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            with atomic_output(path, suffix=".tmp.npy") as out, open(out.tmp, "wb") as fh:
                np.lib.format.write_array(fh, values, version=(1, 0), allow_pickle=False)
                fh.write(zlib.crc32(values).to_bytes(CRC_BYTES, "little"))
        except OSError:
            return False
        self.bytes += size - old
        self._pending_evict = True
        return True

    def save_model(self, arrays: dict[str, np.ndarray]) -> None:
        """Write ``model.npz`` (the model, extent, resolution and affine normalisation) if it fits the caps."""
        size = sum(np.asarray(a).nbytes for a in arrays.values())
        if self.bytes + size > min(self.max_entry, self.max_total):
            return
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            with atomic_output(self.path("model.npz"), suffix=".tmp.npz") as out, open(out.tmp, "wb") as fh:
                np.savez(fh, **arrays)
            self.bytes += self.path("model.npz").stat().st_size
        except OSError:
            return
        self._pending_evict = True

    def load_model(self) -> tuple[Any, np.ndarray] | None:
        """(the model, its affine (offset, scale)) from ``model.npz``, or None if absent or damaged (then removed,
        with one CacheWarning)."""
        path = self.path("model.npz")
        if not path.exists():
            return None
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
            model = cache._model_from(arrays, "model_")
            affine = np.asarray(arrays["affine"], dtype=float)
            if affine.shape != (2,):
                raise ValueError(f"affine: expected 2 numbers, got shape {affine.shape}")
        except cache._DAMAGED as exc:
            warnings.warn(
                CacheWarning(f"the cached cost map {path} is damaged ({_reason(exc)}); removed, rebuilding it"),
                stacklevel=3,
            )
            self._remove(path)
            return None
        return model, affine

    def clear(self) -> None:
        """Remove every file of the entry."""
        cache.clear_entry(self.folder)
        self.bytes = 0

    def evict(self) -> None:
        """Keep the cache's total cap (least recently used entries first, never this one) after writes."""
        if self._pending_evict:
            self._pending_evict = False
            cache._evict(self.max_total, keep=self.folder)

    def _remove(self, path: Path) -> None:
        try:
            size = path.stat().st_size
            path.unlink()
            self.bytes -= size
        except OSError:
            pass  # e.g. a read-only cache: the file is evaluated again each time


def _reason(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {(str(exc).splitlines() or [''])[0]}"


class TiledCostMap(BilinearMap):
    """A continuous cost map over ``extent`` whose full-resolution node grid is evaluated tile by tile on demand.

    The nodes are those of a CostMap built at ``resolution`` (m) over ``extent``: x = linspace(xmin, xmax,
    nx) with nx = ceil((xmax - xmin) / resolution) + 1, likewise y, values ``scale * model + offset``.
    Tile (r, c) holds the nodes of rows r T .. r T + T - 1 and columns c T .. c T + T - 1 (T =
    ``tiles.tile_size``; the last row and column of tiles may be smaller). ``model`` is any object with
    ``.mean(points)`` (points (N, 2) in m; a ``mean_on_grid(xs, ys)`` is used when present). ``store`` is
    the disk cache (None: tiles are evaluated again whenever they leave memory).
    """

    def __init__(
        self,
        model: MeanModel,
        extent: tuple[float, float, float, float],
        resolution: float,
        tiles: TileSpec | None = None,
        offset: float = 0.0,
        scale: float = 1.0,
        store: TileStore | None = None,
    ) -> None:
        self.tiles = (tiles or TileSpec()).validated()
        self.extent = tuple(float(e) for e in extent)
        xmin, xmax, ymin, ymax = self.extent
        if not (xmax > xmin and ymax > ymin):
            raise ValueError(f"extent: expected xmin < xmax and ymin < ymax, got {self.extent}")
        if not 0 < resolution < math.inf:
            raise MapSourceError("costmap.resolution", f"expected a node spacing in m > 0, got {resolution!r}")
        self.resolution = float(resolution)
        self.nx, self.ny = axis_nodes(xmin, xmax, resolution), axis_nodes(ymin, ymax, resolution)
        self.xs, self.ys = np.linspace(xmin, xmax, self.nx), np.linspace(ymin, ymax, self.ny)
        self.hx = (xmax - xmin) / (self.nx - 1)
        self.hy = (ymax - ymin) / (self.ny - 1)
        self.model = model
        self.offset, self.scale = float(offset), float(scale)
        self.store = store
        t = self.tiles.tile_size
        self.tile_rows, self.tile_cols = -(-self.ny // t), -(-self.nx // t)
        self.memory_cap = self.tiles.memory_mb * 1e6  # bytes
        self.memory_bytes = 0  # bytes of the tiles held in memory
        self.peak_memory_bytes = 0
        self.evaluated = 0  # tiles evaluated from the model (the rest came from memory or disk)
        self.loaded = 0  # tiles read back from the disk cache
        self._lru: OrderedDict[int, np.ndarray] = OrderedDict()
        self._tile_min = np.full(self.tile_rows * self.tile_cols, np.nan)
        self._tile_max = np.full(self.tile_rows * self.tile_cols, np.nan)
        self._levels: dict[int, CostMap] = {}
        self.level_ids = self.tiles.pyramid(self.nx, self.ny)

    # --- tiles -------------------------------------------------------------------------------------------

    def tile_bounds(self, tile: int) -> tuple[int, int, int, int]:
        """(row0, row1, col0, col1): the node rows and columns (end exclusive) of tile number ``tile``."""
        t = self.tiles.tile_size
        r, c = divmod(tile, self.tile_cols)
        return r * t, min((r + 1) * t, self.ny), c * t, min((c + 1) * t, self.nx)

    def tile(self, tile: int) -> np.ndarray:
        """The node values of tile number ``tile`` (row-major over tiles): from memory, else from the disk
        cache, else evaluated from the model (and stored); held in memory within the byte cap."""
        values = self._lru.get(tile)
        if values is not None:
            self._lru.move_to_end(tile)
            return values
        r0, r1, c0, c1 = self.tile_bounds(tile)
        name = f"tile-{tile // self.tile_cols}-{tile % self.tile_cols}.npy"
        values = self.store.load(name, (r1 - r0, c1 - c0)) if self.store is not None else None
        if values is None:
            values = self.scale * _evaluate(self.model, self.xs[c0:c1], self.ys[r0:r1]) + self.offset
            self.evaluated += 1
            if self.store is not None:
                self.store.save(name, values)
        else:
            self.loaded += 1
        values.setflags(write=False)
        self._tile_min[tile], self._tile_max[tile] = values.min(), values.max()
        while self._lru and self.memory_bytes + values.nbytes > self.memory_cap:
            _, old = self._lru.popitem(last=False)
            self.memory_bytes -= old.nbytes
        self._lru[tile] = values
        self.memory_bytes += values.nbytes
        self.peak_memory_bytes = max(self.peak_memory_bytes, self.memory_bytes)
        return values

    def _nodes(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Node values at integer node indices (any equal shapes), gathered tile by tile: each tile touched is
        fetched once per call, so the memory cap holds however many tiles the points span."""
        t = self.tiles.tile_size
        r, c = rows.ravel(), cols.ravel()
        ids = (r // t) * self.tile_cols + c // t
        if r.size and ids.min() == ids.max():  # all in one tile, as for a short stretch of path
            groups = [np.arange(r.size)]
        else:
            order = np.argsort(ids, kind="stable")
            groups = np.split(order, np.flatnonzero(np.diff(ids[order])) + 1) if r.size else []
        out = np.empty(r.size)
        for sel in groups:
            tile = int(ids[sel[0]])
            r0, _, c0, _ = self.tile_bounds(tile)
            out[sel] = self.tile(tile)[r[sel] - r0, c[sel] - c0]
        if self.store is not None:
            self.store.evict()
        return out.reshape(rows.shape)

    def _corners(self, ix: np.ndarray, iy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(g00, g01, g10, g11): the four nodes of each cell, fetched tile by tile in one pass."""
        rows = np.concatenate([iy.ravel(), iy.ravel(), iy.ravel() + 1, iy.ravel() + 1])
        cols = np.concatenate([ix.ravel(), ix.ravel() + 1, ix.ravel(), ix.ravel() + 1])
        g = self._nodes(rows, cols).reshape(4, *ix.shape)
        return g[0], g[1], g[2], g[3]

    # --- the continuous-map interface (values_xy, calling, gradient and mean from BilinearMap) -----------

    def exact(self, points: np.ndarray) -> np.ndarray:
        """The defining model at arbitrary points, normalised like the nodes."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        return self.scale * np.asarray(self.model.mean(p), dtype=float) + self.offset

    @cached_property
    def value_range(self) -> tuple[float, float]:
        """(min, max) over every full-resolution node: touches each tile once (evaluating those neither in
        memory nor on disk), so on a large field it costs a full pass; :meth:`coarse_range` does not."""
        for tile in np.flatnonzero(np.isnan(self._tile_min)):
            self.tile(int(tile))
        if self.store is not None:
            self.store.evict()
        return float(self._tile_min.min()), float(self._tile_max.max())

    def coarse_range(self) -> tuple[float, float]:
        """(min, max) over the nodes of the finest pyramid level: the field's range at that spacing."""
        return self.level(self.level_ids[0]).value_range

    # --- pyramid and windows -----------------------------------------------------------------------------

    def level(self, k: int) -> CostMap:
        """Pyramid level k (one of :attr:`level_ids`): a plain CostMap over the extent at about 2**k times the
        node spacing (:func:`level_shape`), the model evaluated on its nodes; built or loaded on first use."""
        if k not in self.level_ids:
            raise ValueError(f"level: expected one of the pyramid levels {list(self.level_ids)}, got {k!r}")
        cmap = self._levels.get(k)
        if cmap is not None:
            return cmap
        ny, nx = level_shape(self.nx, self.ny, k)
        grid = self.store.load(f"level-{k}.npy", (ny, nx)) if self.store is not None else None
        if grid is not None:
            return self._keep_level(k, grid)
        xmin, xmax, ymin, ymax = self.extent
        raw = _evaluate(self.model, np.linspace(xmin, xmax, nx), np.linspace(ymin, ymax, ny))
        return self.adopt_level(k, self.scale * raw + self.offset)

    def adopt_level(self, k: int, grid: np.ndarray) -> CostMap:
        """Take ``grid`` (the normalised model on level k's nodes, evaluated elsewhere) as level k, and store it."""
        if self.store is not None:
            self.store.save(f"level-{k}.npy", grid)
            self.store.evict()
        return self._keep_level(k, grid)

    def _keep_level(self, k: int, grid: np.ndarray) -> CostMap:
        cmap = CostMap(grid, self.extent, self.model, self.offset, self.scale)
        self._levels[k] = cmap
        return cmap

    def pyramid(self) -> list[CostMap]:
        """Every pyramid level, finest first (built or loaded now)."""
        return [self.level(k) for k in self.level_ids]

    def node_window(self, extent: tuple[float, float, float, float]) -> tuple[int, int, int, int]:
        """(row0, row1, col0, col1), end inclusive: the smallest node rectangle covering ``extent`` (m),
        clipped to the map, at least one cell each way."""
        xmin, xmax, ymin, ymax = (float(e) for e in extent)
        if not (xmax > xmin and ymax > ymin):
            raise ValueError(f"extent: expected xmin < xmax and ymin < ymax, got {tuple(extent)}")

        def span(lo: float, hi: float, origin: float, h: float, n: int) -> tuple[int, int]:
            a = min(max(int(math.floor((lo - origin) / h + 1e-9)), 0), n - 2)
            b = max(min(int(math.ceil((hi - origin) / h - 1e-9)), n - 1), a + 1)
            return a, b

        c0, c1 = span(xmin, xmax, self.extent[0], self.hx, self.nx)
        r0, r1 = span(ymin, ymax, self.extent[2], self.hy, self.ny)
        return r0, r1, c0, c1

    def window(self, extent: tuple[float, float, float, float]) -> CostMap:
        """A full-resolution CostMap of the nodes covering ``extent`` (xmin, xmax, ymin, ymax in m;
        :meth:`node_window`), assembled from the tiles: its grid is exactly those nodes, its extent theirs."""
        r0, r1, c0, c1 = self.node_window(extent)
        grid = np.empty((r1 - r0 + 1, c1 - c0 + 1))
        t = self.tiles.tile_size
        for tr in range(r0 // t, r1 // t + 1):
            for tc in range(c0 // t, c1 // t + 1):
                tile = tr * self.tile_cols + tc
                a0, a1, b0, b1 = self.tile_bounds(tile)
                lo_r, hi_r, lo_c, hi_c = max(a0, r0), min(a1, r1 + 1), max(b0, c0), min(b1, c1 + 1)
                grid[lo_r - r0 : hi_r - r0, lo_c - c0 : hi_c - c0] = self.tile(tile)[
                    lo_r - a0 : hi_r - a0, lo_c - b0 : hi_c - b0
                ]
        if self.store is not None:
            self.store.evict()
        box = (self.xs[c0], self.xs[c1], self.ys[r0], self.ys[r1])
        return CostMap(grid, box, self.model, self.offset, self.scale)


def build_tiled_costmap(
    spec: CostMapSpec,
    workspace: tuple[float, float, float, float],
    tiles: TileSpec | None = None,
    use_cache: bool = True,
    limits: Mapping[str, float] | None = None,
    source: str = "tiled cost map",
) -> TiledCostMap:
    """The tiled cost map of ``spec`` over ``workspace``: its model is built (or loaded from the cache entry
    ``tiles-<key>-<tile size>``) and its pyramid built or loaded at once; tiles come on first touch.

    First its sizes (:func:`~planner.maps.sizes.tiled_estimates`, and the GP's of
    :func:`~planner.maps.sizes.costmap_estimates` but not the full node grid, which is never allocated) are
    checked against ``limits`` (a scenario's ``[limits]`` table over the defaults): a
    :class:`~planner.util.sizes.SizeLimitError` whose one line starts with ``source``.

    With ``spec.normalize`` the affine normalisation maps the finest pyramid level's range to [0, 1] (the full
    grid is not evaluated for it), so full-resolution nodes may lie slightly outside [0, 1]; a field taking
    negative values without normalisation is refused, as for :func:`~planner.maps.source.build_costmap`.
    """
    tiles = (tiles or TileSpec()).validated()
    model_estimates = costmap_estimates(spec, workspace, data_shape(spec))[1:]  # [0] is the full node grid
    size_limits.check([*tiled_estimates(workspace, spec.resolution, tiles), *model_estimates], limits, source)
    store = None
    if use_cache:
        policy = cache.cache_policy()
        folder, why = cache.cache_choice()
        if why:
            warnings.warn(CacheWarning(f"{why}; cost maps are built every time"), stacklevel=2)
        if folder is not None:
            key = cache.cache_key(spec, tuple(workspace))
            store = TileStore(folder / f"tiles-{key}-{tiles.tile_size}", policy)
    loaded = store.load_model() if store is not None else None
    if loaded is not None:
        model, (offset, scale) = loaded
        cmap = TiledCostMap(model, workspace, spec.resolution, tiles, float(offset), float(scale), store)
        cmap.pyramid()
        return cmap
    model = build_model(spec, workspace)
    raw = TiledCostMap(model, workspace, spec.resolution, tiles)
    offset, scale = normalisation(*raw.coarse_range(), spec.normalize)
    cmap = TiledCostMap(model, workspace, spec.resolution, tiles, offset, scale, store)
    if store is not None:
        store.clear()  # tiles left without their model.npz were normalised by an affine map now lost
        store.save_model(
            {
                "affine": np.array([offset, scale]),
                "extent": np.array(cmap.extent),
                "describes": np.array(
                    f"{spec.source}, {spec.resolution:g} m, workspace {list(workspace)}, "
                    f"tiles of {tiles.tile_size} nodes"
                ),
                **cache._model_arrays(model, "model_"),
            }
        )
    for k in cmap.level_ids:  # the levels evaluated for the range, normalised in place as level() would
        grid = raw.level(k).grid
        grid *= scale
        grid += offset
        cmap.adopt_level(k, grid)
    return cmap
