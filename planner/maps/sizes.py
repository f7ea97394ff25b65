"""Size estimates of building a cost map: its node grid, the GP it is solved from (lattice axes, scattered
sites, measurement rows, raster nodes, a synthetic survey's field lattice), read from the numbers and the
data files' headers alone; and of a tiled map (:mod:`planner.maps.tiled`): its pyramid, the tiles it holds
in memory and its cache entry."""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from planner.maps.scalable_gp import LATTICE_RATIO, MAX_LATTICE, SCALABLE_ABOVE, ski_lattice, ski_solve_bytes
from planner.maps.synthetic import field_lattice, survey_bytes
from planner.maps.tile_layout import level_shape, tile_file_bytes
from planner.util.sizes import SizeEstimate, axis_nodes, side_text

__all__ = ["costmap_estimates", "data_shape", "tiled_estimates"]


def costmap_estimates(
    spec: Any, workspace: tuple[float, float, float, float], data_shape: tuple[int, ...] | None = None
) -> list[SizeEstimate]:
    """Sizes of building the cost map of ``spec`` (a :class:`~planner.maps.source.CostMapSpec`) over the
    workspace: its node grid, then the GP it is solved from. ``data_shape`` is the measurement row count ``(n,)`` or the
    raster's shape ``(ny, nx)`` when known (see :func:`data_shape`)."""
    xmin, xmax, ymin, ymax = workspace
    nodes = axis_nodes(xmin, xmax, spec.resolution) * axis_nodes(ymin, ymax, spec.resolution)
    out = [
        SizeEstimate(
            "grid_nodes",
            "costmap.resolution",
            f"{spec.resolution:g} m over the {side_text(workspace)} workspace gives a cost-map node grid of "
            "{n} nodes",
            nodes,
            8.0 * nodes,
        )
    ]
    if spec.source == "gp-prior" and spec.sites == "lattice":
        axis = max(axis_nodes(xmin, xmax, spec.site_spacing), axis_nodes(ymin, ymax, spec.site_spacing))
        out.append(
            SizeEstimate(
                "gp_lattice_axis",
                "costmap.site_spacing",
                f"{spec.site_spacing:g} m over the {side_text(workspace)} workspace gives GP lattice "
                "axes of {n} sites",
                axis,
                8.0 * axis * axis,
            )
        )
    elif spec.source == "gp-prior":
        out.append(
            SizeEstimate(
                "gp_sites",
                "costmap.n_sites",
                "the exact GP prior draw on {n} sites needs a dense kernel",
                spec.n_sites,
                8.0 * spec.n_sites**2,
            )
        )
    elif spec.source == "measurements" and data_shape is not None:
        out.append(
            SizeEstimate(
                "measurements",
                "costmap.file",
                f"{Path(spec.file).name} holds {{n}} measurement rows",
                data_shape[0],
                24.0 * data_shape[0],
            )
        )
        if spec.solver == "scalable" or (spec.solver == "auto" and data_shape[0] > SCALABLE_ABOVE):
            out.extend(_ski_estimate(spec, workspace, data_shape[0]))
    elif spec.source == "synthetic-survey":
        xs, ys = field_lattice(workspace, spec.length_scale2)
        out.append(
            SizeEstimate(
                "grid_nodes",
                "costmap.length_scale2",
                f"sigma_l = {np.sqrt(spec.length_scale2):.3g} m over the {side_text(workspace)} workspace gives the "
                "synthetic survey's field lattice of {n} nodes",
                len(xs) * len(ys),
                float(survey_bytes(spec.n_sites, workspace, spec.length_scale2)),
            )
        )
        out.append(
            SizeEstimate(
                "measurements",
                "costmap.n_sites",
                "the synthetic survey has {n} measurements",
                spec.n_sites,
                24.0 * spec.n_sites,
            )
        )
        if spec.solver == "scalable" or (spec.solver == "auto" and spec.n_sites > SCALABLE_ABOVE):
            out.extend(_ski_estimate(spec, workspace, spec.n_sites))
    elif spec.source == "raster" and data_shape is not None:
        ny, nx = (data_shape + (1, 1))[:2]
        out.append(
            SizeEstimate(
                "grid_nodes",
                "costmap.file",
                f"{Path(spec.file).name} is a raster of {{n}} nodes",
                nx * ny,
                8.0 * nx * ny,
            )
        )
        if spec.interpolation == "gp":
            out.append(
                SizeEstimate(
                    "gp_lattice_axis",
                    "costmap.file",
                    f'{Path(spec.file).name} (interpolation "gp") gives GP lattice axes of {{n}} sites',
                    max(nx, ny),
                    8.0 * max(nx, ny) ** 2,
                )
            )
    return out


