"""What every command group shares to read its arguments: the parser class (an error is one line), the
argument types, KEY=VALUE and comma-separated lists, and the scenario argument."""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable
from typing import Any

from sim.app.cli.errors import UsageError

__all__ = [
    "Parser",
    "assignments",
    "comma_list",
    "int_at_least",
    "jsonable",
    "load_scenario",
    "nonblank",
    "nonneg_int",
    "pos_int",
    "seconds",
]


class Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2, no usage dump
        command = self.prog.partition(" ")[2]  # "plan" for "costaware plan"; "" for the top level
        raise UsageError(f"{command}: {message}" if command else message)


def int_at_least(low: int) -> Callable[[str], int]:
    """An argparse type: an integer >= ``low``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {value}")
        return value

    return parse


nonneg_int, pos_int = int_at_least(0), int_at_least(1)


def seconds(text: str) -> float:
    """An argparse type: a positive finite number of seconds."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"expected a positive finite number of seconds, got {text!r}")
    return value


def nonblank(text: str) -> str:
    """An argparse type: a name that is not blank."""
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a name, got an empty string")
    return text


def assignments(items: list[str] | None, flag: str) -> dict[str, Any]:
    """KEY=VALUE pairs; values parsed as JSON where possible (numbers, true/false), else strings."""
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise UsageError(f"{flag}: expected KEY=VALUE, got {item!r}")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def comma_list(text: str | None, flag: str, cast=str) -> list | None:
    """A comma-separated list, each item passed through ``cast``; None if the flag was not given."""
    if text is None:
        return None
    parts = [x.strip() for x in text.split(",")]
    if any(not x for x in parts):
        raise UsageError(f"{flag}: expected a comma-separated list without empty items, got {text!r}")
    try:
        return [cast(x) for x in parts]
    except (ValueError, argparse.ArgumentTypeError) as exc:
        raise UsageError(f"{flag}: {exc}") from None


def jsonable(args: argparse.Namespace) -> dict[str, Any]:
    """The parsed arguments that JSON can hold (for a recording's record of how it was made)."""
    plain = str | int | float | bool | list | None
    return {k: v for k, v in vars(args).items() if k != "func" and isinstance(v, plain)}


def load_scenario(name: str):
    """The scenario a built-in name or TOML path gives, checked whole: the loader checks every key but the
    ``[planner] name``, which the planner registry checks (:func:`planner.api.planner_of`)."""
    from planner.api import planner_of, resolve_scenario

    scenario = resolve_scenario(name)
    planner_of(scenario)
    return scenario
