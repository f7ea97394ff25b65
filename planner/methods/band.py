"""Fast marching on a band of tiles: the heading-free cost-to-go of :mod:`planner.methods.fields`, solved
only on the tiles of a band (the points near-optimal routes pass through), so that a 1 km field can be
marched at 0.1 m and 0.05 m where the whole grid (1e8 and 4e8 nodes) would not fit.

The nodes are those of the full grid at spacing h (``fields._node_axes``); tile (r, c) of T x T nodes holds
node rows rT .. rT + T - 1 and columns cT .. cT + T - 1, and only the band's tiles are stored (``table``
maps a tile to its slot, -1 off the band). Nodes off the band, in a zone or outside the workspace are
outside the domain, as masked nodes are for ``skfmm``. The scheme is first-order upwind fast marching
(Sethian's update on the four neighbours, accepted values only) with an indexed binary heap, compiled; the
front starts on the goal circle (nodes inside at 0, nodes within two cells outside at their distance to
the circle times their running cost / v).

The band is the sublevel set ``come + go <= limit`` of two coarse full-grid fields (cost-to-come from the
start, cost-to-go from the goal), widened by two coarse cells and one tile: every route of cost at most
``limit`` by the coarse fields stays inside it, so the band solve is the full-grid solve wherever the coarse
fields err by less than the slack between ``limit`` and the coarse optimum (docs/design/lower-bound.md).
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from planner.methods.fields import CostToGo, _node_axes
from planner.model.kernel import jit
from planner.util.sizes import LONG_PHASE

__all__ = ["BAND_BYTES_PER_NODE", "Band", "BandField", "band_from_fields", "cost_to_go_on_band"]

BAND_BYTES_PER_NODE = 26  # values and step cost (8 each), free flag and state (1 each), heap and its index (4 each)
_FILL_SLOTS = 256  # tiles whose running cost and free space are evaluated in one numpy call


@dataclass(frozen=True)
class Band:
    """The tiles of a node lattice of spacing ``h`` (m) with nodes x = x0 + i h (i < nx), y = y0 + j h
    (j < ny) that a solve stores: ``table[r, c]`` is the slot of tile (r, c) or -1; ``slot_rc[s]`` the tile
    of slot s. ``tile``: nodes per tile side."""

    h: float
    tile: int
    x0: float
    y0: float
    nx: int
    ny: int
    table: np.ndarray
    slot_rc: np.ndarray

    @property
    def slots(self) -> int:
        return len(self.slot_rc)

    @property
    def nodes(self) -> int:
        """Nodes stored (slots x tile^2; the last row and column of tiles are padded)."""
        return self.slots * self.tile * self.tile

    @property
    def area_fraction(self) -> float:
        """Share of the full grid's tiles in the band."""
        return self.slots / self.table.size

    def node_xy(self, slots: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, y, inside) of the nodes of ``slots``, each (len(slots), tile^2) in m; ``inside``: the node is
        on the lattice (False for the padding of the last row and column of tiles)."""
        t = self.tile
        local = np.arange(t)
        cols = (self.slot_rc[slots, 1, None] * t + local[None, :])[:, None, :]
        rows = (self.slot_rc[slots, 0, None] * t + local[None, :])[:, :, None]
        cols, rows = np.broadcast_arrays(cols, rows)
        inside = (cols < self.nx) & (rows < self.ny)
        x = self.x0 + self.h * cols
        y = self.y0 + self.h * rows
        return x.reshape(len(slots), -1), y.reshape(len(slots), -1), inside.reshape(len(slots), -1)


def band_from_fields(come: CostToGo, go: CostToGo, limit: float, scenario, h: float, tile: int = 64) -> Band:
    """The band of the lattice at spacing ``h`` (m) over ``scenario``'s workspace that holds every point with
    come + go <= ``limit`` (cost x s) on the coarse fields' common grid, widened by two coarse cells and
    then by one tile."""
    if come.values.shape != go.values.shape or come.extent != go.extent:
        raise ValueError(f"coarse fields: expected one grid, got {come.values.shape} and {go.values.shape}")
    if tile < 2:
        raise ValueError(f"tile: expected at least 2 nodes a side, got {tile}")
    xs, ys, h_eff = _node_axes(scenario, h)
    nx, ny = len(xs), len(ys)
    tiles_y, tiles_x = -(-ny // tile), -(-nx // tile)
    near = ndimage.binary_dilation(
        np.isfinite(come.values + go.values) & (come.values + go.values <= limit), iterations=2
    )
    cy, cx = np.nonzero(near)
    xmin, _, ymin, _ = come.extent
    tc = np.clip(((xmin + cx * come.h - xs[0]) / (tile * h_eff)).astype(np.intp), 0, tiles_x - 1)
    tr = np.clip(((ymin + cy * come.h - ys[0]) / (tile * h_eff)).astype(np.intp), 0, tiles_y - 1)
    marked = np.zeros((tiles_y, tiles_x), dtype=bool)
    marked[tr, tc] = True
    marked = ndimage.binary_dilation(marked, structure=np.ones((3, 3), dtype=bool))
    rr, cc = np.nonzero(marked)
    table = np.full((tiles_y, tiles_x), -1, dtype=np.int32)
    table[rr, cc] = np.arange(len(rr), dtype=np.int32)
    return Band(h_eff, tile, float(xs[0]), float(ys[0]), nx, ny, table, np.column_stack([rr, cc]).astype(np.int64))


@dataclass(frozen=True)
class BandField:
    """A cost-to-go field (cost x s) on a band: ``values[s]`` the tile of slot s, row-major (inf off the
    domain and where the front never came)."""

    band: Band
    values: np.ndarray
    wall_time_s: float

    def at_xy(self, x: float, y: float) -> float:
        """Bilinear interpolation at one point; inf where a corner node is off the band or unreached."""
        b = self.band
        fx, fy = (x - b.x0) / b.h, (y - b.y0) / b.h
        i = min(max(int(math.floor(fx)), 0), b.nx - 2)
        j = min(max(int(math.floor(fy)), 0), b.ny - 2)
        tx, ty = fx - i, fy - j
        corner = [[self._node(j + dj, i + di) for di in (0, 1)] for dj in (0, 1)]
        bottom = corner[0][0] + tx * (corner[0][1] - corner[0][0])
        top = corner[1][0] + tx * (corner[1][1] - corner[1][0])
        return float(bottom + ty * (top - bottom))

    def _node(self, row: int, col: int) -> float:
        b = self.band
        s = b.table[row // b.tile, col // b.tile]
        if s < 0:
            return math.inf
        return float(self.values[s, (row % b.tile) * b.tile + col % b.tile])


def cost_to_go_on_band(scenario, band: Band) -> BandField:
    """Solve |grad T| = (alpha + C_map) / v from the goal circle on the band's nodes (zones and the
    workspace's outside excluded by ``World.is_free_xy``, as in ``fields.cost_to_go``)."""
    t0 = time.perf_counter()
    tt = band.tile * band.tile
    running = np.empty((band.slots, tt))
    free = np.empty((band.slots, tt), dtype=bool)
    values = np.full((band.slots, tt), np.inf)
    gx, gy, r = float(scenario.goal[0]), float(scenario.goal[1]), float(scenario.goal_radius)
    v = scenario.car.speed
    for s0 in range(0, band.slots, _FILL_SLOTS):
        slots = np.arange(s0, min(s0 + _FILL_SLOTS, band.slots))
        x, y, inside = band.node_xy(slots)
        running[slots] = scenario.objective.running_cost_xy(x, y)
        free[slots] = inside & scenario.world.is_free_xy(x, y)
        phi = np.hypot(x - gx, y - gy) - r
        near = free[slots] & (phi <= 2.0 * band.h)
        values[slots] = np.where(near, np.maximum(phi, 0.0) * running[slots] / v, np.inf)
    if np.any(running[free] <= 0):
        raise ValueError("lower bound: the running cost alpha + C_map must be positive everywhere")
    running *= band.h / v  # the step cost of a cell, in place
    args = (band.table, band.slot_rc, band.tile, band.nx, band.ny, running, free, values)
    if band.nodes >= LONG_PHASE["fmm_nodes"]:
        _in_thread(_march, args)
    else:
        _march(*args)
    return BandField(band, values, time.perf_counter() - t0)