def tiled_estimates(workspace: tuple[float, float, float, float], resolution: float, tiles: Any) -> list[SizeEstimate]:
    """Sizes of a tiled map at ``resolution`` (m) over ``workspace`` with ``tiles`` (a validated
    :class:`~planner.maps.tiled.TileSpec`), equal to what it allocates: the pyramid's nodes (all levels, in
    memory), the bytes of the largest set of whole tiles its memory cap admits, and the bytes of its cache
    entry's tile and level files once every tile has been touched (the cache's per-entry cap may keep it
    smaller)."""
    tiles = tiles.validated()
    xmin, xmax, ymin, ymax = workspace
    nx, ny = axis_nodes(xmin, xmax, resolution), axis_nodes(ymin, ymax, resolution)
    levels = tiles.pyramid(nx, ny)
    level_shapes = [level_shape(nx, ny, k) for k in levels]
    pyramid = sum(a * b for a, b in level_shapes)
    t = tiles.tile_size
    rows = [min(t, ny - r) for r in range(0, ny, t)]
    cols = [min(t, nx - c) for c in range(0, nx, t)]
    tile_bytes = sorted((8 * h * w for h in rows for w in cols), reverse=True)
    held = 0
    for b in tile_bytes:  # the largest tiles first: what the cap holds at most at once
        if held + b <= tiles.memory_mb * 1e6:
            held += b
    disk = sum(tile_file_bytes((h, w)) for h in rows for w in cols) + sum(map(tile_file_bytes, level_shapes))
    names = ", ".join(f"{resolution * (1 << k):g}" for k in levels)
    return [
        SizeEstimate(
            "grid_nodes",
            "tiles.levels",
            f"the pyramid of the tiled {side_text(workspace)} map (levels at {names} m) has {{n}} nodes",
            pyramid,
            8.0 * pyramid,
        ),
        SizeEstimate(
            "tile_memory_bytes",
            "tiles.memory_mb",
            f"{tiles.memory_mb:g} MB of tiles of {t} x {t} nodes holds {{n}} bytes in memory",
            held,
            held,
        ),
        SizeEstimate(
            "tile_disk_bytes",
            "tiles.tile_size",
            f"every tile of {t} x {t} nodes of the {side_text(workspace)} map at {resolution:g} m and its pyramid "
            "take {n} bytes on disk",
            disk,
            disk,
        ),
    ]


def _ski_estimate(spec: Any, workspace: tuple[float, float, float, float], n: int) -> list[SizeEstimate]:
    """The SKI lattice of a scalable measurements map and the bytes its solve allocates
    (:func:`~planner.maps.scalable_gp.ski_solve_bytes`): with a given length scale, the lattice over the
    workspace and the 6 sigma_l reach around it the map source keeps measurements from (a survey spanning
    the reach gives exactly this lattice); with a fitted one, the largest the solver builds."""
    hyper = spec.regression_hyperparameters
    if hyper is None:
        side = MAX_LATTICE
        count, ratio = side * side, LATTICE_RATIO
        what = "a fitted length scale gives an SKI lattice of at most {n} nodes"
        return [SizeEstimate("ski_nodes", "costmap.length_scale2", what, count, ski_solve_bytes(n, side, side, ratio))]
    reach = 6.0 * float(np.sqrt(hyper.length_scale2))
    xmin, xmax, ymin, ymax = workspace
    try:
        ux, uy = ski_lattice((xmin - reach, xmax + reach, ymin - reach, ymax + reach), hyper)
    except ValueError:  # too short a length scale: the map source reports it with its key
        return []
    ratio = float(np.sqrt(hyper.length_scale2)) / float(ux[1] - ux[0])
    what = (
        f"sigma_l = {np.sqrt(hyper.length_scale2):.3g} m over the {side_text(workspace)} workspace and its 6 sigma_l "
        "reach gives an SKI lattice of {n} nodes"
    )
    bytes_ = ski_solve_bytes(n, len(ux), len(uy), ratio)
    return [SizeEstimate("ski_nodes", "costmap.length_scale2", what, len(ux) * len(uy), bytes_)]


def data_shape(spec: Any) -> tuple[int, ...] | None:
    """The size of a map's data file without reading its values: ``(rows,)`` of measurements (a CSV's line
    count, LF, CRLF or CR ends, an upper bound; a ``.npy``'s or ``.npz``'s header), ``(ny, nx)`` of a ``.npy``
    raster (its header); None if unknown or unreadable (the reader then reports the problem)."""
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
            lf = cr = 0
            last = b"\n"
            with open(spec.file, "rb") as fh:
                while block := fh.read(1 << 24):
                    lf, cr = lf + block.count(b"\n"), cr + block.count(b"\r")
                    last = block[-1:]
            # LF, CRLF or old-Mac CR line ends; a last line without its line end counts too
            return (max(lf, cr) + (last not in (b"\n", b"\r")),)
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
    version = np.lib.format.read_magic(fh)
    read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
    return tuple(int(s) for s in read(fh)[0])
