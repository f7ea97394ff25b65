"""Plan files: the JSON a planner run writes and the simulator executes.

A plan file holds the scenario name and digest (hashes of its parts, see :func:`scenario_digest`), planner
and parameters, seed, ``ts`` (s), ``v`` (m/s), ``start`` (x m, y m, theta rad), the workspace, the control
list ``u`` (rad/s, one per t_s), the states, J, the mean cost J / T, length (m), duration (s), success and
run statistics. :func:`load_plan` checks the file's size against the limits before reading it (``plan_bytes``,
then its controls' cost nodes against ``rollout_nodes``: :mod:`planner.util.sizes`, raised by the scenario's
``[limits]`` table), reads it as text (:func:`planner.util.inputs.read_text`: UTF-8, a BOM allowed, or UTF-16
with one) and validates its structure and numbers (real, finite, within +-1e100; the start heading within a
full turn, as a scenario's); :func:`check_plan_matches` checks that a
plan belongs to a scenario (same name, same obstacles, cost map and task when the file records them, same
start, workspace, t_s and v), that its controls respect the scenario's bound and still produce the file's
states. Problems raise :class:`PlanFileError`, whose message is one line naming the file, the field and the
problem.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from planner.maps.cache import cache_key
from planner.model.scenario import MAX_ANGLE_RAD, file_problem
from planner.model.sizes import plan_estimates
from planner.util import sizes as size_limits
from planner.util.inputs import TextFileError, array_problem, number_problem, read_text
from planner.util.jsonable import to_jsonable

__all__ = ["FORMAT", "Plan", "PlanFileError", "check_plan_matches", "load_plan", "plan_to_json", "scenario_digest"]

FORMAT = "costaware-plan/1"


class PlanFileError(ValueError):
    """A bad plan file: ``str(err)`` is ``"<file>: <key>: <problem>"``, one line."""

    def __init__(self, source: str, key: str, problem: str) -> None:
        super().__init__(f"{source}: {key}: {problem}")
        self.source, self.key, self.problem = source, key, problem

    @classmethod
    def from_size_error(cls, exc: size_limits.SizeLimitError) -> PlanFileError:
        """The plan-file error of a size limit's one-line message (which already names the file and key)."""
        prefix = f"{exc.source}: {exc.key}: "
        text = str(exc)
        return cls(exc.source, exc.key, text[len(prefix) :] if text.startswith(prefix) else text)

    def __reduce__(self):
        return type(self), (self.source, self.key, self.problem)


@dataclass
class Plan:
    """A plan as stored in a plan file."""

    scenario: str
    planner: str
    seed: int | None
    ts: float
    v: float
    start: tuple[float, float, float]
    workspace: tuple[float, float, float, float]
    u: np.ndarray
    cost: float
    mean_cost: float
    length: float
    duration: float
    success: bool
    params: dict[str, Any] = field(default_factory=dict)
    stats: dict[str, Any] = field(default_factory=dict)
    states: np.ndarray | None = None
    source: str = "<memory>"
    scenario_digest: dict[str, str] = field(default_factory=dict)


_DIGEST_PARTS = {"obstacles": ("workspace", "obstacles", "zone"), "task": ("start", "goal", "objective", "robot")}
_PART_NAMES = {"obstacles": "workspace or obstacles", "task": "start, goal, objective or robot", "costmap": "cost map"}


def scenario_digest(scenario) -> dict[str, str]:
    """Short hashes of the parts of a scenario a plan depends on: ``obstacles`` (workspace, obstacles, zone),
    ``task`` (start, goal, objective, robot) and ``costmap`` (the map's cache key: its spec, the workspace and
    the data files' bytes). Two scenarios with equal digests give a plan the same J and feasibility."""

    raw = scenario.raw
    out = {
        part: hashlib.sha256(json.dumps([raw.get(k) for k in keys], sort_keys=True, default=str).encode()).hexdigest()[
            :16
        ]
        for part, keys in _DIGEST_PARTS.items()
    }
    out["costmap"] = cache_key(scenario.costmap_spec, tuple(scenario.workspace.extent))[:16]
    return out


