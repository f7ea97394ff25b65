"""The signed-distance screen behind :meth:`planner.model.world.World.is_free_xy`: the signed distance to the
nearest obstacle on a ``DISTANCE_GRID_M`` node grid over the workspace, clamped to [-clamp, +clamp], and
stored only in the tiles where the clamped distance is not constant.

A feasibility query only needs the distance near a zone's edge; far from every obstacle (or deep inside
one) the clamped value is a constant, so those tiles hold nothing. A 1 km field with a few dozen obstacles
stores a few per cent of its 1e8 nodes, a 90 m forest about all of its 8e5. The clamped distance is
1-Lipschitz like the distance itself, so its bilinear interpolation is within h / sqrt(2) of it, the
property the screen relies on. A tile of ``SCREEN_TILE`` cells holds ``SCREEN_TILE + 1`` nodes a side
(it shares its last row and column with the next tile), so every cell interpolates inside one tile.
"""

from __future__ import annotations

import math

import numpy as np

from planner.model.kernel import jit

__all__ = [
    "DISTANCE_GRID_M",
    "SCREEN_CLAMP_M",
    "SCREEN_TILE",
    "DistanceScreen",
    "screen_layout",
    "screen_nodes",
    "warm_up",
]

DISTANCE_GRID_M = 0.1  # node spacing (m) of the screen
SCREEN_TILE = 64  # cells per tile side (a power of 2: a node's tile and place in it are a shift and a mask)
_SHIFT = SCREEN_TILE.bit_length() - 1
_MASK = SCREEN_TILE - 1
SCREEN_CLAMP_M = 5.0  # the distance is stored up to the zone radius plus this (m)
FAR, DEEP = -1, -2  # tiles clamped to +clamp (far from every obstacle) and to -clamp (deep inside one)


