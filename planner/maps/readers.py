"""Readers of cost-map data files: scattered ``x, y, value`` measurements (CSV, ``.npy`` (n, 3), ``.npz``
of arrays ``x``, ``y``, ``value``) and ``.npy`` rasters. Every problem is a :class:`MapSourceError` naming
the file, the row or array and what is wrong."""

from __future__ import annotations

import csv
import io
import warnings
from pathlib import Path

import numpy as np

from planner.maps.spec import CostMapSpec, MapSourceError
from planner.util.inputs import TextFileError, array_problem, number_problem, read_text

__all__ = ["MEASUREMENT_COLUMNS", "read_measurements", "read_raster"]

MEASUREMENT_COLUMNS = ("x", "y", "value")


def read_measurements(path: str) -> np.ndarray:
    """Measurements x, y, value (m, m, cost) as an (n, 3) float array, n >= 3.

    ``.npy``: an array of shape (n, 3); ``.npz``: three equal 1-D arrays ``x``, ``y``, ``value``; any
    other name: CSV, comma-separated x, y, value, an optional header line, blank lines and ``#`` comments
    (to the end of a line) ignored, read as text by :func:`planner.util.inputs.read_text` (UTF-8 with or
    without a BOM, UTF-16 with one, any line ends). Every value must be real, finite and within
    :data:`planner.util.inputs.MAX_MAGNITUDE`. Raises :class:`MapSourceError` (key ``costmap.file``) whose message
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


def _checked(path: str, data: np.ndarray, row_label: str = "row {} (0-based)", field: str | None = None) -> np.ndarray:
    """``data`` as floats once :func:`planner.util.inputs.array_problem` finds nothing wrong (dtype, NaN, range);
    the error names the row and field (columns x, y, value, or the one ``field`` of a 1-D array)."""
    problem = array_problem(data)
    if problem is not None:
        index, phrase = problem
        if not index:
            where = f"array {field}" if field else ""
        else:
            where = f"{row_label.format(index[0])}, field {field or MEASUREMENT_COLUMNS[index[1]]}"
        raise _file_error(path, where, phrase)
    return data.astype(float)


def _read_npy_measurements(path: str) -> np.ndarray:
    try:
        arr = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise _file_error(path, "", f"not a readable .npy array: {exc}") from None
    if not isinstance(arr, np.ndarray) or arr.ndim != 2 or arr.shape[1] != 3:
        raise _file_error(
            path,
            "",
            f"expected a numeric array of shape (n, 3) with columns x, y, value, got "
            f"shape {getattr(arr, 'shape', '?')} dtype {getattr(arr, 'dtype', '?')}",
        )
    return _checked(path, arr)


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
        if col.ndim != 1:
            raise _file_error(
                path, f"array {name}", f"expected a numeric 1-D array, got shape {col.shape} dtype {col.dtype}"
            )
        if len(col) != len(cols[0]):
            raise _file_error(path, f"array {name}", f"has {len(col)} entries, x has {len(cols[0])}")
    return np.column_stack(
        [_checked(path, col, field=name) for name, col in zip(MEASUREMENT_COLUMNS, cols, strict=True)]
    )


def _read_csv_measurements(path: str) -> np.ndarray:
    """Fast path: numpy's C parser; on anything it cannot take, the line-by-line reader decides (and
    names the offending line)."""
    text = _csv_text(path)
    skip = 0
    for line in io.StringIO(text):  # the first line that holds data: a header if it is not numeric
        skip += 1
        first = line.split("#", 1)[0].strip()
        if first:
            try:
                [float(c) for c in first.split(",")]
            except ValueError:
                break  # a header: skip through it
            skip -= 1
            break
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "input contained no data": the slow path reports it
            data = np.loadtxt(io.StringIO(text), delimiter=",", comments="#", skiprows=skip, ndmin=2, dtype=float)
    except ValueError:
        return _read_csv_lines(path, text)
    if data.shape[1] != 3 or array_problem(data) is not None:
        return _read_csv_lines(path, text)
    return data


def _csv_text(path: str) -> str:
    try:
        return read_text(path)
    except (OSError, TextFileError) as exc:
        raise MapSourceError("costmap.file", f"{path}: cannot read: {getattr(exc, 'strerror', None) or exc}") from None


def _read_csv_lines(path: str, text: str | None = None) -> np.ndarray:
    """The reference CSV reader: line by line of the file's ``text`` (read here if None), with the error messages."""
    if text is None:
        text = _csv_text(path)
    rows = []
    header_allowed = True
    for lineno, line in enumerate(io.StringIO(text), start=1):
        row = next(csv.reader([line.split("#", 1)[0]]), [])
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
                raise _file_error(path, f"line {lineno}, field {name}", f"non-numeric value {cell.strip()!r}") from None
            problem = number_problem(vals[-1])
            if problem is not None:
                phrase = f"NaN or infinite value ({cell.strip()})" if not np.isfinite(vals[-1]) else problem
                raise _file_error(path, f"line {lineno}, field {name}", phrase)
        header_allowed = False
        if vals is not None:
            rows.append(vals)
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
    if raster.ndim != 2 or min(raster.shape) < 2:
        raise MapSourceError(
            "costmap.file",
            f"{spec.file}: expected a numeric 2-D array grid[iy, ix] with "
            f"at least 2 x 2 nodes, got shape {raster.shape} dtype {raster.dtype}",
        )
    problem = array_problem(raster)
    if problem is not None:
        index, phrase = problem
        raise MapSourceError(
            "costmap.file", f"{spec.file}: {f'grid[{index[0]}, {index[1]}]: ' if index else ''}{phrase}"
        )
    raster = raster.astype(float)
    extent = tuple(spec.extent) if spec.extent is not None else tuple(workspace)
    return raster, extent
