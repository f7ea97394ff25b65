"""Python objects as JSON can hold them: numpy arrays and scalars as lists and numbers, tuples as lists, keys
as strings, and NaN or infinite floats as None (``json.dumps`` would write ``NaN``, which is not JSON)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["to_jsonable"]


def to_jsonable(value: Any) -> Any:
    """``value`` with every dict, list, tuple, numpy array and numpy scalar converted, recursively."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, np.generic):
        return to_jsonable(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
