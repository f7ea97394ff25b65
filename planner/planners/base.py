"""The planner interface: parameters, budget, result, registry.

A planner is built from a frozen parameter dataclass whose defaults are the paper's values. It receives a
:class:`~planner.scenario.Scenario` (the problem), an explicit ``numpy.random.Generator`` and a
:class:`Budget`, and returns a :class:`PlanResult`. It never prints, writes files, or reads the clock
except through its budget. Same scenario, parameters and generator state: same result, bit for bit.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol

import numpy as np

__all__ = ["BUDGET_USES", "Budget", "PlanResult", "Planner", "Tree", "budget_use", "make_planner", "planner_names",
           "register", "result_from_controls"]


class Budget:
    """A wall-clock deadline (s) that a planner may consult; ``None`` means unlimited.

    The clock is injectable so tests can run planners deterministically without time limits.
    """

    def __init__(self, seconds: float | None = None, clock: Callable[[], float] = time.perf_counter) -> None:
        self.seconds = seconds
        self._clock = clock
        self.started = clock()

    def elapsed(self) -> float:
        return self._clock() - self.started

    def expired(self) -> bool:
        return self.seconds is not None and self.elapsed() >= self.seconds


@dataclass
class Tree:
    """A search tree: nodes (M, 3) states, parent index (M,) (-1 for the root), the trajectory of the
    edge into each node as an (L_i, 3) state array, and the order in which nodes were added (plan_step)."""

    nodes: np.ndarray
    parents: np.ndarray
    edges: list[np.ndarray]

    @property
    def size(self) -> int:
        return int(self.nodes.shape[0])


@dataclass
class PlanResult:
    """What every planner returns.

    controls (K,) rad/s, one per t_s; states (K+1, 3) exact rollout of the controls from the start;
    cost J (cost x s); mean_cost J / T; length (m); duration T (s); success: ended in the goal region and
    feasible. ``stats`` holds extensions, rollouts evaluated, wall_time_s and planner-specific counters;
    ``tree`` the search tree when the planner has one; ``extras`` optional data for recordings (e.g. CE
    samples of selected extensions).
    """

    planner: str
    params: dict[str, Any]
    success: bool
    controls: np.ndarray
    states: np.ndarray
    cost: float
    mean_cost: float
    length: float
    duration: float
    feasible: bool
    stats: dict[str, Any] = field(default_factory=dict)
    tree: Tree | None = None
    extras: dict[str, Any] = field(default_factory=dict)


class Planner(Protocol):
    """What every registered planner provides. ``bit_for_bit`` (default True when absent) is False only for
    peers that search inside an external library under a wall-clock cap (OMPL). ``budget_use`` (see
    :func:`budget_use`) declares how a run uses its budget."""

    name: ClassVar[str]
    params: Any

    def plan(self, scenario, rng: np.random.Generator, budget: Budget | None = None) -> PlanResult: ...


def result_from_controls(name: str, params: Any, scenario, controls: np.ndarray, *, stats: dict[str, Any],
                         tree: Tree | None = None, extras: dict[str, Any] | None = None) -> PlanResult:
    """Score ``controls`` with the scenario's objective and wrap them in a :class:`PlanResult`.

    Every planner builds its result here, so J, feasibility and success mean the same for all.
    """
    u = np.asarray(controls, dtype=float).ravel()
    obj = scenario.objective
    metrics = obj.plan_metrics(np.array(scenario.start), u)
    states = scenario.car.rollout(np.array(scenario.start), u)[0]
    return PlanResult(
        planner=name,
        params=dataclasses.asdict(params) if dataclasses.is_dataclass(params) else dict(params or {}),
        success=bool(metrics.feasible and metrics.reached_goal and len(u) > 0),
        controls=u,
        states=states,
        cost=metrics.cost,
        mean_cost=metrics.mean_cost,
        length=metrics.length,
        duration=metrics.duration,
        feasible=metrics.feasible,
        stats=stats,
        tree=tree,
        extras=extras or {},
    )


# How a planner uses its budget, which decides how a benchmark may run it honestly at several budgets:
# "stops": the budget only stops a run, and a stopped run is never a success; under the deadline protocol
#     run k is the same at any budget, so one trial at the longest budget gives every shorter one
#     (ProtocolResult.best_at);
# "anytime": one run improves its plan until the budget and reports its best-so-far curve in
#     stats["anytime"] ([t_s, J] pairs, t_s the smallest budget with which the run would have returned a plan
#     of cost J); the plan at time t does not depend on the total budget, so one run at the longest budget
#     gives every shorter one;
# "schedules": the run plans its work with the budget (e.g. refinement with the rest of it): one run per
#     budget. The default for a planner that declares nothing.
BUDGET_USES = ("stops", "anytime", "schedules")


def budget_use(planner) -> str:
    """The planner's declared ``budget_use`` (one of :data:`BUDGET_USES`), "schedules" when undeclared."""
    use = getattr(planner, "budget_use", "schedules")
    if use not in BUDGET_USES:
        raise ValueError(f"planner {getattr(planner, 'name', planner)!r}: budget_use must be one of "
                         f"{', '.join(BUDGET_USES)}, got {use!r}")
    return use


_REGISTRY: dict[str, tuple[type, type]] = {}


def register(name: str, params_cls: type) -> Callable[[type], type]:
    """Class decorator: register a planner class under ``name`` with its parameter dataclass."""

    def deco(cls: type) -> type:
        cls.name = name
        _REGISTRY[name] = (cls, params_cls)
        return cls

    return deco


def _load_all() -> None:
    import planner.planners  # noqa: F401  (importing the package registers every planner)


def planner_names() -> list[str]:
    _load_all()
    return list(_REGISTRY)


def make_planner(name: str, **overrides: Any):
    """Build the planner ``name`` with its default parameters, overridden by ``overrides``.

    Raises ValueError naming the planner or parameter when either is unknown or a value has the wrong type.
    """
    _load_all()
    if name not in _REGISTRY:
        raise ValueError(f"unknown planner {name!r} (known: {', '.join(_REGISTRY)})")
    cls, params_cls = _REGISTRY[name]
    known = {f.name: f for f in dataclasses.fields(params_cls)}
    for key in overrides:
        if key not in known:
            raise ValueError(f"planner {name}: unknown parameter {key!r} (known: {', '.join(known)})")
    params = params_cls(**overrides)
    return cls(params)