def plan_to_json(scenario, result, seed: int | None, protocol: dict[str, Any] | None = None) -> dict[str, Any]:
    """The plan-file dictionary for a planner result on a scenario."""
    stats = dict(result.stats)
    if protocol:
        stats["protocol"] = protocol
    return to_jsonable(
        {
            "format": FORMAT,
            "scenario": scenario.name,
            "scenario_digest": scenario_digest(scenario),
            "planner": result.planner,
            "params": result.params,
            "seed": seed,
            "ts": scenario.car.ts,
            "v": scenario.car.speed,
            "start": list(scenario.start),
            "workspace": list(scenario.workspace.extent),
            "u": result.controls,
            "states": result.states,
            "J": result.cost,
            "mean_cost": result.mean_cost,
            "length": result.length,
            "duration": result.duration,
            "success": result.success,
            "stats": stats,
        }
    )


def _number(src: str, data: dict, key: str) -> float:
    value = data.get(key)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise PlanFileError(src, key, f"expected a finite number, got {value!r}")
    try:
        problem = number_problem(float(value))
    except OverflowError:  # an integer beyond any float
        problem = "an integer beyond the input range"
    if problem:
        raise PlanFileError(src, key, problem)
    return float(value)


def _vector(src: str, data: dict, key: str, length: int | None) -> np.ndarray:
    value = data.get(key)
    ok = isinstance(value, list) and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    if not ok or (length is not None and len(value) != length):
        want = f"a list of {length} numbers" if length else "a list of numbers"
        raise PlanFileError(src, key, f"expected {want}")
    return _checked(src, key, value, (-1,), "expected a list of numbers")


def _checked(src: str, key: str, value: Any, shape: tuple[int, ...], want: str) -> np.ndarray:
    """``value`` as a float array of ``shape`` whose numbers :func:`planner.util.inputs.array_problem` accepts;
    ``want`` says what was expected when it is not an array of that shape."""
    try:
        arr = np.array(value, dtype=float).reshape(shape)
    except OverflowError:
        raise PlanFileError(src, key, "an integer beyond the input range") from None
    except (ValueError, TypeError):
        raise PlanFileError(src, key, want) from None
    problem = array_problem(arr)
    if problem:
        index, phrase = problem
        raise PlanFileError(src, f"{key}{''.join(f'[{i}]' for i in index)}", phrase)
    return arr


def _check_sizes(src: str, estimates, limits: Mapping[str, float] | None) -> None:
    try:
        size_limits.check(estimates, limits, src)
    except size_limits.SizeLimitError as exc:
        raise PlanFileError.from_size_error(exc) from None


def load_plan(path: str | Path, limits: Mapping[str, float] | None = None) -> Plan:
    """Read and validate a plan file (module docstring); ``limits`` are the scenario's ``[limits]`` table (over
    :data:`planner.util.sizes.DEFAULT_LIMITS`). Raises :class:`PlanFileError`."""

    src = str(path)
    problem = file_problem(path)
    if problem:
        raise PlanFileError(src, "file", problem)
    size = Path(path).stat().st_size
    what = f"a plan file of {size:,} bytes, parsed in memory"
    _check_sizes(src, [size_limits.SizeEstimate("plan_bytes", "file", what, size, 20.0 * size)], limits)
    try:
        data = json.loads(read_text(path))
    except TextFileError as exc:
        raise PlanFileError(src, "file", str(exc)) from None
    except OSError as exc:
        raise PlanFileError(src, "file", f"cannot read: {exc.strerror or exc}") from None
    except json.JSONDecodeError as exc:
        raise PlanFileError(src, "json", f"malformed JSON: {exc.msg} at line {exc.lineno}") from None
    except ValueError as exc:  # e.g. an integer of more digits than Python converts
        raise PlanFileError(src, "json", f"malformed JSON: {exc}") from None
    if not isinstance(data, dict):
        raise PlanFileError(src, "json", "expected a JSON object")
    if data.get("format") != FORMAT:
        raise PlanFileError(src, "format", f"expected {FORMAT!r}, got {data.get('format')!r}")
    for key in ("scenario", "planner"):
        if not isinstance(data.get(key), str):
            raise PlanFileError(src, key, "expected a string")
    ts, v = _number(src, data, "ts"), _number(src, data, "v")
    if ts <= 0 or v <= 0:
        raise PlanFileError(src, "ts" if ts <= 0 else "v", "must be > 0")
    if isinstance(data.get("u"), list):
        _check_sizes(src, plan_estimates(len(data["u"]), v, ts), limits)
    u = _vector(src, data, "u", None)
    if u.size == 0:
        raise PlanFileError(src, "u", "the plan has no controls")
    states = data.get("states")
    states_arr = None
    if states is not None:
        states_arr = _checked(src, "states", states, (len(u) + 1, 3), f"expected {len(u) + 1} states of (x, y, theta)")
    seed = data.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
        raise PlanFileError(src, "seed", "expected an integer or null")
    digest = data.get("scenario_digest") or {}
    if not isinstance(digest, dict) or not all(isinstance(v, str) for v in digest.values()):
        raise PlanFileError(src, "scenario_digest", "expected an object of strings")
    start = _vector(src, data, "start", 3)
    if abs(start[2]) > MAX_ANGLE_RAD:
        raise PlanFileError(src, "start[2]", f"theta = {start[2]:g} rad is more than a full turn (a scenario's is not)")
    return Plan(
        scenario=data["scenario"],
        planner=data["planner"],
        seed=seed,
        ts=ts,
        v=v,
        start=tuple(start),
        workspace=tuple(_vector(src, data, "workspace", 4)),
        u=u,
        cost=_number(src, data, "J"),
        mean_cost=_number(src, data, "mean_cost"),
        length=_number(src, data, "length"),
        duration=_number(src, data, "duration"),
        success=bool(data.get("success")),
        params=data.get("params") or {},
        stats=data.get("stats") or {},
        states=states_arr,
        source=src,
        scenario_digest=digest,
    )


