"""Size limits: what a scenario (and a planner's parameters) will allocate, estimated before anything runs.

A scenario alone fixes the sizes of the big arrays: the cost map's node grid (workspace / resolution), the
signed-distance grid that screens feasibility (0.1 m), the GP the map is solved from (lattice sites per axis,
scattered sites, measurement rows, raster nodes), the cost-evaluation nodes of a plan (control periods x
Simpson nodes per period), the fast-marching grids of the lower bound, and, with a planner's parameters,
the lattice search's duplicate-detection table and heuristic grid; the obstacle count bounds the work of
every distance query. Each is estimated here from the numbers alone (a data file's header or line count at
most) and compared with a limit; what exceeds one is refused with one line that names the scenario key at
fault, the estimate, the limit and how to raise it.

Limits are scenario keys: the ``[limits]`` table of a scenario file overrides :data:`DEFAULT_LIMITS`
(``limits.grid_nodes = 4e8`` lets a 2 km map at 0.1 m through). The defaults keep one command under a few
GB of memory; they bound sizes, not run times.

This module only counts; :mod:`planner.scenario` (map and rollout sizes, on load and before the map is
built), the command line and the sweep (planner and reference sizes, before planning) call it.
"""

from __future__ import annotations

import math
import zipfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["DEFAULT_LIMITS", "LIMIT_DOCS", "LONG_PHASE", "SizeEstimate", "SizeLimitError", "check",
           "costmap_estimates", "data_shape", "is_long", "obstacle_estimates", "planner_estimates",
           "reference_estimates", "rollout_estimates"]

# The default limits and what each bounds. The memory figures are for one float64 array of that many nodes.
DEFAULT_LIMITS: dict[str, float] = {
    "grid_nodes": 1.5e8,        # cost-map node grid and the 0.1 m signed-distance grid (1.2 GB per array)
    "gp_sites": 5e3,            # scattered sites of an exact GP prior draw (dense n x n kernel, O(n^3))
    "gp_lattice_axis": 2.5e3,   # sites along one axis of a lattice GP (gp-prior lattice, raster "gp"), O(n^3)
    "measurements": 5e6,        # rows of a measurements CSV
    "rollout_nodes": 1e6,       # cost-evaluation nodes of a plan that crosses the workspace diagonal
    "fmm_nodes": 4e7,           # nodes of one fast-marching grid (lower bound, lattice heuristic)
    "lattice_keys": 2e8,        # lattice A* (cell, heading bin) table: 16 bytes a key
    "batch_nodes": 1e8,         # cost nodes of one batch of rollouts a planner evaluates at once
    "obstacles": 1e3,           # obstacles: every exact distance query loops over them
}
LIMIT_DOCS: dict[str, str] = {
    "grid_nodes": "nodes of the cost map's node grid and of the 0.1 m signed-distance grid",
    "gp_sites": "scattered sites of an exact GP prior draw (costmap.sites = \"random\")",
    "gp_lattice_axis": "sites along one axis of a lattice GP (gp-prior lattice, raster with interpolation "
                       "\"gp\")",
    "measurements": "rows of a measurements CSV",
    "rollout_nodes": "cost-evaluation nodes of a plan that crosses the workspace diagonal",
    "fmm_nodes": "nodes of one fast-marching grid (the lower bound at 0.05 m, the lattice heuristic)",
    "lattice_keys": "(cell, heading bin) keys of the lattice A* search",
    "batch_nodes": "cost nodes of one batch of rollouts a planner evaluates at once (samples, controls or "
                   "lattice primitives)",
    "obstacles": "obstacles of a scenario (each distance query and the distance grid loop over them)",
}

DISTANCE_GRID_M = 0.1  # planner.world's signed-distance grid spacing (m)
EVAL_RESOLUTION_M = 0.05  # planner.objective's spacing of cost-evaluation nodes along a trajectory (m)
BOUND_RESOLUTIONS_M = (0.2, 0.1, 0.05)  # planner.reference's fast-marching solves (check, coarse, fine)


