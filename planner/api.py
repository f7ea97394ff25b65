"""The planning half of the Python API: load a scenario and plan on it, in the spirit of OMPL's SimpleSetup.

    from planner import load_scenario, plan
    scenario = load_scenario("field.toml")             # a TOML file, or a built-in name such as "paper-2"
    result = plan(scenario, "ce-rrt", runs=3, seed=0)   # or deadline=10.0; planner=None: the default planner
    result.best.controls, result.best.cost              # the best run's plan (rad/s at t_s) and its J

``plan`` is the deadline protocol (:func:`planner.protocol.run_until`) with the choices the command line
makes: the planner, budget and seed come from the arguments, else from the scenario's ``[planner]`` table,
else from the defaults. ``plan`` is ``setup(...).run()``: :func:`setup` checks the whole call (budget, planner,
parameters, sizes) without planning, so a caller can check its own inputs too before the planning starts,
as the command line does. The simulation half is :mod:`sim` (``simulate``, ``record``).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from planner import DEFAULT_PLANNER
from planner.model.scenario import Scenario, ScenarioError, load_scenario
from planner.planners import make_planner, planner_problem
from planner.planners.sizes import planner_estimates
from planner.protocol import ProtocolResult, run_until
from planner.util.checks import check_bool, check_int, check_mapping, check_number, check_type

__all__ = ["DEFAULT_PLANNER", "PlanSetup", "plan", "planner_of", "resolve_scenario", "setup"]


def resolve_scenario(scenario: Scenario | str | os.PathLike, name: str = "scenario") -> Scenario:
    """A Scenario as given, or loaded from a TOML path or a built-in name; anything else is a TypeError
    naming the argument ``name`` (e.g. "simulate: scenario")."""
    if isinstance(scenario, Scenario):
        return scenario
    check_type(scenario, name, (str, os.PathLike), "a Scenario, a built-in scenario name or a TOML path")
    return load_scenario(scenario)


def planner_of(scenario: Scenario, planner: str | None = None) -> str:
    """The planner to run: ``planner`` if given, else the scenario's ``planner.name``, else
    :data:`DEFAULT_PLANNER`. A name the scenario gives that no planner has is the scenario's error
    (:class:`~planner.model.scenario.ScenarioError` on ``planner.name``), as is one whose library is missing
    (:func:`~planner.planners.planner_problem`)."""
    if planner is not None:
        return planner
    name = scenario.planner.get("name")
    problem = planner_problem(name) if name is not None else None
    if problem:
        raise ScenarioError(scenario.source, "planner.name", problem)
    return name or DEFAULT_PLANNER


@dataclass(frozen=True)
class PlanSetup:
    """A planning problem checked whole and ready to run: the scenario, the planner (its name and the built
    instance), the trial seed and the budget (``deadline`` s or ``runs``). :meth:`run` plans."""

    scenario: Scenario
    name: str
    planner: Any
    seed: int
    deadline: float | None
    runs: int | None
    refine: bool = False

    def run(self) -> ProtocolResult:
        """Run the deadline protocol (:func:`~planner.protocol.run_until`, which prepares the scenario before
        its clock starts)."""
        return run_until(
            self.planner, self.scenario, self.seed, deadline_s=self.deadline, runs=self.runs, refine=self.refine
        )


def setup(
    scenario: Scenario | str | os.PathLike,
    planner: str | None = None,
    *,
    deadline: float | None = None,
    runs: int | None = None,
    seed: int | None = None,
    params: Mapping[str, Any] | None = None,
    refine: bool = False,
) -> PlanSetup:
    """Everything about a :func:`plan` call that can be checked before planning: the budget, the planner and
    its parameters, and the sizes that planner implies on the scenario (its ``[limits]``). Takes the
    arguments of :func:`plan`; raises ValueError (a :class:`~planner.planners.base.ParamError` for the
    planner) or :class:`~planner.model.scenario.ScenarioError` (a size over a limit)."""
    check_type(planner, "plan: planner", str, "a planner name (see planner_names())", none=True)
    deadline = check_number(deadline, "plan: deadline", low=0.0, low_open=True, none=True, unit="s")
    runs = check_int(runs, "plan: runs", low=1, none=True)
    seed = check_int(seed, "plan: seed", low=0, none=True)
    params = check_mapping(params, "plan: params")
    refine = check_bool(refine, "plan: refine")
    sc = resolve_scenario(scenario, "plan: scenario")
    if deadline is not None and runs is not None:
        raise ValueError("plan: give deadline or runs, not both")
    if deadline is None and runs is None:
        runs = sc.planner.get("runs")
        deadline = None if runs is not None else sc.planner.get("deadline_s")
    name = planner_of(sc, planner)
    trial_seed = int(sc.planner.get("seed", 0)) if seed is None else seed
    instance = make_planner(name, **params)
    sc.check_sizes(planner_estimates(instance, sc.workspace.extent, sc.car))
    return PlanSetup(sc, name, instance, trial_seed, deadline, runs, refine)


def plan(
    scenario: Scenario | str | os.PathLike,
    planner: str | None = None,
    *,
    deadline: float | None = None,
    runs: int | None = None,
    seed: int | None = None,
    params: Mapping[str, Any] | None = None,
    refine: bool = False,
) -> ProtocolResult:
    """Plan on ``scenario`` with the deadline protocol and return every run and the best one.

    planner: a registered name (``planner.planners.planner_names()``); default: the scenario's
        ``planner.name``, else :data:`DEFAULT_PLANNER`.
    deadline: wall-clock budget (s) for restarts; runs: a fixed number of runs (bit-for-bit reproducible on
        one machine). Give one, or neither to use the scenario's ``planner.deadline_s`` / ``planner.runs``.
    seed: the trial seed (default: the scenario's ``planner.seed``); params: planner parameter overrides.
    refine: polish every successful run's plan (:mod:`planner.methods.refine`) with the rest of the deadline.

    The result's ``best`` is the best successful run's :class:`~planner.planners.base.PlanResult` (None if no
    run succeeded); ``runs`` records every run. Raises ValueError for an unknown planner or parameter, or a
    budget that is not positive and finite, and ScenarioError for a problem over the scenario's size limits
    (all checked by :func:`setup` before planning starts).
    """
    return setup(scenario, planner, deadline=deadline, runs=runs, seed=seed, params=params, refine=refine).run()
