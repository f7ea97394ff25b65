"""The cost map planners read: a Gaussian-process posterior mean evaluated once on a node grid.

Planners query C_map(x, y) millions of times, so :class:`CostMap` evaluates the posterior mean of its model
(:mod:`planner.maps.gp`, :mod:`planner.maps.scalable_gp`) once on a fine node grid and interpolates
bilinearly; the exact posterior stays available through :meth:`CostMap.exact`, and
:meth:`CostMap.interpolation_error` measures the difference. This module knows points and values, nothing
of robots or planners.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from planner.maps.gp import GaussianProcess, LatticeGaussianProcess, RiskAdjustedModel, as_points

__all__ = ["BilinearMap", "CostMap"]


class BilinearMap:
    """Bilinear interpolation on a node grid, shared by :class:`CostMap` and the tiled map
    (:class:`~planner.maps.tiled.TiledCostMap`): a subclass sets ``extent``, ``nx``, ``ny``, ``hx``, ``hy`` (node
    counts and spacings in m) and supplies the four nodes of cells (:meth:`_corners`), so that both compute
    the same numbers from the same nodes."""

    extent: tuple[float, ...]
    nx: int
    ny: int
    hx: float
    hy: float

    def _corners(self, ix: np.ndarray, iy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(g00, g01, g10, g11): the nodes (iy, ix), (iy, ix + 1), (iy + 1, ix), (iy + 1, ix + 1) of each cell."""
        raise NotImplementedError

    def _cells(self, x: np.ndarray, y: np.ndarray):
        fx = (np.clip(x, self.extent[0], self.extent[1]) - self.extent[0]) / self.hx
        fy = (np.clip(y, self.extent[2], self.extent[3]) - self.extent[2]) / self.hy
        ix = np.minimum(fx.astype(np.intp), self.nx - 2)
        iy = np.minimum(fy.astype(np.intp), self.ny - 2)
        return ix, iy, fx - ix, fy - iy

    def values_xy(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bilinear interpolation at coordinate arrays x, y of any (equal) shape; the hot path."""
        ix, iy, tx, ty = self._cells(x, y)
        g00, g01, g10, g11 = self._corners(ix, iy)
        bottom = g00 + tx * (g01 - g00)
        top = g10 + tx * (g11 - g10)
        return bottom + ty * (top - bottom)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, dtype=float)
        if p.shape[-1] != 2:
            raise ValueError(f"points: expected shape (..., 2) of (x, y) in m, got {p.shape}")
        return self.values_xy(p[..., 0], p[..., 1])

    def gradient(self, points: np.ndarray) -> np.ndarray:
        """Gradient (dC/dx, dC/dy) of the bilinear surface (per m), shape (..., 2)."""
        p = np.asarray(points, dtype=float)
        ix, iy, tx, ty = self._cells(p[..., 0], p[..., 1])
        g00, g01, g10, g11 = self._corners(ix, iy)
        dx = ((1 - ty) * (g01 - g00) + ty * (g11 - g10)) / self.hx
        dy = ((1 - tx) * (g10 - g00) + tx * (g11 - g01)) / self.hy
        return np.stack([dx, dy], axis=-1)

    def mean(self, points: np.ndarray) -> np.ndarray:
        """Alias of calling the map, so that a map can serve as another map's model."""
        return self(points)


class CostMap(BilinearMap):
    """A continuous cost map C_map: (N, 2) points in m -> (N,) cost values.

    ``grid[iy, ix]`` holds the map at the nodes x = xmin + ix h_x, y = ymin + iy h_y (nodes on both
    borders of ``extent = (xmin, xmax, ymin, ymax)``). Calling the map interpolates bilinearly (points
    outside the extent are clamped to it); :meth:`exact` evaluates the underlying model (the GP posterior
    mean, scaled like the grid), or the raw raster's bilinear surface when a raster is used as-is.
    Stored values are ``scale * raw + offset``: the affine normalisation to [0, 1] over the workspace.
    """

    def __init__(
        self,
        grid: np.ndarray,
        extent: tuple[float, float, float, float],
        model: GaussianProcess | LatticeGaussianProcess | RiskAdjustedModel | CostMap | None = None,
        offset: float = 0.0,
        scale: float = 1.0,
    ) -> None:
        self.grid = np.ascontiguousarray(grid, dtype=float)
        if self.grid.ndim != 2 or min(self.grid.shape) < 2:
            raise ValueError(f"grid: expected a 2-D array with at least 2 x 2 nodes, got {self.grid.shape}")
        self.extent = tuple(float(e) for e in extent)
        xmin, xmax, ymin, ymax = self.extent
        if not (xmax > xmin and ymax > ymin):
            raise ValueError(f"extent: expected xmin < xmax and ymin < ymax, got {self.extent}")
        self.ny, self.nx = self.grid.shape
        self.hx = (xmax - xmin) / (self.nx - 1)
        self.hy = (ymax - ymin) / (self.ny - 1)
        self.model = model
        self.offset = float(offset)
        self.scale = float(scale)
        self._flat = self.grid.ravel()

    @property
    def xs(self) -> np.ndarray:
        return np.linspace(self.extent[0], self.extent[1], self.nx)

    @property
    def ys(self) -> np.ndarray:
        return np.linspace(self.extent[2], self.extent[3], self.ny)

    @cached_property
    def value_range(self) -> tuple[float, float]:
        """(min, max) of the grid, computed once (a full pass over it)."""
        return float(self.grid.min()), float(self.grid.max())

    def _corners(self, ix: np.ndarray, iy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        k = iy * self.nx + ix
        g = self._flat
        return g[k], g[k + 1], g[k + self.nx], g[k + self.nx + 1]

    def exact(self, points: np.ndarray) -> np.ndarray:
        """The map's defining model at arbitrary points (GP posterior mean, normalised like the grid)."""
        p = as_points(np.asarray(points, dtype=float).reshape(-1, 2))
        if self.model is None:
            return self(p)
        return self.scale * self.model.mean(p) + self.offset

    def interpolation_error(self, rng: np.random.Generator, n_points: int = 20000) -> float:
        """Max |bilinear - exact| over ``n_points`` uniform random points of the extent."""
        xmin, xmax, ymin, ymax = self.extent
        pts = np.column_stack([rng.uniform(xmin, xmax, n_points), rng.uniform(ymin, ymax, n_points)])
        return float(np.max(np.abs(self(pts) - self.exact(pts))))