class SizeLimitError(ValueError):
    """A problem larger than a limit: ``str(err)`` is one line "<source>: <key>: <estimate>, above <limit>"."""

    def __init__(self, source: str, estimate: SizeEstimate, limit: float) -> None:
        mem = f" (about {_bytes(estimate.bytes)})" if estimate.bytes else ""
        what = estimate.what.replace("{n}", _n(estimate.count))
        super().__init__(f"{source}: {estimate.key}: {what}{mem}, above the limit "
                         f"limits.{estimate.limit} = {_n(limit)}; to allow it, set limits.{estimate.limit} in the "
                         "scenario's [limits] table")
        self.source, self.key, self.estimate, self.limit = source, estimate.key, estimate, limit

    def __reduce__(self):  # picklable across a process pool
        return type(self), (self.source, self.estimate, self.limit)


@dataclass(frozen=True)
class SizeEstimate:
    """One estimated size: ``limit`` names the limit, ``key`` the scenario key (or parameter) that sets it,
    ``what`` describes the count (a format string with ``{n}`` for it), ``count`` is the count and ``bytes``
    the memory it implies (0 if unknown)."""

    limit: str
    key: str
    what: str
    count: float
    bytes: float = 0.0


def _n(x: float) -> str:
    """A count for a message: 90,001 below ten million, 1.5e8 above."""
    if x < 1e7:
        return f"{int(x):,}"
    mantissa, exponent = f"{x:.2e}".split("e")
    return f"{mantissa.rstrip('0').rstrip('.')}e{int(exponent)}"


def _bytes(b: float) -> str:
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if b >= size:
            return f"{b / size:.3g} {unit}"
    return f"{b / 1e3:.3g} kB"


def _axis(lo: float, hi: float, h: float) -> int:
    """Nodes of a node grid from lo to hi at spacing h, nodes on both borders (planner.mapsource)."""
    return int(math.ceil((hi - lo) / h - 1e-9)) + 1


def _side(extent: tuple[float, float, float, float]) -> str:
    return f"{extent[1] - extent[0]:g} x {extent[3] - extent[2]:g} m"


def check(estimates: Iterable[SizeEstimate], limits: Mapping[str, float] | None, source: str) -> None:
    """Raise :class:`SizeLimitError` for the first estimate above its limit (``limits`` over the defaults)."""
    merged = {**DEFAULT_LIMITS, **(limits or {})}
    for est in estimates:
        if est.count > merged[est.limit]:
            raise SizeLimitError(source, est, merged[est.limit])


# ------------------------------------------------------------------------------------------- estimates
def costmap_estimates(spec: Any, workspace: tuple[float, float, float, float],
                      data_shape: tuple[int, ...] | None = None) -> list[SizeEstimate]:
    """Sizes of building the cost map of ``spec`` (a :class:`~planner.mapsource.CostMapSpec`) over the
    workspace, and of the signed-distance grid. ``data_shape`` is the measurement row count ``(n,)`` or the
    raster's shape ``(ny, nx)`` when known (see :func:`data_shape`)."""
    xmin, xmax, ymin, ymax = workspace
    nodes = _axis(xmin, xmax, spec.resolution) * _axis(ymin, ymax, spec.resolution)
    out = [SizeEstimate("grid_nodes", "costmap.resolution",
                        f"{spec.resolution:g} m over the {_side(workspace)} workspace gives a cost-map node grid of "
                        "{n} nodes",
                        nodes, 8.0 * nodes),
           SizeEstimate("grid_nodes", "workspace",
                        f"the {_side(workspace)} workspace needs a {DISTANCE_GRID_M:g} m signed-distance grid of "
                        "{n} nodes",
                        _axis(xmin, xmax, DISTANCE_GRID_M) * _axis(ymin, ymax, DISTANCE_GRID_M),
                        8.0 * _axis(xmin, xmax, DISTANCE_GRID_M) * _axis(ymin, ymax, DISTANCE_GRID_M))]
    if spec.source == "gp-prior" and spec.sites == "lattice":
        axis = max(_axis(xmin, xmax, spec.site_spacing), _axis(ymin, ymax, spec.site_spacing))
        out.append(SizeEstimate("gp_lattice_axis", "costmap.site_spacing",
                                f"{spec.site_spacing:g} m over the {_side(workspace)} workspace gives GP lattice "
                                "axes of {n} sites", axis, 8.0 * axis * axis))
    elif spec.source == "gp-prior":
        out.append(SizeEstimate("gp_sites", "costmap.n_sites", "the exact GP prior draw on {n} sites needs a dense "
                                "kernel", spec.n_sites, 8.0 * spec.n_sites**2))
    elif spec.source == "measurements" and data_shape is not None:
        out.append(SizeEstimate("measurements", "costmap.file", f"{Path(spec.file).name} holds {{n}} measurement rows",
                                data_shape[0], 24.0 * data_shape[0]))
    elif spec.source == "raster" and data_shape is not None:
        ny, nx = (data_shape + (1, 1))[:2]
        out.append(SizeEstimate("grid_nodes", "costmap.file", f"{Path(spec.file).name} is a raster of {{n}} nodes",
                                nx * ny, 8.0 * nx * ny))
        if spec.interpolation == "gp":
            out.append(SizeEstimate("gp_lattice_axis", "costmap.file", f"{Path(spec.file).name} (interpolation "
                                    "\"gp\") gives GP lattice axes of {n} sites", max(nx, ny), 8.0 * max(nx, ny)**2))
    return out


