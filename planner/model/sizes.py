"""Size estimates the problem itself implies: the world's signed-distance screen, the cost nodes of a plan
across the workspace (and of a plan file's controls), the obstacle count; with the cost map's own
(:mod:`planner.maps.sizes`), what a scenario checks on load and before its map is built."""

from __future__ import annotations

import math
from typing import Any

from planner.maps.sizes import costmap_estimates
from planner.model.objective import EVAL_RESOLUTION_M
from planner.model.screen import DISTANCE_GRID_M, SCREEN_CLAMP_M, screen_nodes
from planner.util.sizes import SizeEstimate, count_text, side_text

__all__ = ["map_estimates", "obstacle_estimates", "plan_estimates", "rollout_estimates", "screen_estimates"]


def map_estimates(
    spec: Any, workspace: tuple[float, float, float, float], data_shape: tuple[int, ...] | None = None
) -> list[SizeEstimate]:
    """The cost map's sizes (:func:`planner.maps.sizes.costmap_estimates`)."""
    return costmap_estimates(spec, workspace, data_shape)


def screen_estimates(world: Any) -> list[SizeEstimate]:
    """The nodes of the world's signed-distance screen (:mod:`planner.model.screen`: the tiles near the
    obstacles of a ``DISTANCE_GRID_M`` grid, and its tile table), counted without building it."""
    nodes = screen_nodes(world, world.zone_radius + SCREEN_CLAMP_M)
    return [
        SizeEstimate(
            "grid_nodes",
            "workspace",
            f"the {side_text(world.workspace.extent)} workspace's obstacles need a {DISTANCE_GRID_M:g} m "
            "signed-distance screen of {n} nodes",
            nodes,
            8.0 * nodes,
        )
    ]


def _nodes_per_period(step_m: float) -> int:
    """Simpson cost nodes of one control period of length ``step_m`` = v t_s (at EVAL_RESOLUTION_M, at least 2)."""
    return max(2, math.ceil(step_m / EVAL_RESOLUTION_M - 1e-9))


def rollout_estimates(speed: float, ts: float, workspace: tuple[float, float, float, float]) -> list[SizeEstimate]:
    """Cost-evaluation nodes of a plan across the workspace diagonal: control periods (diagonal / (v t_s)) x
    Simpson nodes per period (v t_s / 0.05 m, at least 2), what every planner's rollouts and the
    simulator's reference scale with."""
    diag = math.hypot(workspace[1] - workspace[0], workspace[3] - workspace[2])
    step = speed * ts
    periods = math.ceil(diag / step)
    per_period = _nodes_per_period(step)
    nodes = periods * (per_period + 1)
    return [
        SizeEstimate(
            "rollout_nodes",
            "robot.ts",
            f"t_s = {ts:g} s at {speed:g} m/s gives {count_text(periods)} control periods of {count_text(per_period)} "
            f"cost nodes across the {diag:.4g} m workspace diagonal: {{n}} nodes per plan",
            nodes,
            24.0 * nodes,
        )
    ]


def plan_estimates(n_controls: int, speed: float, ts: float) -> list[SizeEstimate]:
    """Cost-evaluation nodes of a plan file's ``n_controls`` controls (limit ``rollout_nodes``, key ``u``): what
    re-scoring the plan and simulating it (its reference and per-tick log) scale with."""
    per_period = _nodes_per_period(speed * ts)
    nodes = n_controls * (per_period + 1)
    return [
        SizeEstimate(
            "rollout_nodes",
            "u",
            f"{count_text(n_controls)} controls of {count_text(per_period)} cost nodes (t_s = {ts:g} s at "
            f"{speed:g} m/s): {{n}} nodes",
            nodes,
            24.0 * nodes,
        )
    ]


def obstacle_estimates(n_obstacles: int) -> list[SizeEstimate]:
    """The obstacle count: the signed-distance grid and every exact distance query loop over the obstacles."""
    return [SizeEstimate("obstacles", "obstacles", "the scenario has {n} obstacles", n_obstacles)]