def _in_thread(fn, args: tuple) -> None:
    """Run a compiled call that releases the GIL in a daemon thread while the main thread waits in short
    joins: Python acts on Ctrl-C only between the main thread's bytecodes, and one march takes up to a
    minute. On an interrupt the command ends and the thread with the process (it writes only its arrays)."""
    failed: list[BaseException] = []

    def run() -> None:
        try:
            fn(*args)
        except BaseException as exc:  # re-raised on the main thread
            failed.append(exc)

    worker = threading.Thread(target=run, name="band-march", daemon=True)
    worker.start()
    while worker.is_alive():
        worker.join(0.1)
    if failed:
        raise failed[0]


@jit
def _node_id(table, tile, nx, ny, free, row, col):
    """The node id (slot * tile^2 + local index) of lattice node (row, col), or -1 off the domain."""
    if row < 0 or col < 0 or row >= ny or col >= nx:
        return -1
    s = table[row // tile, col // tile]
    if s < 0:
        return -1
    k = s * tile * tile + (row % tile) * tile + col % tile
    if not free[k]:
        return -1
    return k


@jit
def _sift_up(heap, pos, key, i):
    n = heap[i]
    while i > 0:
        parent = (i - 1) >> 1
        if key[heap[parent]] <= key[n]:
            break
        heap[i] = heap[parent]
        pos[heap[i]] = i
        i = parent
    heap[i] = n
    pos[n] = i


@jit
def _sift_down(heap, pos, key, i, size):
    n = heap[i]
    while True:
        child = 2 * i + 1
        if child >= size:
            break
        if child + 1 < size and key[heap[child + 1]] < key[heap[child]]:
            child += 1
        if key[heap[child]] >= key[n]:
            break
        heap[i] = heap[child]
        pos[heap[i]] = i
        i = child
    heap[i] = n
    pos[n] = i


@jit
def _upwind(table, tile, nx, ny, free, state, key, row, col, d_row, d_col):
    """Along one axis: the upwind accepted neighbour's (m, c) of the term c (T - m)^2 of the update, second
    order ((4 T1 - T2) / 3, 9 / 4) when the node two back is accepted and not above T1, else (T1, 1);
    (inf, 0) when neither neighbour is accepted."""
    t1, side = np.inf, 0
    for sign in (-1, 1):
        q = _node_id(table, tile, nx, ny, free, row + sign * d_row, col + sign * d_col)
        if q >= 0 and state[q] == 2 and key[q] < t1:
            t1, side = key[q], sign
    if side == 0:
        return np.inf, 0.0
    q2 = _node_id(table, tile, nx, ny, free, row + 2 * side * d_row, col + 2 * side * d_col)
    if q2 >= 0 and state[q2] == 2 and key[q2] <= t1:
        return (4.0 * t1 - key[q2]) / 3.0, 2.25
    return t1, 1.0


@jit
def _update(table, tile, nx, ny, free, state, key, f, row, col):
    """The value of node (row, col) from its accepted neighbours: the larger root of
    sum_axes c (T - m)^2 = f^2 (f: the cell's step cost), or the better one-axis value where both axes
    give no causal root."""
    mx, cx = _upwind(table, tile, nx, ny, free, state, key, row, col, 0, 1)
    my, cy = _upwind(table, tile, nx, ny, free, state, key, row, col, 1, 0)
    one = np.inf
    if cx > 0.0:
        one = min(one, mx + f / math.sqrt(cx))
    if cy > 0.0:
        one = min(one, my + f / math.sqrt(cy))
    if cx > 0.0 and cy > 0.0:
        qa = cx + cy
        qb = cx * mx + cy * my
        qc = cx * mx * mx + cy * my * my - f * f
        disc = qb * qb - qa * qc
        if disc >= 0.0:
            t = (qb + math.sqrt(disc)) / qa
            if t >= max(mx, my) and t < one:
                return t
    return one


@jit
def _march(table, slot_rc, tile, nx, ny, step_cost, free_2d, values_2d):
    """Fast marching (second order where the upwind nodes allow) in place on ``values_2d`` (finite entries:
    the initial front); ``step_cost``: the running cost times h / v of each node (cost x s per cell)."""
    free = free_2d.ravel()
    key = values_2d.ravel()
    f = step_cost.ravel()
    n_nodes = key.size
    state = np.zeros(n_nodes, dtype=np.uint8)  # 0 far, 1 in the heap, 2 accepted
    heap = np.empty(n_nodes, dtype=np.int32)
    pos = np.full(n_nodes, -1, dtype=np.int32)
    size = 0
    for k in range(n_nodes):
        if free[k] and key[k] < np.inf:
            heap[size] = k
            state[k] = 1
            _sift_up(heap, pos, key, size)
            size += 1
    tt = tile * tile
    d_row = (1, -1, 0, 0)
    d_col = (0, 0, 1, -1)
    while size > 0:
        k = heap[0]
        size -= 1
        if size > 0:
            heap[0] = heap[size]
            pos[heap[0]] = 0
            _sift_down(heap, pos, key, 0, size)
        state[k] = 2
        s = k // tt
        local = k - s * tt
        row = slot_rc[s, 0] * tile + local // tile
        col = slot_rc[s, 1] * tile + local % tile
        for d in range(4):
            m = _node_id(table, tile, nx, ny, free, row + d_row[d], col + d_col[d])
            if m < 0 or state[m] == 2:
                continue
            t = _update(table, tile, nx, ny, free, state, key, f[m], row + d_row[d], col + d_col[d])
            if t < key[m]:
                key[m] = t
                if state[m] == 0:
                    state[m] = 1
                    heap[size] = m
                    _sift_up(heap, pos, key, size)
                    size += 1
                else:
                    _sift_up(heap, pos, key, pos[m])