def data_shape(spec: Any) -> tuple[int, ...] | None:
    """The size of a map's data file without reading its values: ``(rows,)`` of measurements (a CSV's line
    count, an upper bound; a ``.npy``'s or ``.npz``'s header), ``(ny, nx)`` of a ``.npy`` raster (its
    header); None if unknown or unreadable (the reader then reports the problem)."""
    if not spec.file:
        return None
    try:
        suffix = Path(spec.file).suffix.lower()
        if spec.source == "measurements" and suffix == ".npy":
            return (_npy_shape(spec.file)[0],)
        if spec.source == "measurements" and suffix == ".npz":
            with zipfile.ZipFile(spec.file) as zf, zf.open("x.npy") as fh:
                return (_npy_header_shape(fh)[0],)
        if spec.source == "measurements":
            rows, last = 0, b"\n"
            with open(spec.file, "rb") as fh:
                while block := fh.read(1 << 24):
                    rows += block.count(b"\n")
                    last = block[-1:]
            return (rows + (last != b"\n"),)  # a last line without its newline counts too
        if spec.source == "raster":
            return _npy_shape(spec.file)
    except (OSError, ValueError, KeyError, IndexError, EOFError, zipfile.BadZipFile):  # the reader reports it
        return None
    return None


def _npy_shape(path: str) -> tuple[int, ...]:
    with open(path, "rb") as fh:
        return _npy_header_shape(fh)


def _npy_header_shape(fh) -> tuple[int, ...]:
    """The shape in a ``.npy`` header, read from the open binary file ``fh`` (the header only, never the data)."""
    import numpy as np

    version = np.lib.format.read_magic(fh)
    read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
    return tuple(int(s) for s in read(fh)[0])


def rollout_estimates(speed: float, ts: float, workspace: tuple[float, float, float, float]) -> list[SizeEstimate]:
    """Cost-evaluation nodes of a plan across the workspace diagonal: control periods (diagonal / (v t_s)) x
    Simpson nodes per period (v t_s / 0.05 m, at least 2), what every planner's rollouts and the
    simulator's reference scale with."""
    diag = math.hypot(workspace[1] - workspace[0], workspace[3] - workspace[2])
    step = speed * ts
    periods = math.ceil(diag / step)
    per_period = max(2, math.ceil(step / EVAL_RESOLUTION_M - 1e-9))
    nodes = periods * (per_period + 1)
    return [SizeEstimate("rollout_nodes", "robot.ts",
                         f"t_s = {ts:g} s at {speed:g} m/s gives {_n(periods)} control periods of {_n(per_period)} "
                         f"cost nodes across the {diag:.4g} m workspace diagonal: {{n}} nodes per plan",
                         nodes, 24.0 * nodes)]


def obstacle_estimates(n_obstacles: int) -> list[SizeEstimate]:
    """The obstacle count: the signed-distance grid and every exact distance query loop over the obstacles."""
    return [SizeEstimate("obstacles", "obstacles", "the scenario has {n} obstacles", n_obstacles)]


def _fmm(key: str, h: float, workspace, why: str) -> SizeEstimate:
    n = _axis(workspace[0], workspace[1], h) * _axis(workspace[2], workspace[3], h)
    # skfmm and the grids around it (coordinates, speed, mask, result) hold about 12 float64 arrays
    return SizeEstimate("fmm_nodes", key, f"{why} at {h:g} m over the {_side(workspace)} workspace has {{n}} nodes",
                        n, 96.0 * n)


