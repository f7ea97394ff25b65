"""Reading user inputs: text files and numbers, each problem one phrase the caller puts in its one-line error.

**Text** (:func:`read_text`): scenario TOML files, measurement CSVs and plan JSON files are read through one
helper. UTF-8 with or without a byte-order mark, and UTF-16 or UTF-32 with one (what editors on Windows
write as "Unicode"), are decoded; CRLF and CR line ends become LF. Anything else is refused with the first
byte that is not UTF-8 and where it is (line, column), e.g. a Latin-1 ``é`` (0xE9), and a file holding NUL
bytes is refused as binary.

**Numbers** (:func:`array_problem`, :func:`number_problem`): every number a user gives, in a scenario, a data
file (measurements, rasters, terrain) or a plan file, must be real (an integer or floating dtype; complex
values are refused rather than losing their imaginary part), finite, and at most :data:`MAX_MAGNITUDE` =
1e100 in absolute value. Why 1e100: the computations square the inputs and multiply them in threes (a GP
fit's variance is value^2, its bounds reach 1e2 var and its likelihood y^2 / (1e-8 var); squared distances
of coordinates; costs times weights times durations), and 1e100^3 = 1e300 is still below the float64
maximum 1.8e308, while values of 1e155 overflowed the fit. No physical cost, coordinate in metres or weight
comes near it.
"""

from __future__ import annotations

import codecs
import math
import os
from pathlib import Path

import numpy as np

__all__ = ["MAX_MAGNITUDE", "TextFileError", "array_problem", "number_problem", "read_text"]

MAX_MAGNITUDE = 1e100  # the largest |x| of any input number (module docstring)

_BOMS = (  # longest first: the UTF-32 LE mark begins with the UTF-16 LE one
    (codecs.BOM_UTF32_LE, "utf-32"),
    (codecs.BOM_UTF32_BE, "utf-32"),
    (codecs.BOM_UTF8, "utf-8-sig"),
    (codecs.BOM_UTF16_LE, "utf-16"),
    (codecs.BOM_UTF16_BE, "utf-16"),
)


class TextFileError(ValueError):
    """A text input that cannot be read: ``str(err)`` is the problem, one phrase (the caller adds the file)."""


def read_text(path: str | os.PathLike[str]) -> str:
    """The text of ``path`` with LF line ends: UTF-8 (a BOM allowed), or UTF-16 / UTF-32 with a BOM.

    Raises :class:`TextFileError` for a file that is not text in one of those encodings (the message names
    the first offending byte and its line and column) and :class:`OSError` when the file cannot be read.
    """
    data = Path(path).read_bytes()
    encoding = next((enc for bom, enc in _BOMS if data.startswith(bom)), "utf-8")
    try:
        text = data.decode(encoding)
    except UnicodeDecodeError as exc:
        if encoding != "utf-8":
            raise TextFileError(f"not {encoding.upper()} text despite its byte-order mark ({exc.reason})") from None
        line = data.count(b"\n", 0, exc.start) + 1
        column = exc.start - (data.rfind(b"\n", 0, exc.start) + 1) + 1
        raise TextFileError(
            f"not UTF-8 text (byte 0x{data[exc.start]:02X} at line {line}, column {column}; "
            "a Latin-1 or Windows-1252 file? save it as UTF-8)"
        ) from None
    if "\x00" in text:
        raise TextFileError("not a text file (it holds NUL bytes)")
    return text.replace("\r\n", "\n").replace("\r", "\n")


def number_problem(value: float) -> str | None:
    """Why the input number ``value`` cannot be used (one phrase), or None: finite, |value| <= MAX_MAGNITUDE."""
    if not math.isfinite(value):
        return f"expected a finite number, got {value}"
    if abs(value) > MAX_MAGNITUDE:
        return f"{value:g} is beyond the input range +-{MAX_MAGNITUDE:g}"
    return None


def array_problem(values: np.ndarray) -> tuple[tuple[int, ...], str] | None:
    """Why the input array ``values`` cannot be used, as (index of the first bad entry, phrase), or None.

    The dtype must be real numbers (integers or floats; index ``()`` otherwise) and every entry finite
    and at most :data:`MAX_MAGNITUDE` in absolute value. The caller names the file and turns the index into
    its own words (a row and field, a grid node)."""
    values = np.asarray(values)
    if values.dtype.kind == "c":
        return (), f"complex numbers (dtype {values.dtype}): expected real values (the imaginary part would be lost)"
    if values.dtype.kind not in "iuf":
        return (), f"expected numbers, got dtype {values.dtype}"
    if values.dtype.kind != "f":  # integers: finite, and below 2^64 < MAX_MAGNITUDE
        return None
    bad = ~np.isfinite(values)
    if bad.any():
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        return index, f"NaN or infinite value ({values[index]})"
    if float(np.finfo(values.dtype).max) <= MAX_MAGNITUDE:  # float16 and float32: every finite value is in range
        return None
    big = np.abs(values) > MAX_MAGNITUDE
    if big.any():
        index = tuple(int(i) for i in np.argwhere(big)[0])
        return index, f"{float(values[index]):g} is beyond the input range +-{MAX_MAGNITUDE:g}"
    return None
