"""Build the MuJoCo arena for a planning world with ``mujoco.MjSpec``.

The arena contains

* a floor plane ``floor`` covering the workspace rectangle (z = 0, friction 1.0,
  contact priority 1 so that its friction is the wheel/floor friction);
* four boundary walls ``wall_east``, ``wall_west``, ``wall_north``, ``wall_south``:
  boxes ``WALL_THICKNESS_M`` thick and ``WALL_HEIGHT_M`` high whose inner faces lie
  exactly on the workspace boundary (so they are just outside the workspace);
* one geom per obstacle, ``obstacle_<i>`` in the order of ``world.obstacles``: an
  upright cylinder for a circle (``radius``), a box rotated by ``angle`` about z for a
  rectangle (``half_x``, ``half_y``), both ``OBSTACLE_HEIGHT_M`` high, standing on the
  floor;
* with a ``terrain`` (a planner.model.terrain.Terrain: ``grid[iy, ix]`` in m, iy = 0 at ymin, over
  ``extent``), the floor plane is replaced by a heightfield: asset ``terrain`` (MuJoCo hfield, ``nrow`` = ny
  rows, row 0 at -y, row-major, the elevation normalised to [0, 1] of ``size[2]`` = max - min elevation,
  ``size[3]`` = ``HFIELD_BASE_M`` of solid below it) and geom ``floor`` (same friction and priority as the
  plane) centred on the extent at z = min elevation, so that world z is the terrain's elevation at the nodes
  (MuJoCo triangulates each cell; the grid's bilinear surface differs from it inside a cell only). Walls and
  obstacles then reach from the lowest elevation to ``WALL_HEIGHT_M`` / ``OBSTACLE_HEIGHT_M`` above the
  highest, and the robot's casters are compliant (``TERRAIN_CASTER_SOLREF``). Without a terrain the arena is
  unchanged;
* the robot (``models/diffdrive.xml``, or the scenario's own model: sim.execution.robot), attached with
  ``MjSpec.attach`` through the frame ``robot_mount`` with the name prefix ``robot/``. ``attach`` does not
  carry the robot file's ``<option>``: the arena sets the timestep and integrator itself.

The world object is duck-typed: ``world.workspace.{xmin,xmax,ymin,ymax}`` (m),
``world.obstacles`` (objects with ``cx, cy, radius`` or ``cx, cy, half_x, half_y,
angle``; m, rad) and ``world.zone_radius`` (m).  ``arena_spec`` refuses worlds whose
``zone_radius`` is smaller than the robot's collision footprint radius, because then
a plan that respects the zone could still put the robot body into an obstacle.
"""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np

from planner.model.robot import RobotModelSpec
from sim.execution.robot import RobotModel, load_robot, nominal_robot_params, robot_params, robot_spec

ROBOT_PREFIX: str = "robot/"

PHYSICS_TIMESTEP_S: float = 0.002
OBSTACLE_HEIGHT_M: float = 0.5
WALL_HEIGHT_M: float = 0.5
WALL_THICKNESS_M: float = 0.1
FLOOR_FRICTION: float = 1.0  # sliding friction coefficient of the floor (wheel/floor)
FLOOR_PRIORITY: int = 1  # above the wheels (0), below the frictionless casters (2)
HFIELD_BASE_M: float = 0.1  # solid thickness of the terrain heightfield below its lowest point (m)
HFIELD_MIN_RANGE_M: float = 1e-6  # elevation range of a flat terrain (MuJoCo needs size[2] > 0)
# The casters are rigid pitch stops 1 mm above the wheels' contact line, 0.12 m ahead and behind: on a concave
# ground of radius below 0.12^2 / (2 x 1 mm) = 7 m (the 1/150 terrains: a real 1 km valley is a 7 m one) they
# lift the wheels and the robot slides on its frictionless casters (measured on terrain-slope: the wheels out of
# contact 23 % of the time). On a terrain they are spring-loaded (soft contact, time constant 0.2 s, critically
# damped): they still stop the pitch, the wheels keep the load. The flat floor keeps the rigid casters.
TERRAIN_CASTER_SOLREF: tuple[float, float] = (0.2, 1.0)


