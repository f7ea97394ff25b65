"""What every command group shares to read its arguments: the parser class (an error is one line), the
argument types, KEY=VALUE and comma-separated lists, and the scenario argument."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Sequence
from typing import Any

from sim.app.cli.errors import UsageError

__all__ = [
    "Parser",
    "add_quiet",
    "assignments",
    "comma_list",
    "int_at_least",
    "jsonable",
    "load_scenario",
    "nonblank",
    "nonneg_int",
    "planner_list",
    "pos_int",
    "seconds",
]


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (a UsageError, exit code 2) and rules between flags, checked after
    parsing: :meth:`exclusive` (flags that contradict each other, or one that the other makes pointless) and
    :meth:`needs` (a flag that only means something with another). A flag in a rule has the default None
    (or False for a switch), so that "given" is "not None"; the command supplies its default itself."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._rules: list[tuple[str, argparse.Action, argparse.Action, str]] = []

    def error(self, message: str) -> None:  # one line, exit 2, no usage dump
        command = self.prog.partition(" ")[2]  # "plan" for "costaware plan"; "" for the top level
        raise UsageError(f"{command}: {message}" if command else message)

    def _action(self, flag: str) -> argparse.Action:
        for action in self._actions:
            if flag in action.option_strings or (not action.option_strings and action.dest == flag):
                if action.default not in (None, False):
                    raise ValueError(
                        f"{self.prog} {flag}: a flag in a rule needs the default None, not {action.default!r}"
                    )
                return action
        raise ValueError(f"{self.prog}: no flag {flag!r} to state a rule on")

    def exclusive(self, flag: str, *others: str, why: str = "") -> None:
        """Refuse ``flag`` given together with any of ``others`` (``why``: the reason, said in the message)."""
        for other in others:
            self._rules.append(("exclusive", self._action(flag), self._action(other), why))

    def needs(self, flag: str, other: str, why: str = "") -> None:
        """Refuse ``flag`` given without ``other``."""
        self._rules.append(("needs", self._action(flag), self._action(other), why))

    def parse_known_args(self, args=None, namespace=None):  # type: ignore[override]
        namespace, extras = super().parse_known_args(args, namespace)
        for kind, a, b, why in self._rules:
            given_a = getattr(namespace, a.dest, None) not in (None, False)
            given_b = getattr(namespace, b.dest, None) not in (None, False)
            if kind == "exclusive" and given_a and given_b:
                self.error(f"{_label(a)} and {_label(b)} are exclusive{': ' + why if why else ''}")
            if kind == "needs" and given_a and not given_b:
                self.error(f"{_label(a)} needs {_label(b)}{': ' + why if why else ''}")
        return namespace, extras


def _label(action: argparse.Action) -> str:
    """How a message names a flag: its long option, or a positional's name in capitals."""
    longs = [o for o in action.option_strings if o.startswith("--")]
    return (longs or action.option_strings or [str(action.metavar or action.dest).upper()])[0]


def add_quiet(a: argparse.ArgumentParser) -> None:
    """The ``--quiet`` flag of a command that shows progress bars on stderr (:mod:`sim.app.progress`): none
    are shown with it, nor with ``--json``, nor when stderr is not a terminal."""
    a.add_argument(
        "--quiet", action="store_true", help="no progress bars on stderr (none either with --json or off a terminal)"
    )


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


def planner_list(text: str | None, flag: str, default: Sequence[str]) -> list[str]:
    """The planners a comma-separated flag names, each one known and installed
    (:func:`planner.planners.planner_problem`), else a UsageError naming the flag; without the flag the
    ``default`` ones that can run here, with one line on stderr naming any left out and why."""
    from planner.planners import planner_problem

    names = comma_list(text, flag)
    for name in names or []:
        problem = planner_problem(name)
        if problem:
            raise UsageError(f"{flag}: {problem}")
    if names is not None:
        return names
    problems = {name: planner_problem(name) for name in default}
    left_out = [name for name, problem in problems.items() if problem]
    if left_out:
        print(f"costaware: note: leaving out {', '.join(left_out)}: {problems[left_out[0]]}", file=sys.stderr)
    return [name for name in default if name not in left_out]


def jsonable(args: argparse.Namespace) -> dict[str, Any]:
    """The parsed arguments that JSON can hold (for a recording's record of how it was made)."""
    plain = str | int | float | bool | list | None
    return {k: v for k, v in vars(args).items() if k != "func" and isinstance(v, plain)}


def load_scenario(name: str):
    """The scenario a built-in name or TOML path gives, checked whole: the loader checks every key but the
    ``[planner] name``, which the planner registry checks (:func:`planner.api.planner_of`), and the robot
    model, which the simulator checks against the scenario (:func:`sim.execution.robot.scenario_robot`)."""
    from planner.api import planner_of, resolve_scenario
    from sim.execution.robot import scenario_robot

    scenario = resolve_scenario(name)
    planner_of(scenario)
    scenario_robot(scenario)
    return scenario