def screen_layout(extent: tuple[float, float, float, float]) -> tuple[int, int, float, float, int, int]:
    """(nx, ny, hx, hy, tiles_x, tiles_y): the screen's nodes per axis, their spacing (m, at most
    ``DISTANCE_GRID_M``) and its tiles per axis over ``extent`` (xmin, xmax, ymin, ymax)."""
    xmin, xmax, ymin, ymax = extent
    nx = int(np.ceil((xmax - xmin) / DISTANCE_GRID_M)) + 1
    ny = int(np.ceil((ymax - ymin) / DISTANCE_GRID_M)) + 1
    hx, hy = (xmax - xmin) / (nx - 1), (ymax - ymin) / (ny - 1)
    return nx, ny, hx, hy, -(-(nx - 1) // SCREEN_TILE), -(-(ny - 1) // SCREEN_TILE)


def _tile_table(world, clamp: float) -> tuple[np.ndarray, list[np.ndarray]]:
    """The tile table (tiles_y, tiles_x): the stored tile's index, FAR or DEEP; and for each stored tile the
    indices of the obstacles that can set its clamped distance. A tile is constant when the distance at its
    centre is at least clamp + its half-diagonal from 0 (1-Lipschitz: every node then is beyond +-clamp)."""
    extent = world.workspace.extent
    _, _, hx, hy, tx, ty = screen_layout(extent)
    half = 0.5 * math.hypot(SCREEN_TILE * hx, SCREEN_TILE * hy)
    cx = extent[0] + (np.arange(tx) + 0.5) * SCREEN_TILE * hx
    cy = extent[2] + (np.arange(ty) + 0.5) * SCREEN_TILE * hy
    gx, gy = np.meshgrid(cx, cy)
    per_obstacle = np.stack([world.obstacle_distance_xy(k, gx, gy) for k in range(len(world.obstacles))])
    sd = per_obstacle.min(axis=0)
    table = np.where(sd >= clamp + half, FAR, DEEP).astype(np.int64)
    near = np.abs(sd) < clamp + half
    table[near] = np.arange(int(near.sum()))
    # the obstacles that can set a node's clamped distance: one farther at the centre than the nearest
    # obstacle plus a diagonal, or than the clamp plus half of one, is farther than that everywhere in the tile
    reach = per_obstacle[:, near] <= np.minimum(sd[near] + 2.0 * half, clamp + half)
    return table, [np.flatnonzero(col) for col in reach.T]


class DistanceScreen:
    """The clamped signed distance (m) of ``world``'s obstacles on the tiled node grid of the module
    docstring; ``clamp`` (m) at least a few node spacings. ``tiles`` holds the stored tiles, then one of
    +clamp and one of -clamp; ``table`` (tiles_y, tiles_x) the tile each place reads. ``values_xy``
    interpolates it bilinearly."""

    def __init__(self, world, clamp: float) -> None:
        self.extent = world.workspace.extent
        self.nx, self.ny, self.hx, self.hy, _, _ = screen_layout(self.extent)
        self.clamp = float(clamp)
        table, sources = _tile_table(world, self.clamp)
        t, k = SCREEN_TILE, len(sources)
        # two constant tiles after the stored ones stand for FAR and DEEP: every lookup is then one gather
        self.tiles = np.empty((k + 2, t + 1, t + 1))
        self.tiles[k], self.tiles[k + 1] = self.clamp, -self.clamp
        self.table = np.where(table == FAR, k, np.where(table == DEEP, k + 1, table))
        self._grid = np.array([*self.extent, self.hx, self.hy, self.nx, self.ny], dtype=float)  # for _interpolate
        rows, cols = np.nonzero(table >= 0)
        local = np.arange(t + 1)
        for i, r, c, obstacles in zip(table[rows, cols], rows, cols, sources, strict=True):
            xs = self.extent[0] + (c * t + local) * self.hx  # nodes past the grid's last are never read
            ys = self.extent[2] + (r * t + local) * self.hy
            gx, gy = np.meshgrid(xs, ys)
            d = np.full(gx.shape, np.inf)
            for j in obstacles:
                np.minimum(d, world.obstacle_distance_xy(int(j), gx, gy), out=d)
            np.clip(d, -self.clamp, self.clamp, out=self.tiles[i])

    @property
    def nodes(self) -> int:
        """Nodes stored (the tiles', the two constant ones included) plus the tile table's entries."""
        return int(self.tiles.size + self.table.size)

    def values_xy(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bilinear interpolation of the clamped distance at coordinate arrays of one shape (clamped to the
        extent), compiled (:func:`_interpolate`; :meth:`values_xy_reference` is its numpy original)."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        if x.shape != y.shape:
            raise ValueError(f"x, y: expected arrays of one shape, got {x.shape} and {y.shape}")
        out = _interpolate(x.ravel(), y.ravel(), self.tiles.reshape(-1), self.table, self._grid)
        return out.reshape(x.shape)

    def values_xy_reference(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """:meth:`values_xy` in numpy, the reference the tests hold the compiled lookup to."""
        xmin, xmax, ymin, ymax = self.extent
        fx = (np.clip(x, xmin, xmax) - xmin) / self.hx
        fy = (np.clip(y, ymin, ymax) - ymin) / self.hy
        ix = np.clip(fx.astype(np.intp), 0, self.nx - 2)
        iy = np.clip(fy.astype(np.intp), 0, self.ny - 2)
        tx, ty = fx - ix, fy - iy
        side = SCREEN_TILE + 1
        k = self.table[iy >> _SHIFT, ix >> _SHIFT]
        base = k * (side * side) + (iy & _MASK) * side + (ix & _MASK)
        v = self.tiles.reshape(-1)
        v00, v01, v10, v11 = v[base], v[base + 1], v[base + side], v[base + side + 1]
        bottom = v00 + tx * (v01 - v00)
        top = v10 + tx * (v11 - v10)
        return bottom + ty * (top - bottom)


@jit
def _interpolate(x: np.ndarray, y: np.ndarray, tiles: np.ndarray, table: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """The screen's bilinear lookup at points (x[i], y[i]) (m): ``tiles`` flat, ``table`` the tile of each
    place, ``grid`` (xmin, xmax, ymin, ymax, hx, hy, nx, ny). Same operations as the numpy reference."""
    xmin, xmax, ymin, ymax, hx, hy = grid[0], grid[1], grid[2], grid[3], grid[4], grid[5]
    nx, ny = int(grid[6]), int(grid[7])
    side = SCREEN_TILE + 1
    out = np.empty(x.shape[0])
    for i in range(x.shape[0]):
        fx = (min(max(x[i], xmin), xmax) - xmin) / hx
        fy = (min(max(y[i], ymin), ymax) - ymin) / hy
        ix = min(max(int(fx), 0), nx - 2)
        iy = min(max(int(fy), 0), ny - 2)
        tx, ty = fx - ix, fy - iy
        base = table[iy >> _SHIFT, ix >> _SHIFT] * (side * side) + (iy & _MASK) * side + (ix & _MASK)
        v00, v01, v10, v11 = tiles[base], tiles[base + 1], tiles[base + side], tiles[base + side + 1]
        bottom = v00 + tx * (v01 - v00)
        top = v10 + tx * (v11 - v10)
        out[i] = bottom + ty * (top - bottom)
    return out


def screen_nodes(world, clamp: float) -> int:
    """The nodes a :class:`DistanceScreen` of ``world`` stores (:attr:`DistanceScreen.nodes`), without
    building its tiles: what the size limits check before it is built."""
    if not len(world.obstacles):
        return 0
    table, _ = _tile_table(world, clamp)
    return (int((table >= 0).sum()) + 2) * (SCREEN_TILE + 1) ** 2 + table.size


def warm_up() -> None:
    """Compile (or load from the on-disk cache) the screen's lookup, outside any budget."""
    _interpolate(np.zeros(1), np.zeros(1), np.zeros((SCREEN_TILE + 1) ** 2), np.zeros((1, 1), dtype=np.int64), _TINY)


_TINY = np.array([0.0, 1.0, 0.0, 1.0, 1.0, 1.0, 2.0, 2.0])  # a one-cell grid: (xmin, xmax, ymin, ymax, hx, hy, nx, ny)
