"""The planner interface: the protocol, how a planner uses its budget, the registry and parameter checks.

A planner is built from a frozen parameter dataclass whose defaults are the paper's values. It receives a
:class:`~planner.model.scenario.Scenario` (the problem), an explicit ``numpy.random.Generator`` and a
:class:`~planner.methods.budget.Budget`, and returns a :class:`~planner.model.result.PlanResult`. It never
prints, writes files, or reads the clock except through its budget. Same scenario, parameters and
generator state: same result, bit for bit.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

import numpy as np

from planner.methods.budget import Budget
from planner.model.result import PlanResult
from planner.planners.registry import BUDGET_USES, REGISTRY

__all__ = [
    "BUDGET_USES",
    "PARAM_RANGES",
    "REGISTRY",
    "ParamError",
    "Planner",
    "Range",
    "broken_reason",
    "budget_use",
    "build_planner",
    "check_params",
    "planner_problem",
    "register",
]


class Planner(Protocol):
    """What every registered planner provides. ``bit_for_bit`` (default True when absent) is False only for
    peers that search inside an external library under a wall-clock cap (OMPL). ``budget_use`` (see
    :func:`budget_use`) declares how a run uses its budget; ``budget_clock`` is "wall" for a planner timed
    by a library's own clock under a budget (the OMPL peers: a budget's injected clock does not reach
    them), "budget" (the default) for one that reads the time only through its budget. A planner that needs
    an optional library has a class method ``unavailable(quick=False)``: None when it can run here, else the
    one-line reason with the install hint (``quick``: only whether the library is installed, without
    importing it). ``broken`` (default None when absent) is the reason, with its measured crash rate, why a
    planner that stays registered and runnable is left out of default campaigns and not ranked."""

    name: ClassVar[str]
    params: Any

    def plan(self, scenario, rng: np.random.Generator, budget: Budget | None = None) -> PlanResult: ...


def budget_use(planner) -> str:
    """The planner's declared ``budget_use`` (one of :data:`BUDGET_USES`), "schedules" when undeclared."""
    use = getattr(planner, "budget_use", "schedules")
    if use not in BUDGET_USES:
        raise ValueError(
            f"planner {getattr(planner, 'name', planner)!r}: budget_use must be one of "
            f"{', '.join(BUDGET_USES)}, got {use!r}"
        )
    return use


def broken_reason(name: str) -> str | None:
    """Why the registered planner ``name`` is marked broken (its class's ``broken``), or None."""
    entry = REGISTRY.get(name)
    return getattr(entry[0], "broken", None) if entry is not None else None


def register(name: str, params_cls: type) -> Callable[[type], type]:
    """Class decorator: register a planner class under ``name`` with its parameter dataclass (the class
    gets ``name`` and ``params_cls`` attributes). A name another class holds is refused (ValueError): a
    plug-in cannot replace a built-in planner (:mod:`planner.planners.plugins`)."""

    def deco(cls: type) -> type:
        held = REGISTRY.get(name, (cls,))[0]
        # the same class again (a reloaded module) replaces itself
        if (held.__module__, held.__qualname__) != (cls.__module__, cls.__qualname__):
            raise ValueError(f"planner name {name!r} is taken by {held.__module__}.{held.__qualname__}")
        cls.name = name
        cls.params_cls = params_cls
        REGISTRY[name] = (cls, params_cls)
        return cls

    return deco


class ParamError(ValueError):
    """A bad planner name or parameter value: ``str(err)`` is "planner <name>: <param>: <problem>" (or
    "unknown planner ..."); ``param`` is None when the planner name itself is at fault."""

    def __init__(self, planner: str, param: str | None, problem: str) -> None:
        super().__init__(f"planner {planner}: {param}: {problem}" if param else problem)
        self.planner, self.param, self.problem = planner, param, problem

    def __reduce__(self):  # picklable across a process pool
        return type(self), (self.planner, self.param, self.problem)