def _is_circle(obstacle: Any) -> bool:
    if hasattr(obstacle, "radius"):
        return True
    if hasattr(obstacle, "half_x") and hasattr(obstacle, "half_y"):
        return False
    raise TypeError(f"obstacle {obstacle!r} has neither 'radius' nor 'half_x'/'half_y'")


def check_zone_radius(world: Any, footprint_radius_m: float | None = None) -> None:
    """Raise ``ValueError`` if the robot footprint does not fit in ``world.zone_radius``."""
    footprint = footprint_radius_m
    if footprint is None:
        footprint = nominal_robot_params().footprint_radius_m
    zone = float(world.zone_radius)
    if footprint > zone:
        raise ValueError(
            f"robot collision footprint radius {footprint:.3f} m exceeds the world's zone_radius "
            f"{zone:.3f} m: a zone-respecting plan could still hit an obstacle"
        )


def arena_spec(
    world: Any,
    *,
    floor_friction_scale: float = 1.0,
    wheel_radius_scale: float = 1.0,
    payload_kg: float = 0.0,
    terrain: Any = None,
    robot: RobotModel | RobotModelSpec | None = None,
) -> mujoco.MjSpec:
    """Build the arena ``MjSpec`` for ``world`` with the robot attached at the origin.

    The robot's free joint puts the chassis at (0, 0, wheel_radius) heading +x at
    ``qpos0``; sim.execution.execute overwrites the pose and velocity before stepping.

    Args:
        world: planning world (see module docstring).
        floor_friction_scale: multiply the floor's sliding friction (1.0 = mu 1.0).
        wheel_radius_scale: true / nominal wheel radius (see ``robot_spec``).
        payload_kg: payload mass on the chassis (kg, see ``robot_spec``).
        terrain: None (flat floor at z = 0) or a Terrain whose extent covers the workspace: the ground is
            then its heightfield (see the module docstring).
        robot: the robot model (sim.execution.robot.load_robot; None: models/diffdrive.xml).

    Raises:
        ValueError: if the robot's collision footprint radius exceeds
            ``world.zone_radius`` (robot geometry with the modifications applied).
    """
    model = robot if isinstance(robot, RobotModel) else load_robot(robot)
    child = robot_spec(model, wheel_radius_scale=wheel_radius_scale, payload_kg=payload_kg)
    if terrain is not None:
        for name in model.casters:
            child.geom(name).solref = list(TERRAIN_CASTER_SOLREF)
    footprint = robot_params(child.compile(), "", model).footprint_radius_m
    check_zone_radius(world, footprint)

    ws = world.workspace
    xmin, xmax, ymin, ymax = float(ws.xmin), float(ws.xmax), float(ws.ymin), float(ws.ymax)
    if not (xmax > xmin and ymax > ymin):
        raise ValueError(f"empty workspace [{xmin}, {xmax}] x [{ymin}, {ymax}]")
    cx, cy = 0.5 * (xmin + xmax), 0.5 * (ymin + ymax)
    hx, hy = 0.5 * (xmax - xmin), 0.5 * (ymax - ymin)

    spec = mujoco.MjSpec()
    spec.modelname = "costaware_arena"
    # MjSpec.attach does not carry the child's <option>: set them here explicitly.
    spec.option.timestep = PHYSICS_TIMESTEP_S
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.compiler.degree = False

    wb = spec.worldbody
    wb.add_light(name="sun", pos=[cx, cy, 10.0], dir=[0.0, 0.0, -1.0])
    z0, relief = 0.0, 0.0  # lowest elevation and max - min (m): walls and obstacles stand on z0
    if terrain is None:
        wb.add_geom(
            name="floor",
            type=mujoco.mjtGeom.mjGEOM_PLANE,
            pos=[cx, cy, 0.0],
            size=[hx, hy, 0.05],
            friction=[FLOOR_FRICTION * floor_friction_scale, 0.005, 0.0001],
            priority=FLOOR_PRIORITY,
            rgba=[0.85, 0.85, 0.8, 1.0],
        )
    else:
        z0, relief = _add_terrain(spec, terrain, (xmin, xmax, ymin, ymax), FLOOR_FRICTION * floor_friction_scale)

    t, h = WALL_THICKNESS_M, WALL_HEIGHT_M + relief
    walls = {
        "wall_east": ([xmax + t / 2, cy, z0 + h / 2], [t / 2, hy + t, h / 2]),
        "wall_west": ([xmin - t / 2, cy, z0 + h / 2], [t / 2, hy + t, h / 2]),
        "wall_north": ([cx, ymax + t / 2, z0 + h / 2], [hx + t, t / 2, h / 2]),
        "wall_south": ([cx, ymin - t / 2, z0 + h / 2], [hx + t, t / 2, h / 2]),
    }
    for name, (pos, size) in walls.items():
        wb.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, pos=pos, size=size, rgba=[0.5, 0.5, 0.5, 1.0])

    oh = OBSTACLE_HEIGHT_M + relief
    for i, ob in enumerate(world.obstacles):
        name = f"obstacle_{i}"
        if _is_circle(ob):
            wb.add_geom(
                name=name,
                type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                pos=[float(ob.cx), float(ob.cy), z0 + oh / 2],
                size=[float(ob.radius), oh / 2, 0.0],
                rgba=[0.8, 0.2, 0.2, 1.0],
            )
        else:
            half_angle = 0.5 * float(getattr(ob, "angle", 0.0))
            wb.add_geom(
                name=name,
                type=mujoco.mjtGeom.mjGEOM_BOX,
                pos=[float(ob.cx), float(ob.cy), z0 + oh / 2],
                quat=[math.cos(half_angle), 0.0, 0.0, math.sin(half_angle)],
                size=[float(ob.half_x), float(ob.half_y), oh / 2],
                rgba=[0.8, 0.2, 0.2, 1.0],
            )

    mount = wb.add_frame(name="robot_mount", pos=[0.0, 0.0, 0.0])
    spec.attach(child, prefix=ROBOT_PREFIX, frame=mount)
    return spec


