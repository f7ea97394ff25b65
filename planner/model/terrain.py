"""Terrain: the ground's elevation under the workspace, for the simulated robot to drive on.

A scenario's optional ``[terrain]`` table names an elevation raster (:class:`TerrainSpec`): a ``.npy`` file
holding a 2-D array, or one array of a ``.npz`` (``array``), on the node grid ``grid[iy, ix]`` with iy = 0 at
``ymin`` and ix = 0 at ``xmin`` (the convention of the cost-map rasters), nodes on both borders of ``extent``
(xmin, xmax, ymin, ymax in m; it must cover the workspace). ``scale`` is the vertical scale: workspace metres
per raster unit (1/150 for metres of real terrain on a 1:150 model, so that slopes are the real ones).

The planner never reads the terrain (the cost map is the planner's view of it); the MuJoCo arena
(sim.execution.arena) builds a heightfield from :func:`load_terrain`. Every problem with the file or its values
raises :class:`TerrainError` with the scenario key at fault (``terrain.file``, ``terrain.array``...), which
planner.model.scenario turns into its one-line ScenarioError.
"""

from __future__ import annotations

import math
import zipfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from planner.util.inputs import array_problem
from planner.util.sizes import SizeEstimate

__all__ = ["Terrain", "TerrainError", "TerrainSpec", "load_terrain", "terrain_estimates"]


class TerrainError(ValueError):
    """A bad terrain file or value: ``key`` is the scenario key (``terrain.file``...), ``str(err)`` the problem."""

    def __init__(self, key: str, problem: str) -> None:
        super().__init__(problem)
        self.key = key

    def __reduce__(self):
        return type(self), (self.key, str(self))


@dataclass(frozen=True)
class TerrainSpec:
    """What a ``[terrain]`` table asks for: ``file`` (absolute path), ``array`` (name inside a ``.npz``, None for
    a ``.npy`` or a one-array ``.npz``), ``scale`` (m of workspace per raster unit, > 0) and ``extent``
    (xmin, xmax, ymin, ymax, m)."""

    file: str
    extent: tuple[float, float, float, float]
    scale: float = 1.0
    array: str | None = None


@dataclass(frozen=True, eq=False)
class Terrain:
    """An elevation surface: ``grid[iy, ix]`` in workspace metres (scale applied, read-only), iy = 0 at ymin,
    on the nodes of ``extent`` (borders included); bilinear between nodes."""

    grid: np.ndarray
    extent: tuple[float, float, float, float]

    def __post_init__(self) -> None:
        g = np.asarray(self.grid, dtype=float)
        if g.ndim != 2 or g.shape[0] < 2 or g.shape[1] < 2:
            raise ValueError(f"terrain grid: expected a 2-D array of at least 2 x 2 nodes, got shape {g.shape}")
        if not np.all(np.isfinite(g)):
            raise ValueError("terrain grid: non-finite elevation")
        xmin, xmax, ymin, ymax = (float(e) for e in self.extent)
        if not (xmax > xmin and ymax > ymin):
            raise ValueError(f"terrain extent: expected xmin < xmax and ymin < ymax, got {self.extent}")
        g = g.copy()
        g.flags.writeable = False
        object.__setattr__(self, "grid", g)
        object.__setattr__(self, "extent", (xmin, xmax, ymin, ymax))

    def _cell(self, x: float, y: float) -> tuple[int, int, float, float, float, float]:
        xmin, xmax, ymin, ymax = self.extent
        ny, nx = self.grid.shape
        hx, hy = (xmax - xmin) / (nx - 1), (ymax - ymin) / (ny - 1)
        fx = min(max((float(x) - xmin) / hx, 0.0), nx - 1.0)
        fy = min(max((float(y) - ymin) / hy, 0.0), ny - 1.0)
        ix, iy = min(int(fx), nx - 2), min(int(fy), ny - 2)
        return ix, iy, fx - ix, fy - iy, hx, hy

    def height(self, x: float, y: float) -> float:
        """Elevation (m) at (x, y), bilinear; clamped to the extent."""
        ix, iy, tx, ty, _, _ = self._cell(x, y)
        g = self.grid
        z0 = g[iy, ix] * (1 - tx) + g[iy, ix + 1] * tx
        z1 = g[iy + 1, ix] * (1 - tx) + g[iy + 1, ix + 1] * tx
        return float(z0 * (1 - ty) + z1 * ty)

    def gradient(self, x: float, y: float) -> tuple[float, float]:
        """(dz/dx, dz/dy) of the bilinear surface at (x, y) (m/m)."""
        ix, iy, tx, ty, hx, hy = self._cell(x, y)
        g = self.grid
        dzdx = ((g[iy, ix + 1] - g[iy, ix]) * (1 - ty) + (g[iy + 1, ix + 1] - g[iy + 1, ix]) * ty) / hx
        dzdy = ((g[iy + 1, ix] - g[iy, ix]) * (1 - tx) + (g[iy + 1, ix + 1] - g[iy, ix + 1]) * tx) / hy
        return float(dzdx), float(dzdy)


