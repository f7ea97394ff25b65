"""The layout of a tiled cost map, without a map: the node counts of its pyramid levels and the bytes of
its cache files. Shared by the tiled map (:mod:`planner.maps.tiled`) and its size estimates
(:mod:`planner.maps.sizes`), which must agree with what the map allocates and writes."""

from __future__ import annotations

import io

import numpy as np

__all__ = ["CRC_BYTES", "level_shape", "tile_file_bytes"]

CRC_BYTES = 4  # each tile and level file ends with the CRC-32 of its values (little-endian)


def level_shape(nx: int, ny: int, k: int) -> tuple[int, int]:
    """(ny_k, nx_k): nodes of pyramid level k, spacing about 2**k node spacings, nodes on both borders (every
    2**k-th node of the full grid when 2**k divides its cell count)."""
    f = 1 << k
    return max(2, -(-(ny - 1) // f) + 1), max(2, -(-(nx - 1) // f) + 1)


def _npy_header_bytes(shape: tuple[int, ...]) -> int:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False, "shape": tuple(shape)})
    return len(buf.getvalue())


def tile_file_bytes(shape: tuple[int, int]) -> int:
    """Bytes of the cache file of a (rows, columns) float64 tile or level: .npy header, values, CRC-32."""
    return _npy_header_bytes(shape) + 8 * shape[0] * shape[1] + CRC_BYTES