@dataclass(frozen=True)
class Range:
    """Allowed values of a numeric parameter: ``lo``/``hi`` bounds (None: unbounded), open or closed."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False

    def contains(self, x: float) -> bool:
        if self.lo is not None and (x <= self.lo if self.lo_open else x < self.lo):
            return False
        return not (self.hi is not None and (x >= self.hi if self.hi_open else x > self.hi))

    def __str__(self) -> str:
        if self.hi is None:
            return f"{'>' if self.lo_open else '>='} {self.lo:g}"
        return f"in {'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}{')' if self.hi_open else ']'}"


POSITIVE = Range(0.0, lo_open=True)
NON_NEGATIVE = Range(0.0)
FRACTION = Range(0.0, 1.0)

# The allowed values of planner parameters, by field name (the names mean the same in every planner; the
# planner modules' docstrings say what each does). Every number not listed must be > 0 (counts, durations,
# distances, weights); str fields list their choices; tuple fields are checked element by element and, for
# (lo, hi) pairs, lo <= hi. A parameter class may state its own ``RANGES`` class attribute (same form),
# which takes precedence.
PARAM_RANGES: dict[str, Range | tuple[str, ...]] = {
    "goal_bias": FRACTION,
    "smoothing": FRACTION,
    "accept_floor": FRACTION,
    "rho": Range(0.0, 1.0, lo_open=True),
    "goal_shrink": Range(0.0, 1.0, lo_open=True),
    "w_a": NON_NEGATIVE,
    "w_a_near": NON_NEGATIVE,
    "eps_b": NON_NEGATIVE,
    "collapse_std": NON_NEGATIVE,
    "heuristic_weight": NON_NEGATIVE,
    "record_samples": NON_NEGATIVE,
    "refine_checkpoint_iterations": NON_NEGATIVE,
    "heading_bins": Range(4.0),
    "margin_s": NON_NEGATIVE,
    "reserve_s": NON_NEGATIVE,
    "fine_reserve_s": NON_NEGATIVE,
    "refine_iterations": NON_NEGATIVE,
    "refine_polish_iterations": NON_NEGATIVE,
    "refine_zone_weight": NON_NEGATIVE,
    "refine_goal_weight": NON_NEGATIVE,
    "refine_bound_weight": NON_NEGATIVE,
    "refine_zone_margin": NON_NEGATIVE,
    "refine_goal_margin": NON_NEGATIVE,
    "refine_bound_margin": NON_NEGATIVE,
    "elite_key": ("mean_cost", "cost"),
    "refine_surface": ("grid", "exact"),
}


def _range_of(params_cls: type, name: str) -> Range | tuple[str, ...]:
    own = getattr(params_cls, "RANGES", None) or {}
    return own.get(name, PARAM_RANGES.get(name, POSITIVE))


def _coerce(name: str, value: Any, hint: Any, allowed: Range | tuple[str, ...], where: str) -> Any:
    # where: the planner's name, for the message
    """``value`` checked against the field's type ``hint`` and range, converted (JSON lists -> tuples,
    integral floats -> int); raises :class:`ParamError` saying what was expected."""

    def fail(expected: str) -> ParamError:
        return ParamError(where, name, f"expected {expected}, got {value!r}")

    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        if len(inner) == 1:
            return _coerce(name, value, inner[0], allowed, where)
    if hint is bool:
        if not isinstance(value, bool):
            raise fail("true or false")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise fail("a string")
        if isinstance(allowed, tuple) and value not in allowed:
            raise fail(" or ".join(repr(c) for c in allowed))
        return value
    if hint in (int, float):
        ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
        if hint is int and ok and isinstance(value, float):
            ok = value.is_integer()
            value = int(value) if ok else value
        rng = allowed if isinstance(allowed, Range) else POSITIVE
        what = "an integer" if hint is int else "a finite number"
        if not ok or not rng.contains(value):
            raise fail(f"{what} {'>= 1' if hint is int and rng == POSITIVE else rng}")
        return int(value) if hint is int else float(value)
    if origin is tuple:
        if not isinstance(value, list | tuple) or not value:
            raise fail("a list of numbers, e.g. [1, 2]")
        if len(args) == 2 and args[1] is Ellipsis:
            items = [_coerce(name, v, args[0], allowed, where) for v in value]
        elif len(value) != len(args):
            raise fail(f"a list of {len(args)} numbers")
        else:
            items = [_coerce(name, v, a, allowed, where) for v, a in zip(value, args, strict=True)]
            if len(items) == 2 and items[0] > items[1]:
                raise fail("a pair [lo, hi] with lo <= hi")
        return tuple(items)
    return value  # a type this check does not know: left to the dataclass


def check_params(name: str, params_cls: type, overrides: dict[str, Any]) -> dict[str, Any]:
    """Validate ``overrides`` of planner ``name`` against ``params_cls``'s field types and :data:`PARAM_RANGES`;
    returns them converted (lists to tuples, integral floats to int). Raises :class:`ParamError`."""
    known = {f.name: f for f in dataclasses.fields(params_cls)}
    hints = typing.get_type_hints(params_cls)
    out = {}
    for key, value in overrides.items():
        if key not in known:
            raise ParamError(name, key, f"unknown parameter (known: {', '.join(known)})")
        out[key] = _coerce(key, value, hints.get(key), _range_of(params_cls, key), name)
    return out


def planner_problem(name: str, quick: bool = False) -> str | None:
    """Why the planner ``name`` cannot be built here, one phrase, or None: not a registered name, or a
    registered planner whose optional library is not installed or does not import (its ``unavailable``;
    ``quick``: installed is enough), or a plug-in that cannot be used (:mod:`planner.planners.plugins`,
    loaded here when ``name`` is not registered yet). Every place that takes a planner name asks this."""
    from planner.planners import plugins  # the plug-in loader (it imports the registry, not this module)

    if name not in plugins.BUILTIN:
        problem = plugins.load_plugin(name)  # the entry point of that name, imported on first use
        if problem is not None:
            return problem
        if name not in REGISTRY:
            return f"unknown planner {name!r} (known: {', '.join(plugins.known_names())})"
    unavailable = getattr(REGISTRY[name][0], "unavailable", None)
    return unavailable(quick) if unavailable is not None else None


def build_planner(name: str, **overrides: Any):
    """Build the registered planner ``name`` with its default parameters, overridden by ``overrides``.

    Raises :class:`ParamError` (a ValueError) naming the planner or parameter when either is unknown, the
    planner's library is missing (:func:`planner_problem`), or a value has the wrong type or is out of its
    range (:func:`check_params`). The built-in planners are known once :mod:`planner.planners` is imported;
    a plug-in is loaded by its name here.
    """
    problem = planner_problem(name) if isinstance(name, str) else f"expected a planner name (str), got {name!r}"
    if problem:
        raise ParamError(str(name), None, problem)
    cls, params_cls = REGISTRY[name]
    values = check_params(name, params_cls, overrides)
    try:
        planner = cls(params_cls(**values))
        # refined planners build their refinement's parameters (and its checks) only when planning
        if hasattr(planner, "refine_params"):
            planner.refine_params()
    except (TypeError, ValueError) as exc:  # a check of the class itself (e.g. between two fields)
        param, _, problem = str(exc).partition(": ")
        if not problem or param not in values:
            param, problem = ", ".join(values) or "parameters", str(exc)
        raise ParamError(name, param, problem) from None
    return planner
