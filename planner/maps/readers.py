"""Readers of cost-map data files: scattered ``x, y, value`` measurements (CSV, ``.npy`` (n, 3), ``.npz``
of arrays ``x``, ``y``, ``value``) and ``.npy`` rasters. Every problem is a :class:`MapSourceError` naming
the file, the row or array and what is wrong."""

from __future__ import annotations

import csv
import math
import warnings
from pathlib import Path

import numpy as np

from planner.maps.spec import CostMapSpec, MapSourceError

__all__ = ["MEASUREMENT_COLUMNS", "read_measurements", "read_raster"]

MEASUREMENT_COLUMNS = ("x", "y", "value")


def read_measurements(path: str) -> np.ndarray:
    """Measurements x, y, value (m, m, cost) as an (n, 3) float array, n >= 3.

    ``.npy``: an array of shape (n, 3); ``.npz``: three equal 1-D arrays ``x``, ``y``, ``value``; any
    other name: CSV, comma-separated x, y, value, an optional header line, blank lines and ``#`` comments
    (to the end of a line) ignored. Raises :class:`MapSourceError` (key ``costmap.file``) whose message
    names the file, the line or row and field, and the problem.
    """
    suffix = Path(path).suffix.lower()
    if suffix == ".npy":
        data = _read_npy_measurements(path)
    elif suffix == ".npz":
        data = _read_npz_measurements(path)
    else:
        data = _read_csv_measurements(path)
    if len(data) < 3:
        raise MapSourceError("costmap.file", f"{path}: needs at least 3 measurements, found {len(data)}")
    return data


def _file_error(path: str, where: str, problem: str) -> MapSourceError:
    return MapSourceError("costmap.file", f"{path}: {where}{': ' if where else ''}{problem}")


def _check_finite(path: str, data: np.ndarray, row_label: str = "row {} (0-based)") -> np.ndarray:
    bad = ~np.isfinite(data)
    if bad.any():
        r, c = (int(i) for i in np.argwhere(bad)[0])
        raise _file_error(
            path, f"{row_label.format(r)}, field {MEASUREMENT_COLUMNS[c]}", f"NaN or infinite value ({data[r, c]})"
        )
    return data


def _read_npy_measurements(path: str) -> np.ndarray:
    try:
        arr = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise _file_error(path, "", f"not a readable .npy array: {exc}") from None
    if not isinstance(arr, np.ndarray) or arr.ndim != 2 or arr.shape[1] != 3 or not np.issubdtype(arr.dtype, np.number):
        raise _file_error(
            path,
            "",
            f"expected a numeric array of shape (n, 3) with columns x, y, value, got "
            f"shape {getattr(arr, 'shape', '?')} dtype {getattr(arr, 'dtype', '?')}",
        )
    return _check_finite(path, arr.astype(float))


def _read_npz_measurements(path: str) -> np.ndarray:
    try:
        with np.load(path, allow_pickle=False) as z:
            names = list(z.keys())
            missing = [c for c in MEASUREMENT_COLUMNS if c not in names]
            if missing:
                raise _file_error(
                    path,
                    f"array {missing[0]}",
                    f"missing (expected arrays x, y, value; found {', '.join(names) or 'none'})",
                )
            cols = [z[c] for c in MEASUREMENT_COLUMNS]
    except MapSourceError:
        raise
    except (OSError, ValueError, EOFError) as exc:
        raise _file_error(path, "", f"not a readable .npz archive: {exc}") from None
    for name, col in zip(MEASUREMENT_COLUMNS, cols, strict=True):
        if col.ndim != 1 or not np.issubdtype(col.dtype, np.number):
            raise _file_error(
                path, f"array {name}", f"expected a numeric 1-D array, got shape {col.shape} dtype {col.dtype}"
            )
        if len(col) != len(cols[0]):
            raise _file_error(path, f"array {name}", f"has {len(col)} entries, x has {len(cols[0])}")
    return _check_finite(path, np.column_stack(cols).astype(float))


def _read_csv_measurements(path: str) -> np.ndarray:
    """Fast path: numpy's C parser; on anything it cannot take, the line-by-line reader decides (and
    names the offending line)."""
    try:
        with open(path, encoding="utf-8-sig", newline="") as fh:
            skip = 0
            for line in fh:  # the first line that holds data: a header if it is not numeric
                skip += 1
                text = line.split("#", 1)[0].strip()
                if text:
                    try:
                        [float(c) for c in text.split(",")]
                    except ValueError:
                        break  # a header: skip through it
                    skip -= 1
                    break
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "input contained no data": the slow path reports it
            data = np.loadtxt(
                path, delimiter=",", comments="#", skiprows=skip, ndmin=2, dtype=float, encoding="utf-8-sig"
            )
    except (OSError, UnicodeDecodeError, ValueError):
        return _read_csv_lines(path)
    if data.shape[1] != 3 or not np.all(np.isfinite(data)):
        return _read_csv_lines(path)
    return data


def _read_csv_lines(path: str) -> np.ndarray:
    """The reference CSV reader: line by line, with the error messages."""
    rows = []
    header_allowed = True
    try:
        with open(path, encoding="utf-8-sig", newline="") as fh:
            for lineno, line in enumerate(fh, start=1):
                text = line.split("#", 1)[0]
                row = next(csv.reader([text]), [])
                if not row or all(not c.strip() for c in row):
                    continue
                if len(row) != 3:
                    raise _file_error(path, f"line {lineno}", f"expected 3 columns x, y, value, found {len(row)}")
                vals = []
                for name, cell in zip(MEASUREMENT_COLUMNS, row, strict=True):
                    try:
                        vals.append(float(cell))
                    except ValueError:
                        if header_allowed:
                            vals = None
                            break
                        raise _file_error(
                            path, f"line {lineno}, field {name}", f"non-numeric value {cell.strip()!r}"
                        ) from None
                    if not math.isfinite(vals[-1]):
                        raise _file_error(
                            path, f"line {lineno}, field {name}", f"NaN or infinite value ({cell.strip()})"
                        )
                header_allowed = False
                if vals is not None:
                    rows.append(vals)
    except (OSError, UnicodeDecodeError) as exc:
        raise MapSourceError("costmap.file", f"{path}: cannot read: {exc}") from None
    return np.array(rows, dtype=float).reshape(-1, 3)


def read_raster(spec: CostMapSpec, workspace):
    try:
        with open(spec.file, "rb") as fh:
            magic = fh.read(6)
    except OSError as exc:
        raise MapSourceError("costmap.file", f"{spec.file}: cannot read: {exc.strerror}") from None
    if magic != b"\x93NUMPY":
        raise MapSourceError(
            "costmap.file",
            f"{spec.file}: not a readable .npy array: no NumPy header (a text file?); save the raster with numpy.save",
        )
    try:
        raster = np.load(spec.file, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise MapSourceError("costmap.file", f"{spec.file}: not a readable .npy array: {exc}") from None
    if raster.ndim != 2 or min(raster.shape) < 2 or not np.issubdtype(raster.dtype, np.number):
        raise MapSourceError(
            "costmap.file",
            f"{spec.file}: expected a numeric 2-D array grid[iy, ix] with "
            f"at least 2 x 2 nodes, got shape {raster.shape} dtype {raster.dtype}",
        )
    raster = raster.astype(float)
    if not np.all(np.isfinite(raster)):
        raise MapSourceError("costmap.file", f"{spec.file}: contains NaN or infinite values")
    extent = tuple(spec.extent) if spec.extent is not None else tuple(workspace)
    return raster, extent