def _raster_shape(spec: TerrainSpec) -> tuple[int, ...] | None:
    """The raster's shape from the file's header alone (None if unknown: the loader then reports it)."""
    try:
        if Path(spec.file).suffix.lower() == ".npz":
            with zipfile.ZipFile(spec.file) as zf:
                names = [n[:-4] for n in zf.namelist() if n.endswith(".npy")]
                name = spec.array if spec.array is not None else (names[0] if len(names) == 1 else None)
                if name is None or name not in names:
                    return None
                with zf.open(name + ".npy") as fh:
                    return _header_shape(fh)
        with open(spec.file, "rb") as fh:
            return _header_shape(fh)
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None


def _header_shape(fh) -> tuple[int, ...]:
    version = np.lib.format.read_magic(fh)
    read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
    return tuple(int(s) for s in read(fh)[0])


def terrain_estimates(spec: TerrainSpec) -> list[SizeEstimate]:
    """The raster's node count (limit ``grid_nodes``), from the file's header, before anything is read."""
    shape = _raster_shape(spec)
    if not shape:
        return []
    n = float(math.prod(shape))
    return [SizeEstimate("grid_nodes", "terrain.file", "an elevation raster of {n} nodes", n, 8.0 * n)]


def _check_elevations(path: str, values: np.ndarray, scaled: str) -> None:
    """Raise TerrainError naming the first elevation that :func:`planner.util.inputs.array_problem` refuses."""
    problem = array_problem(values)
    if problem is not None:
        index, phrase = problem
        where = f" at grid[{index[0]}, {index[1]}]" if index else ""
        raise TerrainError("terrain.file", f"{path}: elevation{where}{scaled}: {phrase}")


def load_terrain(spec: TerrainSpec) -> Terrain:
    """Read and check the elevation raster of ``spec`` (cached while the file is unchanged); raises
    :class:`TerrainError`."""
    try:
        st = Path(spec.file).stat()
        stamp = (st.st_mtime_ns, st.st_size)
    except OSError:
        stamp = None
    return _load_terrain(spec, stamp)


@lru_cache(maxsize=8)
def _load_terrain(spec: TerrainSpec, _stamp) -> Terrain:
    path = spec.file
    if not (isinstance(spec.scale, int | float) and math.isfinite(spec.scale) and spec.scale > 0):
        raise TerrainError("terrain.scale", f"must be a finite number > 0, got {spec.scale}")
    suffix = Path(path).suffix.lower()
    try:
        if suffix == ".npz":
            with np.load(path, allow_pickle=False) as npz:
                names = list(npz.files)
                if spec.array is None:
                    if len(names) != 1:
                        raise TerrainError(
                            "terrain.array", f"{path}: holds {len(names)} arrays ({', '.join(names)}): name one"
                        )
                    name = names[0]
                elif spec.array not in names:
                    raise TerrainError(
                        "terrain.array", f"{path}: no array {spec.array!r} (arrays: {', '.join(names) or 'none'})"
                    )
                else:
                    name = spec.array
                raw = npz[name]
        elif suffix == ".npy":
            if spec.array is not None:
                raise TerrainError("terrain.array", f"only for a .npz file, not {path}")
            raw = np.load(path, allow_pickle=False)
        else:
            raise TerrainError("terrain.file", f"{path}: expected a .npy or .npz file")
    except TerrainError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise TerrainError("terrain.file", f"{path}: not a readable {suffix} array: {exc}") from None
    if raw.ndim != 2:
        raise TerrainError("terrain.file", f"{path}: expected a 2-D raster grid[iy, ix], got shape {raw.shape}")
    if raw.shape[0] < 2 or raw.shape[1] < 2:
        raise TerrainError("terrain.file", f"{path}: expected at least 2 x 2 nodes, got shape {raw.shape}")
    _check_elevations(path, raw, "")  # the file's values: real, finite, within the input range
    grid = np.asarray(raw, dtype=float) * float(spec.scale)
    _check_elevations(path, grid, f" x scale {spec.scale:g}")  # and once scaled to metres
    return Terrain(grid, spec.extent)
