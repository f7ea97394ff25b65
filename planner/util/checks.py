"""The checks of the Python API's arguments: each names the argument (``"plan: seed"``) and says what was
expected and what came, in one line, before any work. A wrong type is an :class:`ArgumentTypeError` (a
TypeError, and a ValueError too, so that a caller catching the API's ValueErrors catches it, as numpy's
AxisError is both a ValueError and an IndexError); a value of the right type out of its range is a
ValueError. The command line checks its flags itself (its messages name the flag); these serve the callers
of ``import costaware``.
"""

from __future__ import annotations

import math
import numbers
import os
from collections.abc import Callable, Mapping
from typing import Any

__all__ = [
    "ArgumentTypeError",
    "check_bool",
    "check_callable",
    "check_choice",
    "check_int",
    "check_mapping",
    "check_number",
    "check_path",
    "check_type",
]


class ArgumentTypeError(TypeError, ValueError):
    """An argument of the wrong type; ``str(err)`` is one line naming it."""


def _got(value: Any) -> str:
    text = repr(value)
    text = text if len(text) <= 60 else text[:57] + "..."
    return f"{text} ({type(value).__name__})"


def check_int(value: Any, name: str, low: int | None = None, none: bool = False) -> int | None:
    """``value`` as an int: an integer (numpy's too, not a bool nor a float such as 1.5) >= ``low``;
    None passes if ``none``."""
    if value is None and none:
        return None
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ArgumentTypeError(
            f"{name}: expected an integer{f' >= {low}' if low is not None else ''}, got {_got(value)}"
        )
    if low is not None and value < low:
        raise ValueError(f"{name}: expected an integer >= {low}, got {int(value)}")
    return int(value)


def check_number(
    value: Any,
    name: str,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
    none: bool = False,
    unit: str = "",
) -> float | None:
    """``value`` as a float: a finite real number (not a bool nor a string) in the range given (``low_open``,
    ``high_open``: that bound excluded); None passes if ``none``. ``unit`` ("s", "Hz") goes into the message."""
    if value is None and none:
        return None
    bounds = []
    if low is not None:
        bounds.append(f"{'>' if low_open else '>='} {low:g}")
    if high is not None:
        bounds.append(f"{'<' if high_open else '<='} {high:g}")
    what = f"a finite number{' ' + ' and '.join(bounds) if bounds else ''}{' ' + unit if unit else ''}"
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ArgumentTypeError(f"{name}: expected {what}, got {_got(value)}")
    x = float(value)
    below = low is not None and (x <= low if low_open else x < low)
    above = high is not None and (x >= high if high_open else x > high)
    if not math.isfinite(x) or below or above:
        raise ValueError(f"{name}: expected {what}, got {x!r}")
    return x


def check_bool(value: Any, name: str) -> bool:
    """``value`` if it is True or False (numpy's bool too)."""
    if not isinstance(value, bool) and type(value).__name__ != "bool_":
        raise ArgumentTypeError(f"{name}: expected True or False, got {_got(value)}")
    return bool(value)


def check_choice(value: Any, name: str, choices: tuple[str, ...], none: bool = False) -> str | None:
    """``value`` if it is one of the strings ``choices``; None passes if ``none``."""
    if value is None and none:
        return None
    expected = " or ".join(repr(c) for c in choices)
    if not isinstance(value, str):
        raise ArgumentTypeError(f"{name}: expected {expected}, got {_got(value)}")
    if value not in choices:
        raise ValueError(f"{name}: expected {expected}, got {value!r}")
    return value


def check_type(value: Any, name: str, types: type | tuple[type, ...], what: str, none: bool = False) -> Any:
    """``value`` if it is an instance of ``types`` (``what`` describes them in the message); None passes if
    ``none``."""
    if value is None and none:
        return None
    if not isinstance(value, types):
        raise ArgumentTypeError(f"{name}: expected {what}, got {_got(value)}")
    return value


def check_mapping(value: Any, name: str, none: bool = True) -> dict[str, Any]:
    """``value`` as a dict with string keys (e.g. ``{"n_samples": 50}``); None gives ``{}`` if ``none``."""
    if value is None and none:
        return {}
    if not isinstance(value, Mapping):
        raise ArgumentTypeError(
            f"{name}: expected a mapping of names to values, e.g. {{'key': 1.0}}, got {_got(value)}"
        )
    bad = next((k for k in value if not isinstance(k, str)), None)
    if bad is not None:
        raise ArgumentTypeError(f"{name}: expected string keys, got the key {_got(bad)}")
    return dict(value)


def check_path(value: Any, name: str, none: bool = False) -> str | os.PathLike | None:
    """``value`` if it is a path (a str or an os.PathLike); None passes if ``none``. What the path holds is
    checked by :func:`planner.util.files.check_input` / :func:`~planner.util.files.check_output`."""
    if value is None and none:
        return None
    if not isinstance(value, str | os.PathLike):
        raise ArgumentTypeError(f"{name}: expected a path (str or os.PathLike), got {_got(value)}")
    return value


def check_callable(value: Any, name: str, none: bool = True) -> Callable | None:
    """``value`` if it can be called; None passes if ``none``."""
    if value is None and none:
        return None
    if not callable(value):
        raise ArgumentTypeError(f"{name}: expected a function, got {_got(value)}")
    return value
