"""The planning half of the Python API: load a scenario and plan on it, in the spirit of OMPL's SimpleSetup.

    from planner import load_scenario, plan
    scenario = load_scenario("field.toml")             # a TOML file, or a built-in name such as "paper-2"
    result = plan(scenario, "ce-rrt", runs=3, seed=0)   # or deadline=10.0; planner=None: the default planner
    result.best.controls, result.best.cost              # the best run's plan (rad/s at t_s) and its J

``plan`` is the deadline protocol (:func:`planner.protocol.run_until`) with the choices the command line
makes: the planner, budget and seed come from the arguments, else from the scenario's ``[planner]`` table,
else from the defaults. The simulation half is :mod:`sim` (``simulate``, ``record``).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

from planner.defaults import DEFAULT_PLANNER
from planner.planners.base import make_planner
from planner.protocol import ProtocolResult, run_until
from planner.scenario import Scenario, load_scenario

__all__ = ["DEFAULT_PLANNER", "plan", "resolve_scenario"]


def resolve_scenario(scenario: Scenario | str | os.PathLike) -> Scenario:
    """A Scenario as given, or loaded from a TOML path or a built-in name."""
    return scenario if isinstance(scenario, Scenario) else load_scenario(scenario)


def plan(scenario: Scenario | str | os.PathLike, planner: str | None = None, *, deadline: float | None = None,
         runs: int | None = None, seed: int | None = None, params: Mapping[str, Any] | None = None,
         refine: bool = False) -> ProtocolResult:
    """Plan on ``scenario`` with the deadline protocol and return every run and the best one.

    planner: a registered name (``planner.planners.planner_names()``); default: the scenario's
        ``planner.name``, else :data:`DEFAULT_PLANNER`.
    deadline: wall-clock budget (s) for restarts; runs: a fixed number of runs (bit-for-bit reproducible on
        one machine). Give one, or neither to use the scenario's ``planner.deadline_s`` / ``planner.runs``.
    seed: the trial seed (default: the scenario's ``planner.seed``); params: planner parameter overrides.
    refine: polish every successful run's plan (:mod:`planner.refine`) with the rest of the deadline.

    The result's ``best`` is the best successful run's :class:`~planner.planners.base.PlanResult` (None if no
    run succeeded); ``runs`` records every run. Raises ValueError for an unknown planner or parameter, or a
    budget that is not positive and finite.
    """
    sc = resolve_scenario(scenario)
    if deadline is not None and runs is not None:
        raise ValueError("plan: give deadline or runs, not both")
    if deadline is None and runs is None:
        runs = sc.planner.get("runs")
        deadline = None if runs is not None else sc.planner.get("deadline_s")
    if deadline is not None and not 0 < deadline < float("inf"):
        raise ValueError(f"plan: deadline: expected a positive, finite number of seconds, got {deadline}")
    if runs is not None and (isinstance(runs, bool) or not isinstance(runs, int) or runs < 1):
        raise ValueError(f"plan: runs: expected a positive whole number, got {runs!r}")
    name = planner or sc.planner.get("name") or DEFAULT_PLANNER
    trial_seed = int(sc.planner.get("seed", 0)) if seed is None else seed
    return run_until(make_planner(name, **dict(params or {})), sc, trial_seed, deadline_s=deadline, runs=runs,
                     refine=refine)
