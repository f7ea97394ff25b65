"""How a recording looks: one colour, one size and one height per kind of item, shared by every part that draws.

Colours are RGB or RGBA, chosen to stand out on the Viridis cost map; ``costaware logs plot`` uses the same ones.
Lines and markers are sized in UI points so that they keep their size on screen at any zoom (see
docs/recording.md).
"""

from __future__ import annotations

import rerun as rr

__all__ = ["COLORS", "LEGEND", "OBSTACLE_HEIGHT_M", "SERIES", "UI", "Z", "ui"]

OBSTACLE_HEIGHT_M = 0.5

# Heights (m) that layer the top-down view: later items are drawn over earlier ones.
Z = {"zone": 0.02, "tree": 0.04, "ce": 0.05, "reference": 0.06, "plan": 0.07, "sim": 0.08, "trail": 0.09, "marker": 0.6}

# One colour per kind of item.
COLORS: dict[str, tuple[int, ...]] = {
    "workspace": (210, 210, 210),
    "obstacle": (125, 75, 45),
    "zone": (255, 150, 0),
    "start": (30, 110, 255),
    "goal": (255, 35, 35),
    "tree": (235, 235, 235, 170),
    "ce_sample": (160, 200, 255, 120),
    "ce_elite": (255, 60, 210),
    "plan": (255, 255, 255),
    "reference": (0, 225, 225),
    "sim_path": (15, 15, 15),
    "trail": (255, 135, 0),
    "robot": (235, 0, 255),
    "sim_reference": (255, 255, 255),
    "sim_estimate": (0, 255, 120),
    "axes": (200, 200, 200),
    "start_label": (150, 190, 255),
    "goal_label": (255, 150, 150),
}

# What the legend calls each colour of the map view, and what it shows.
LEGEND = {
    "start": ("blue", "start pose: marker and heading arrow"),
    "goal": ("red", "goal disk (true radius) and centre"),
    "obstacle": ("brown", "obstacles (0.5 m high)"),
    "zone": ("orange outline", "soft-obstacle zones (obstacle grown by r)"),
    "tree": ("light grey", "search tree (plan_step: grows with the cursor)"),
    "ce_sample": ("pale blue", "CE samples of the latest recorded extension"),
    "ce_elite": ("pink", "their elites"),
    "plan": ("white", "planned path (shown once the planner has found it)"),
    "reference": ("cyan", "reference planner's path"),
    "trail": ("orange", "path driven so far (sim_time)"),
    "sim_path": ("black, thin", "whole executed path (sim_time)"),
    "robot": ("magenta", "robot marker and heading arrow (its true footprint: white circle)"),
    "sim_reference": ("white arrow", "reference pose the controller tracks"),
    "sim_estimate": ("green arrow", "estimated pose the controller reads (EKF; on the robot when ideal)"),
}

# Sizes in UI points (a point is a pixel at 100 % scale): lines are given by their half width.
UI = {
    "workspace": 1.0,
    "zone": 1.0,
    "marker": 6.0,
    "goal_centre": 3.5,
    "start_arrow": 1.6,
    "goal": 1.6,
    "tree_edge": 0.6,
    "tree_node": 1.5,
    "ce_sample": 0.5,
    "ce_elite": 0.9,
    "plan": 1.6,
    "reference": 1.2,
    "sim_path": 0.6,
    "trail": 1.8,
    "robot": 5.0,
    "robot_arrow": 1.4,
    "sim_reference": 0.8,
    "sim_estimate": 0.8,
    "tick": 0.7,
}

# The /sim plots' series: entity -> (legend name, colour), or lists of them for a two-column series.
SERIES = {
    "/sim/tracking/position_error_m": ("position error (m)", (255, 140, 0)),
    "/sim/tracking/cross_track_error_m": ("cross-track error (m)", (80, 170, 255)),
    "/sim/tracking/heading_error_rad": ("heading error (rad)", (230, 90, 230)),
    "/sim/tracking/estimation_error_m": ("estimation error (m)", (0, 220, 110)),
    "/sim/cost/running": ("running cost C (cost/s)", (120, 220, 120)),
    "/sim/cost/J_sim": ("J_sim (simulated)", (255, 140, 0)),
    "/sim/cost/J_plan": ("J_plan (reference)", (230, 230, 230)),
    "/sim/wheels/cmd": (["left, commanded", "right, commanded"], [(80, 170, 255), (255, 170, 80)]),
    "/sim/wheels/meas": (["left, measured", "right, measured"], [(20, 80, 200), (210, 90, 0)]),
    "/sim/wheels/saturated": ("saturated (1 = at the torque limit)", (255, 70, 70)),
}


def ui(name: str) -> float:
    """The radius ``UI[name]`` in UI points, as Rerun takes it."""
    return rr.Radius.ui_points(UI[name])
