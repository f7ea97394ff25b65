"""Size estimates a planner's parameters imply: its own (a parameter class's ``size_estimates``, e.g. the
lattice's table and heuristic grid) and the batch of rollouts it evaluates at once."""

from __future__ import annotations

import math
from typing import Any

from planner.model.objective import EVAL_RESOLUTION_M
from planner.util.sizes import SizeEstimate

__all__ = ["batch_estimates", "planner_estimates"]


def planner_estimates(
    planner: Any, workspace: tuple[float, float, float, float], car: Any = None
) -> list[SizeEstimate]:
    """Sizes a planner's parameters imply over the workspace: with ``car`` (the scenario's
    :class:`~planner.model.dubins.DubinsCar`) the batch sizes (:func:`batch_estimates`), then whatever the
    parameter class reports of its own (``params.size_estimates(workspace, name)``)."""
    p = getattr(planner, "params", None)
    name = getattr(planner, "name", "planner")
    if p is None:
        return []
    out = [] if car is None else batch_estimates(name, p, workspace, car)
    own = getattr(p, "size_estimates", None)
    return out + (own(workspace, name) if own is not None else [])


def batch_estimates(name: str, p: Any, workspace: tuple[float, float, float, float], car: Any) -> list[SizeEstimate]:
    """The cost nodes of one batch of rollouts: CE samples or fixed controls (``n_samples``,
    ``n_samples_goal``, ``n_controls``) across the workspace diagonal, and the primitives of a batch of
    lattice nodes (``batch_size``, ``durations``, ``heading_bins``)."""
    step = car.speed * car.ts
    per_period = max(2, math.ceil(step / EVAL_RESOLUTION_M - 1e-9))
    out = []
    rows = max((int(getattr(p, f, 0)) for f in ("n_samples", "n_samples_goal", "n_controls")), default=0)
    if rows:
        diag = math.hypot(workspace[1] - workspace[0], workspace[3] - workspace[2])
        nodes = rows * math.ceil(diag / step) * (per_period + 1)
        out.append(
            SizeEstimate(
                "batch_nodes",
                "--param n_samples/n_samples_goal/n_controls",
                f"{name}: a batch of {rows:,} rollouts across the {diag:.4g} m workspace diagonal has {{n}} cost nodes",
                nodes,
                8.0 * nodes,
            )
        )
    if hasattr(p, "batch_size") and hasattr(p, "durations") and hasattr(p, "heading_bins"):
        dtheta = 2 * math.pi / p.heading_bins
        periods = sum(
            (2 * math.floor(car.max_turn_rate * n * car.ts / dtheta + 1e-12) + 1) * n
            for n in set(int(d) for d in p.durations)
        )
        nodes = p.batch_size * periods * per_period
        out.append(
            SizeEstimate(
                "batch_nodes",
                "--param batch_size/durations/heading_bins",
                f"{name}: a batch of {p.batch_size:,} lattice nodes expands primitives of {{n}} cost nodes",
                nodes,
                8.0 * nodes,
            )
        )
    return out
