"""Size limits: the machinery that refuses a problem larger than a limit before anything is allocated.

A layer that allocates a big array estimates its size from the numbers alone (a data file's header or line
count at most) as a :class:`SizeEstimate`: the cost map (:mod:`planner.maps.sizes`), the world, the
rollouts and the obstacles (:mod:`planner.model.sizes`), the fast-marching fields
(:func:`planner.methods.fields.fmm_estimate`), each planner's parameters (:mod:`planner.planners.sizes`)
and the lower bound (:func:`planner.bounds.reference_estimates`). :func:`check` compares them with the
limits; what exceeds one is refused with one line that names the scenario key at fault, the estimate, the
limit and how to raise it.

Limits are scenario keys: the ``[limits]`` table of a scenario file overrides :data:`DEFAULT_LIMITS`
(``limits.grid_nodes = 4e8`` lets a 2 km map at 0.1 m through). The defaults keep one command under a few
GB of memory; they bound sizes, not run times.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

__all__ = [
    "DEFAULT_LIMITS",
    "LIMIT_DOCS",
    "LONG_PHASE",
    "SizeEstimate",
    "SizeLimitError",
    "axis_nodes",
    "check",
    "count_text",
    "is_long",
    "side_text",
]

# The default limits and what each bounds. The memory figures are for one float64 array of that many nodes.
DEFAULT_LIMITS: dict[str, float] = {
    "grid_nodes": 1.5e8,  # cost-map node grid and the 0.1 m signed-distance screen (1.2 GB per array)
    "gp_sites": 5e3,  # scattered sites of an exact GP prior draw (dense n x n kernel, O(n^3))
    "gp_lattice_axis": 2.5e3,  # sites along one axis of a lattice GP (gp-prior lattice, raster "gp"), O(n^3)
    "measurements": 5e6,  # rows of a measurements CSV
    "ski_nodes": 1.7e7,  # nodes of the scalable GP's SKI lattice (4096 a side; ~2 GB with 1e6 measurements)
    "rollout_nodes": 1e6,  # cost-evaluation nodes of a plan across the workspace diagonal, or of a plan file
    "fmm_nodes": 4e7,  # nodes of one fast-marching grid (lower bound, lattice heuristic)
    "lattice_keys": 2e8,  # lattice A* (cell, heading bin) table: 16 bytes a key
    "batch_nodes": 1e8,  # cost nodes of one batch of rollouts a planner evaluates at once
    "obstacles": 1e3,  # obstacles: every exact distance query loops over them
    "plan_bytes": 5e7,  # bytes of a plan file: its JSON is parsed in memory (up to ~20 bytes of objects a byte)
    "heading_states": 4e8,  # (x, y, theta) states of the heading-aware reference's finest value grid (3.2 GB)
    "tile_memory_bytes": 4e9,  # bytes of a tiled cost map's tiles held in memory (its memory cap)
    "tile_disk_bytes": 2e10,  # bytes of a tiled cost map's tiles and pyramid on disk once every tile is touched
}
LIMIT_DOCS: dict[str, str] = {
    "grid_nodes": "nodes of the cost map's node grid and of the 0.1 m signed-distance screen's tiles",
    "gp_sites": 'scattered sites of an exact GP prior draw (costmap.sites = "random")',
    "gp_lattice_axis": 'sites along one axis of a lattice GP (gp-prior lattice, raster with interpolation "gp")',
    "measurements": "rows of a measurements CSV",
    "ski_nodes": "nodes of the scalable GP's lattice (SKI posterior mean of a survey above 1 000 measurements)",
    "rollout_nodes": "cost-evaluation nodes of a plan that crosses the workspace diagonal, and of a plan file's "
    "controls",
    "fmm_nodes": "nodes of one fast-marching grid (the lower bound at 0.05 m, the lattice heuristic)",
    "lattice_keys": "(cell, heading bin) keys of the lattice A* search",
    "batch_nodes": "cost nodes of one batch of rollouts a planner evaluates at once (samples, controls or "
    "lattice primitives)",
    "obstacles": "obstacles of a scenario (each distance query and the distance grid loop over them)",
    "plan_bytes": "bytes of a plan file (sim --plan, validate --plan), checked before it is read",
    "heading_states": "(x, y, theta) states of the heading-aware reference's finest value grid",
    "tile_memory_bytes": "bytes of a tiled cost map's tiles held in memory (tiles.memory_mb)",
    "tile_disk_bytes": "bytes of a tiled cost map's cache entry (tiles and pyramid) once every tile is touched",
}

EVAL_RESOLUTION_M = 0.05  # planner.model.objective's spacing of cost-evaluation nodes along a trajectory (m)


class SizeLimitError(ValueError):
    """A problem larger than a limit: ``str(err)`` is one line "<source>: <key>: <estimate>, above <limit>"."""

    def __init__(self, source: str, estimate: SizeEstimate, limit: float) -> None:
        mem = f" (about {_bytes(estimate.bytes)})" if estimate.bytes else ""
        what = estimate.what.replace("{n}", count_text(estimate.count))
        super().__init__(
            f"{source}: {estimate.key}: {what}{mem}, above the limit "
            f"limits.{estimate.limit} = {count_text(limit)}; to allow it, set limits.{estimate.limit} in the "
            "scenario's [limits] table"
        )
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


def count_text(x: float) -> str:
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


def axis_nodes(lo: float, hi: float, h: float) -> int:
    """Nodes of a node grid from lo to hi at spacing h, nodes on both borders (planner.maps.source)."""
    return int(math.ceil((hi - lo) / h - 1e-9)) + 1


def side_text(extent: tuple[float, float, float, float]) -> str:
    """A workspace's size for a message: "90 x 60 m"."""
    return f"{extent[1] - extent[0]:g} x {extent[3] - extent[2]:g} m"


def check(estimates: Iterable[SizeEstimate], limits: Mapping[str, float] | None, source: str) -> None:
    """Raise :class:`SizeLimitError` for the first estimate above its limit (``limits`` over the defaults)."""
    merged = {**DEFAULT_LIMITS, **(limits or {})}
    for est in estimates:
        if est.count > merged[est.limit]:
            raise SizeLimitError(source, est, merged[est.limit])


# Sizes from which a phase takes seconds: it then runs through planner.util.interruptible so that Ctrl-C acts at once.
LONG_PHASE: dict[str, float] = {
    "grid_nodes": 2e6,
    "gp_sites": 1e3,
    "gp_lattice_axis": 600,
    "measurements": 2e3,
    "ski_nodes": 1e5,
    "fmm_nodes": 1e6,
    "rollout_nodes": math.inf,
    "lattice_keys": math.inf,
    "obstacles": math.inf,
    "batch_nodes": math.inf,
    "plan_bytes": math.inf,
    "heading_states": 1e6,
    "tile_memory_bytes": math.inf,
    "tile_disk_bytes": math.inf,
}


def is_long(estimates: Iterable[SizeEstimate]) -> bool:
    """Whether any estimate reaches the size of a phase that takes seconds (:data:`LONG_PHASE`)."""
    return any(e.count >= LONG_PHASE[e.limit] for e in estimates)
