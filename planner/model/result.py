"""What every planner returns: a plan (controls at t_s), scored by the scenario's objective.

:func:`result_from_controls` is the one place a :class:`PlanResult` is built, so J, feasibility and success
mean the same for every planner.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["PlanResult", "Tree", "result_from_controls"]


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


def _as_dict(params: Any) -> dict[str, Any]:
    """A planner's parameters as a dict: a dataclass's fields, or a mapping's items."""
    if dataclasses.is_dataclass(params) and not isinstance(params, type):
        return dataclasses.asdict(params)
    return dict(params or {})


def result_from_controls(
    name: str,
    params: Any,
    scenario,
    controls: np.ndarray,
    *,
    stats: dict[str, Any],
    tree: Tree | None = None,
    extras: dict[str, Any] | None = None,
) -> PlanResult:
    """Score ``controls`` with the scenario's objective and wrap them in a :class:`PlanResult`.

    Every planner builds its result here, so J, feasibility and success mean the same for all.
    """
    u = np.asarray(controls, dtype=float).ravel()
    obj = scenario.objective
    metrics = obj.plan_metrics(np.array(scenario.start), u)
    states = scenario.car.rollout(np.array(scenario.start), u)[0]
    return PlanResult(
        planner=name,
        params=_as_dict(params),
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
