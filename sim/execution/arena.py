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
  highest, and the two ball casters are compliant (``TERRAIN_CASTER_SOLREF``). Without a terrain the arena is
  unchanged;
* the robot of ``models/diffdrive.xml`` (:func:`robot_model_path`), attached with ``MjSpec.attach`` through the
  frame ``robot_mount`` with the name prefix ``robot/``.

The world object is duck-typed: ``world.workspace.{xmin,xmax,ymin,ymax}`` (m),
``world.obstacles`` (objects with ``cx, cy, radius`` or ``cx, cy, half_x, half_y,
angle``; m, rad) and ``world.zone_radius`` (m).  ``arena_spec`` refuses worlds whose
``zone_radius`` is smaller than the robot's collision footprint radius, because then
a plan that respects the zone could still put the robot body into an obstacle.
"""

from __future__ import annotations

import errno
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from planner.util.distribution import checkout_root, package_path

ROBOT_XML_NAME: str = "diffdrive.xml"


def robot_model_path() -> Path:
    """The built-in robot's MJCF file: ``costaware/models/diffdrive.xml`` of an installed distribution (a wheel,
    ``pip install .``: the repository's ``models/`` folder is shipped as that package's data), else
    ``models/diffdrive.xml`` at the root of the source checkout imported (an editable install, ``PYTHONPATH``).
    The path is returned whether the file exists or not; :func:`robot_spec` says which is missing."""
    installed = package_path("costaware", "models", ROBOT_XML_NAME)  # package costaware.models (setup.py)
    if installed.is_file():
        return installed
    return checkout_root() / "models" / ROBOT_XML_NAME


ROBOT_XML_PATH: Path = robot_model_path()  # the file robot_spec loads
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

_WHEEL_SIDES = ("left", "right")


@dataclass(frozen=True)
class RobotParams:
    """Physical parameters of the robot, read from a compiled model.

    Attributes:
        wheel_radius_m: radius of the driven wheels' collision spheres (m).
        track_width_m: distance between the two wheel centres (m).
        mass_kg: total robot mass, including any payload (kg).
        footprint_radius_m: radius of the smallest chassis-centred disc containing the
            xy projection of every robot collision geom (m).
        kv_nm_s_per_rad: velocity-servo gain of each wheel actuator (N m s / rad).
        torque_limit_nm: wheel actuator force range, symmetric (N m).
        wheel_speed_limit_rad_s: wheel actuator ctrl range, symmetric (rad/s).
    """

    wheel_radius_m: float
    track_width_m: float
    mass_kg: float
    footprint_radius_m: float
    kv_nm_s_per_rad: float
    torque_limit_nm: float
    wheel_speed_limit_rad_s: float


def _name(prefix: str, name: str) -> str:
    return f"{prefix}{name}"


def robot_params(model: mujoco.MjModel, prefix: str = "") -> RobotParams:
    """Derive the robot parameters from the geometry of a compiled model.

    Works both on the stand-alone robot (``prefix=""``) and on an arena
    (``prefix=ROBOT_PREFIX``).  Wheel radius is the size of the wheel collision
    spheres, track width the distance between the wheel bodies, footprint radius is
    computed at the chassis' home pose from every robot collision geom (sphere and
    cylinder: centre distance + radius; box: farthest corner; other types:
    centre distance + bounding radius).  If the model carries the ``wheel_radius`` /
    ``track_width`` custom numerics of models/diffdrive.xml, they must agree with the
    geometry to 0.1 mm unless the wheels were deliberately resized.
    """
    chassis = model.body(_name(prefix, "chassis"))
    radii = [float(model.geom(_name(prefix, f"wheel_{s}_collision")).size[0]) for s in _WHEEL_SIDES]
    wheel_radius_m = 0.5 * (radii[0] + radii[1])
    y_left = float(model.body(_name(prefix, "wheel_left")).pos[1])
    y_right = float(model.body(_name(prefix, "wheel_right")).pos[1])
    track_width_m = abs(y_left - y_right)

    root = chassis.id
    robot_bodies = [b for b in range(model.nbody) if model.body_rootid[b] == root]
    mass_kg = float(sum(model.body_mass[b] for b in robot_bodies))

    # Footprint in the chassis frame: robot bodies have no joints other than the free
    # root and the wheel hinges (axis through the body origin), so body offsets from
    # the chassis are the compile-time body positions.
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    c_pos = data.xpos[root].copy()
    c_mat = data.xmat[root].reshape(3, 3)
    footprint = 0.0
    for g in range(model.ngeom):
        if model.geom_bodyid[g] not in robot_bodies:
            continue
        if model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0:
            continue
        centre = c_mat.T @ (data.geom_xpos[g] - c_pos)
        gtype = model.geom_type[g]
        size = model.geom_size[g]
        if gtype == mujoco.mjtGeom.mjGEOM_BOX:
            rot = c_mat.T @ data.geom_xmat[g].reshape(3, 3)
            corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float) * size
            pts = centre + corners @ rot.T
            extent = float(np.max(np.hypot(pts[:, 0], pts[:, 1])))
        elif gtype in (mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_CYLINDER):
            extent = float(np.hypot(centre[0], centre[1]) + size[0])
        else:
            extent = float(np.hypot(centre[0], centre[1]) + model.geom_rbound[g])
        footprint = max(footprint, extent)

    act = model.actuator(_name(prefix, "wheel_left"))
    return RobotParams(
        wheel_radius_m=wheel_radius_m,
        track_width_m=track_width_m,
        mass_kg=mass_kg,
        footprint_radius_m=footprint,
        kv_nm_s_per_rad=float(act.gainprm[0]),
        torque_limit_nm=float(act.forcerange[1]),
        wheel_speed_limit_rad_s=float(act.ctrlrange[1]),
    )


def robot_spec(*, wheel_radius_scale: float = 1.0, payload_kg: float = 0.0) -> mujoco.MjSpec:
    """Load models/diffdrive.xml as an ``MjSpec``, optionally modified.

    Args:
        wheel_radius_scale: multiply the true wheel radius (collision sphere and visual
            cylinder) by this factor (1.0 = nominal).  The wheel bodies are moved
            vertically so that the chassis keeps its height and the casters stay on
            the floor; a controller that uses the nominal radius then sees a
            wheel-radius mismatch of ``wheel_radius_scale - 1``.
        payload_kg: add a rigid payload (solid box 0.20 x 0.14 x 0.05 m) on top of the
            chassis, centred over the axle (kg).
    """
    if not ROBOT_XML_PATH.is_file():  # an installation without its package data: said so, not a MuJoCo parse error
        raise FileNotFoundError(errno.ENOENT, "robot model not found (installed without data?)", str(ROBOT_XML_PATH))
    spec = mujoco.MjSpec.from_file(str(ROBOT_XML_PATH))
    if wheel_radius_scale != 1.0:
        r_nom = float(spec.geom("wheel_left_collision").size[0])
        r_new = r_nom * wheel_radius_scale
        for side in _WHEEL_SIDES:
            spec.geom(f"wheel_{side}_collision").size[0] = r_new
            spec.geom(f"wheel_{side}_visual").size[0] = r_new
            body = spec.body(f"wheel_{side}")
            body.pos = [body.pos[0], body.pos[1], body.pos[2] + (r_new - r_nom)]
    if payload_kg > 0.0:
        sx, sy, sz = 0.20, 0.14, 0.05
        chassis = spec.body("chassis")
        payload = chassis.add_body(name="payload", pos=[0.0, 0.0, 0.045 + sz / 2])
        payload.explicitinertial = True
        payload.mass = payload_kg
        payload.ipos = [0.0, 0.0, 0.0]
        payload.inertia = [
            payload_kg / 12 * (sy**2 + sz**2),
            payload_kg / 12 * (sx**2 + sz**2),
            payload_kg / 12 * (sx**2 + sy**2),
        ]
        payload.add_geom(
            name="payload_visual",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[sx / 2, sy / 2, sz / 2],
            contype=0,
            conaffinity=0,
            group=1,
            density=0.0,
            rgba=[0.8, 0.6, 0.2, 1.0],
        )
    return spec


_NOMINAL_PARAMS: RobotParams | None = None


def nominal_robot_params() -> RobotParams:
    """Parameters of the unmodified models/diffdrive.xml (cached)."""
    global _NOMINAL_PARAMS
    if _NOMINAL_PARAMS is None:
        spec = robot_spec()
        model = spec.compile()
        params = robot_params(model)
        numeric = {spec.numerics[i].name: spec.numerics[i].data[0] for i in range(len(spec.numerics))}
        for key, value in (("wheel_radius", params.wheel_radius_m), ("track_width", params.track_width_m)):
            if key in numeric and abs(numeric[key] - value) > 1e-4:
                raise ValueError(f"models/diffdrive.xml: numeric {key}={numeric[key]} disagrees with geometry {value}")
        _NOMINAL_PARAMS = params
    return _NOMINAL_PARAMS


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

    Raises:
        ValueError: if the robot's collision footprint radius exceeds
            ``world.zone_radius`` (robot geometry with the modifications applied).
    """
    robot = robot_spec(wheel_radius_scale=wheel_radius_scale, payload_kg=payload_kg)
    if terrain is not None:
        for name in ("caster_front", "caster_back"):
            robot.geom(name).solref = list(TERRAIN_CASTER_SOLREF)
    footprint = robot_params(robot.compile()).footprint_radius_m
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
    spec.attach(robot, prefix=ROBOT_PREFIX, frame=mount)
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