def _fmt(values) -> str:
    return "(" + ", ".join(f"{float(v):g}" for v in values) + ")"


def check_plan_matches(plan: Plan, scenario, tol: float = 1e-9) -> None:
    """Raise PlanFileError unless the plan belongs to the scenario, its controls are in bounds and (when the
    file has states) they still produce the file's states."""
    src = plan.source
    if plan.scenario != scenario.name:
        raise PlanFileError(
            src,
            "scenario",
            f"the plan was made for scenario {plan.scenario!r}, not "
            f"{scenario.name!r}; plan again on it (costaware plan {scenario.name} --out FILE)",
        )
    if plan.scenario_digest:
        mine = scenario_digest(scenario)
        differ = [
            _PART_NAMES[part]
            for part in mine
            if part in plan.scenario_digest and plan.scenario_digest[part] != mine[part]
        ]
        if differ:
            raise PlanFileError(
                src,
                "scenario_digest",
                f"the plan was made for another version of scenario "
                f"{scenario.name!r}: its {' and its '.join(differ)} changed since; plan again",
            )
    if not np.allclose(plan.start, scenario.start, atol=1e-9, rtol=0):
        raise PlanFileError(
            src,
            "start",
            f"{_fmt(plan.start)} differs from the scenario's start {_fmt(scenario.start)} ({scenario.name})",
        )
    if not np.allclose(plan.workspace, scenario.workspace.extent, atol=1e-9, rtol=0):
        raise PlanFileError(
            src,
            "workspace",
            f"{_fmt(plan.workspace)} differs from the scenario's workspace "
            f"{_fmt(scenario.workspace.extent)} ({scenario.name})",
        )
    if abs(plan.ts - scenario.car.ts) > tol:
        raise PlanFileError(src, "ts", f"{plan.ts} s differs from the scenario's t_s = {scenario.car.ts} s")
    if abs(plan.v - scenario.car.speed) > tol:
        raise PlanFileError(src, "v", f"{plan.v} m/s differs from the scenario's speed {scenario.car.speed} m/s")
    worst = float(np.max(np.abs(plan.u)))
    if worst > scenario.car.max_turn_rate + tol:
        k = int(np.argmax(np.abs(plan.u)))
        raise PlanFileError(
            src, f"u[{k}]", f"|u| = {worst:.6g} rad/s exceeds the bound {scenario.car.max_turn_rate:.6g} rad/s"
        )
    if plan.states is not None:
        rolled = scenario.car.rollout(np.array(scenario.start), plan.u)[0]
        err = np.abs(rolled[:, :2] - plan.states[:, :2]).max(axis=1)
        if err.max() > 1e-6:
            k = int(np.argmax(err > 1e-6)) - 1
            raise PlanFileError(
                src,
                "u",
                f"the controls do not produce the file's states (they part at period "
                f"{max(k, 0)}): the controls were edited after planning; plan again",
            )
