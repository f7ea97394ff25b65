"""The raster form of a scenario, for planners outside costaware (``costaware scenario export``).

:func:`scenario_arrays` returns the arrays of the ``.npz`` file, all in m, rad and s:

- ``grid`` (ny, nx): C_map on the cost map's node grid, ``grid[iy, ix]`` at x = xmin + ix hx,
  y = ymin + iy hy, nodes on both borders (``indexing = "xy"``);
- ``extent`` (4,): ``[xmin, xmax, ymin, ymax]``, the workspace;
- ``border_margin`` (): a free state keeps this distance (m) from the workspace border, so that the robot's
  body stays inside it;
- ``free`` (ny, nx) bool, on the same nodes as ``grid``: True where the node is at least ``border_margin``
  inside the workspace and outside every soft-obstacle zone, by the planners' own exact test
  (:meth:`planner.model.world.World.is_free_xy`);
- ``obstacles`` (K, 3): circles ``cx, cy, radius`` with the zone radius *included* (the disk a
  trajectory must not enter);
- ``rectangles`` (M, 5): ``cx, cy, half_x, half_y, angle``: centre, half-length along the rectangle's own
  x axis, half-width along its y axis, rotation from the world x axis (rad, counter-clockwise); the zone
  radius is *not* included (the forbidden set is every point within ``zone_radius`` of the rectangle);
- ``zone_radius`` (): the soft-obstacle zone's radius around every obstacle;
- ``start`` (3,) ``x, y, theta``; ``goal`` (2,); ``goal_radius``; ``turn_radius`` (v / u_max);
  ``alpha`` (the running cost is alpha + C_map per s); ``speed`` (v); ``ts`` (control period);
  ``indexing`` (``"xy"``).

Circles carry the zone because a grown circle is a circle; a grown rectangle is a rounded rectangle, so
rectangles are given as obstacles plus the separate ``zone_radius``. ``free`` is the exact answer at the
nodes; between nodes a consumer should use the geometry (or its own margin), as a zone's edge can pass
between two free nodes.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from planner.model.world import RectObstacle

__all__ = ["EXPORT_KEYS", "scenario_arrays"]

EXPORT_KEYS = (
    "grid",
    "extent",
    "border_margin",
    "free",
    "obstacles",
    "rectangles",
    "zone_radius",
    "start",
    "goal",
    "goal_radius",
    "turn_radius",
    "alpha",
    "speed",
    "ts",
    "indexing",
)


def scenario_arrays(scenario: Any) -> dict[str, np.ndarray]:
    """The export of one scenario as a dict of numpy arrays (keys :data:`EXPORT_KEYS`)."""
    world = scenario.world
    cmap = scenario.costmap
    circles = world.circles.copy().reshape(-1, 3)
    circles[:, 2] += world.zone_radius
    rects = np.array(
        [(o.cx, o.cy, o.half_x, o.half_y, o.angle) for o in world.obstacles if isinstance(o, RectObstacle)], dtype=float
    ).reshape(-1, 5)
    gx, gy = np.meshgrid(cmap.xs, cmap.ys)  # "xy": gx[iy, ix] = x of node ix, gy[iy, ix] = y of node iy
    free = np.asarray(world.is_free_xy(gx, gy), dtype=bool)
    return {
        "grid": cmap.grid,
        "extent": np.array(cmap.extent, dtype=float),
        "border_margin": np.array(float(world.border_margin)),
        "free": free,
        "obstacles": circles,
        "rectangles": rects,
        "zone_radius": np.array(float(world.zone_radius)),
        "start": np.array(scenario.start, dtype=float),
        "goal": np.array(scenario.goal, dtype=float),
        "goal_radius": np.array(float(scenario.goal_radius)),
        "turn_radius": np.array(float(scenario.car.turn_radius)),
        "alpha": np.array(float(scenario.alpha)),
        "speed": np.array(float(scenario.car.speed)),
        "ts": np.array(float(scenario.car.ts)),
        "indexing": np.array("xy"),
    }