def _add_terrain(
    spec: mujoco.MjSpec, terrain: Any, ws: tuple[float, float, float, float], friction: float
) -> tuple[float, float]:
    """Add the heightfield asset ``terrain`` and its geom ``floor``; returns (lowest elevation, relief) in m."""
    grid = np.asarray(terrain.grid, dtype=float)
    txmin, txmax, tymin, tymax = (float(e) for e in terrain.extent)
    tol = 1e-9 * max(1.0, *(abs(e) for e in ws))
    if txmin > ws[0] + tol or txmax < ws[1] - tol or tymin > ws[2] + tol or tymax < ws[3] - tol:
        raise ValueError(f"terrain extent {terrain.extent} does not cover the workspace {ws}")
    z_lo, z_hi = float(grid.min()), float(grid.max())
    relief = z_hi - z_lo
    top = max(relief, HFIELD_MIN_RANGE_M)
    ny, nx = grid.shape
    hfield = spec.add_hfield()
    hfield.name = "terrain"
    hfield.nrow, hfield.ncol = ny, nx  # row-major, row 0 at -y: grid[iy, ix] as it is
    hfield.size = [0.5 * (txmax - txmin), 0.5 * (tymax - tymin), top, HFIELD_BASE_M]
    hfield.userdata = ((grid - z_lo) / top).astype(np.float32).ravel().tolist()
    spec.worldbody.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_HFIELD,
        hfieldname="terrain",
        pos=[0.5 * (txmin + txmax), 0.5 * (tymin + tymax), z_lo],
        friction=[friction, 0.005, 0.0001],
        priority=FLOOR_PRIORITY,
        rgba=[0.7, 0.75, 0.6, 1.0],
    )
    return z_lo, relief


def arena_xml(world: Any, **kwargs: Any) -> str:
    """MJCF text of ``arena_spec(world, **kwargs)`` (compiled first, as to_xml requires)."""
    spec = arena_spec(world, **kwargs)
    spec.compile()
    return spec.to_xml()


def obstacle_geom_names(world: Any) -> list[str]:
    """Names of the obstacle and wall geoms created by ``arena_spec`` for ``world``."""
    return [f"obstacle_{i}" for i in range(len(world.obstacles))] + [
        "wall_east",
        "wall_west",
        "wall_north",
        "wall_south",
    ]