def reference_estimates(workspace: tuple[float, float, float, float]) -> list[SizeEstimate]:
    """The lower bound's fast-marching grids (0.2, 0.1 and 0.05 m) and the reference lattice's table."""
    from planner.planners.lattice import LatticeParams

    return [_fmm("workspace", min(BOUND_RESOLUTIONS_M), workspace, "the lower bound's fast-marching grid"),
            *_lattice("workspace", LatticeParams(), workspace, "the reference lattice")]


def _lattice(key: str, params: Any, workspace, who: str) -> list[SizeEstimate]:
    ncx = int(math.ceil((workspace[1] - workspace[0]) / params.cell_size)) + 1
    ncy = int(math.ceil((workspace[3] - workspace[2]) / params.cell_size)) + 1
    keys = ncx * ncy * params.heading_bins
    return [SizeEstimate("lattice_keys", key, f"{who} (cell_size = {params.cell_size:g} m, heading_bins = "
                         f"{params.heading_bins}) over the {_side(workspace)} workspace has {{n}} keys", keys,
                         16.0 * keys),
            _fmm(key, params.heuristic_resolution, workspace, f"{who}'s heuristic")]


def planner_estimates(planner: Any, workspace: tuple[float, float, float, float],
                      car: Any = None) -> list[SizeEstimate]:
    """Sizes a planner's parameters imply over the workspace (with ``car``, the scenario's
    :class:`~planner.dubins.DubinsCar`, for the batch sizes): the lattice table and heuristic grid of the
    lattice planners (both passes of ``lattice-astar-refined``), and the batch of rollouts evaluated at once
    (CE samples or fixed controls across the workspace diagonal; lattice primitives of a batch of nodes)."""
    p = getattr(planner, "params", None)
    name = getattr(planner, "name", "planner")
    if p is None:
        return []
    out = [] if car is None else _batches(name, p, workspace, car)
    if not all(hasattr(p, f) for f in ("cell_size", "heading_bins", "heuristic_resolution")):
        return out
    out += _lattice("--param cell_size/heading_bins/heuristic_resolution", p, workspace, name)
    if getattr(p, "fine_pass", False):
        from planner.planners.lattice import LatticeParams

        out += _lattice("--param fine_pass", LatticeParams(), workspace, f"{name}'s fine pass")
    return out


def _batches(name: str, p: Any, workspace, car: Any) -> list[SizeEstimate]:
    step = car.speed * car.ts
    per_period = max(2, math.ceil(step / EVAL_RESOLUTION_M - 1e-9))
    out = []
    rows = max((int(getattr(p, f, 0)) for f in ("n_samples", "n_samples_goal", "n_controls")), default=0)
    if rows:
        diag = math.hypot(workspace[1] - workspace[0], workspace[3] - workspace[2])
        nodes = rows * math.ceil(diag / step) * (per_period + 1)
        out.append(SizeEstimate("batch_nodes", "--param n_samples/n_samples_goal/n_controls",
                                f"{name}: a batch of {rows:,} rollouts across the {diag:.4g} m workspace diagonal has "
                                "{n} cost nodes", nodes, 8.0 * nodes))
    if hasattr(p, "batch_size") and hasattr(p, "durations") and hasattr(p, "heading_bins"):
        dtheta = 2 * math.pi / p.heading_bins
        periods = sum((2 * math.floor(car.max_turn_rate * n * car.ts / dtheta + 1e-12) + 1) * n
                      for n in set(int(d) for d in p.durations))
        nodes = p.batch_size * periods * per_period
        out.append(SizeEstimate("batch_nodes", "--param batch_size/durations/heading_bins",
                                f"{name}: a batch of {p.batch_size:,} lattice nodes expands primitives of {{n}} cost "
                                "nodes", nodes, 8.0 * nodes))
    return out


# Sizes from which a phase takes seconds: it then runs through planner.interruptible so that Ctrl-C acts at once.
LONG_PHASE: dict[str, float] = {"grid_nodes": 2e6, "gp_sites": 1e3, "gp_lattice_axis": 600, "measurements": 2e3,
                                "fmm_nodes": 1e6, "rollout_nodes": math.inf, "lattice_keys": math.inf,
                                "obstacles": math.inf, "batch_nodes": math.inf}


def is_long(estimates: Iterable[SizeEstimate]) -> bool:
    """Whether any estimate reaches the size of a phase that takes seconds (:data:`LONG_PHASE`)."""
    return any(e.count >= LONG_PHASE[e.limit] for e in estimates)
