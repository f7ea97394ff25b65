"""The simulated robot: read a differential-drive MJCF model, check that it provides the interface the arena and
the controller need, and measure its parameters.

The interface (docs/simulation.md "Your own robot"), checked by :func:`load_robot` on the stand-alone model:

* the worldbody holds one body, the chassis (``RobotModelSpec.chassis``), with a free joint; its origin is the
  midpoint of the wheel axle, +x the driving direction, +y towards the left wheel, +z up;
* two wheel bodies, children of the chassis, each with a hinge joint (``left_wheel`` at +y, ``right_wheel`` at
  -y) whose axis is the chassis' +y (a positive wheel speed drives forward) and whose collision geoms are
  spheres or cylinders on the axle: their radius is the wheel radius (both wheels alike), the distance
  between the joints the track width;
* on each wheel joint exactly one velocity servo (MJCF ``<velocity>``, or a ``<general>`` with the same gain
  and bias): gear 1, a symmetric ``ctrlrange`` (the wheel speed limit, rad/s) and ``forcerange`` (the torque
  limit, N m), the same on both wheels;
* optional ``<custom><numeric>`` ``wheel_radius`` / ``track_width`` (m), which must agree with the geometry
  to 0.1 mm; the footprint radius is derived from every collision geom at the home pose, or given (not
  smaller than that).

Every violation raises :class:`RobotModelError`, one line naming the file, the scenario key and the problem;
:func:`scenario_robot` turns it into the scenario's ScenarioError and also checks the scenario's kinematics
(speed and turn rate) against the wheel speed limit, and the footprint against the zone and border margin.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from planner.model.robot import RobotModelSpec
from planner.model.scenario import Scenario, ScenarioError

__all__ = [
    "RobotModel",
    "RobotModelError",
    "RobotParams",
    "load_robot",
    "nominal_robot_params",
    "robot_params",
    "robot_spec",
    "scenario_robot",
    "wheel_speed_needed",
]

NUMERIC_TOLERANCE_M = 1e-4  # custom numerics wheel_radius / track_width agree with the geometry to 0.1 mm
FRAME_TOLERANCE_M = 1e-3  # the chassis origin lies on the axle midpoint to 1 mm
AXIS_TOLERANCE = 1e-3  # wheel axes along the chassis' +y to 1 mrad


@dataclass(frozen=True)
class RobotParams:
    """Physical parameters of the robot, read from a compiled model.

    Attributes:
        wheel_radius_m: radius of the driven wheels' collision geoms (m).
        track_width_m: distance between the two wheel centres (m).
        mass_kg: total robot mass, including any payload (kg).
        footprint_radius_m: radius of the smallest chassis-centred disc containing the
            xy projection of every robot collision geom (m), or the model's given one.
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


@dataclass(frozen=True)
class RobotModel:
    """A checked robot model: its spec, the wheel actuators' names, the caster geoms and the nominal params."""

    spec: RobotModelSpec
    actuators: tuple[str, str]  # left, right
    casters: tuple[str, ...]
    params: RobotParams

    @property
    def wheels(self) -> tuple[str, str]:
        """The wheel joints (left, right)."""
        return self.spec.left_wheel, self.spec.right_wheel


class RobotModelError(ValueError):
    """A robot model that is not the interface: ``key`` is the scenario key (``robot.model``, ``robot.chassis``,
    ``robot.left_wheel``...), ``str(err)`` the one-line problem, naming the file."""

    def __init__(self, key: str, problem: str) -> None:
        super().__init__(problem)
        self.key = key

    def __reduce__(self):
        return type(self), (self.key, str(self))


def _one_line(text: str) -> str:
    return "; ".join(line.strip() for line in str(text).splitlines() if line.strip())


def _read(spec: RobotModelSpec) -> mujoco.MjSpec:
    """The model file as an MjSpec; an unreadable or unparsable file is a RobotModelError."""
    try:
        return mujoco.MjSpec.from_file(spec.file)
    except (ValueError, OSError) as exc:
        raise RobotModelError("robot.model", f"{spec.file}: not a MuJoCo MJCF model: {_one_line(exc)}") from None


def _compile(mjspec: mujoco.MjSpec, spec: RobotModelSpec) -> mujoco.MjModel:
    try:
        return mjspec.compile()
    except ValueError as exc:
        raise RobotModelError("robot.model", f"{spec.file}: MuJoCo cannot compile it: {_one_line(exc)}") from None


def load_robot(spec: RobotModelSpec | None = None) -> RobotModel:
    """Read and check the robot model of ``spec`` (None: models/diffdrive.xml); cached while the file is
    unchanged. Raises :class:`RobotModelError`."""
    spec = spec or RobotModelSpec.default()
    try:
        st = Path(spec.file).stat()
        stamp = (st.st_mtime_ns, st.st_size)
    except OSError:
        raise RobotModelError("robot.model", f"{spec.file}: no such file") from None
    return _load_robot(spec, stamp)


@functools.lru_cache(maxsize=16)
def _load_robot(spec: RobotModelSpec, _stamp: Any) -> RobotModel:
    mjspec = _read(spec)
    model = _compile(mjspec, spec)
    return _check(model, spec)


def _names(model: mujoco.MjModel, objtype: Any, n: int, keep=lambda i: True) -> str:
    names = [mujoco.mj_id2name(model, objtype, i) or f"#{i}" for i in range(n) if keep(i)]
    return ", ".join(names) or "none"


def _check(model: mujoco.MjModel, spec: RobotModelSpec) -> RobotModel:
    """The interface checks of the module docstring, on the compiled stand-alone model."""
    f = spec.file
    chassis_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, spec.chassis)
    if chassis_id < 0:
        bodies = _names(model, mujoco.mjtObj.mjOBJ_BODY, model.nbody, lambda i: i > 0)
        raise RobotModelError("robot.chassis", f"{f}: no body {spec.chassis!r} (bodies: {bodies})")
    free = [
        j
        for j in range(model.body_jntadr[chassis_id], model.body_jntadr[chassis_id] + model.body_jntnum[chassis_id])
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE
    ]
    if model.body_parentid[chassis_id] != 0 or not free:
        raise RobotModelError(
            "robot.chassis",
            f"{f}: body {spec.chassis!r} is not a free body in the worldbody (the chassis needs a <freejoint/>)",
        )
    others = [i for i in range(1, model.nbody) if model.body_parentid[i] == 0 and i != chassis_id]
    world_geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == 0]
    if others or world_geoms:
        what = f"body {model.body(others[0]).name!r}" if others else f"geom {model.geom(world_geoms[0]).name or '#0'!r}"
        raise RobotModelError(
            "robot.model",
            f"{f}: the worldbody holds {what} beside the chassis: the file must hold the robot alone "
            "(the arena adds the floor and the walls)",
        )

    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    c_pos, c_mat = data.xpos[chassis_id].copy(), data.xmat[chassis_id].reshape(3, 3)
    joints, radii, anchors = [], [], []
    for key, name in (("robot.left_wheel", spec.left_wheel), ("robot.right_wheel", spec.right_wheel)):
        j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if j < 0:
            hinges = _names(
                model, mujoco.mjtObj.mjOBJ_JOINT, model.njnt, lambda i: model.jnt_type[i] == mujoco.mjtJoint.mjJNT_HINGE
            )
            raise RobotModelError(key, f"{f}: no joint {name!r} (hinge joints: {hinges})")
        kind = mujoco.mjtJoint(model.jnt_type[j]).name.removeprefix("mjJNT_").lower()
        if model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
            raise RobotModelError(key, f"{f}: joint {name!r} is a {kind} joint, not a hinge")
        body = int(model.jnt_bodyid[j])
        if model.body_parentid[body] != chassis_id:
            raise RobotModelError(
                key, f"{f}: joint {name!r} is on body {model.body(body).name!r}, not on a child body of the chassis"
            )
        axis = c_mat.T @ data.xaxis[j]
        if np.linalg.norm(axis - np.array([0.0, 1.0, 0.0])) > AXIS_TOLERANCE:
            raise RobotModelError(
                key,
                f"{f}: joint {name!r} turns about ({axis[0]:.3g}, {axis[1]:.3g}, {axis[2]:.3g}) in the chassis "
                "frame, expected 0 1 0 (the axle along +y, so that a positive speed drives forward)",
            )
        anchors.append(c_mat.T @ (data.xanchor[j] - c_pos))
        radii.append(_wheel_radius(model, data, body, j, key, f))
        joints.append(j)
    (left, right), (r_l, r_r) = anchors, radii
    if not left[1] > 0 > right[1]:
        raise RobotModelError(
            "robot.left_wheel",
            f"{f}: the left wheel {spec.left_wheel!r} is at y = {left[1]:.4g} m and the right one at "
            f"y = {right[1]:.4g} m: the left wheel must be at +y of the chassis",
        )
    mid = 0.5 * (left + right)
    if np.abs(mid).max() > FRAME_TOLERANCE_M or abs(left[0] - right[0]) > FRAME_TOLERANCE_M:
        raise RobotModelError(
            "robot.chassis",
            f"{f}: the wheel axle's midpoint is at ({mid[0]:.4g}, {mid[1]:.4g}, {mid[2]:.4g}) m in the chassis "
            "frame: the chassis origin must be the midpoint of the wheel axle",
        )
    if abs(r_l - r_r) > NUMERIC_TOLERANCE_M:
        raise RobotModelError(
            "robot.right_wheel", f"{f}: the wheels differ in radius ({r_l:.4g} m left, {r_r:.4g} m right)"
        )
    keys = ("robot.left_wheel", "robot.right_wheel")
    actuators = tuple(_wheel_actuator(model, j, key, f) for j, key in zip(joints, keys, strict=True))
    a_l, a_r = (model.actuator(a) for a in actuators)
    same = (
        a_l.gainprm[0] == a_r.gainprm[0]
        and np.array_equal(a_l.ctrlrange, a_r.ctrlrange)
        and np.array_equal(a_l.forcerange, a_r.forcerange)
    )
    if not same:
        raise RobotModelError(
            "robot.right_wheel",
            f"{f}: the wheel actuators differ (kv {a_l.gainprm[0]:g} / {a_r.gainprm[0]:g}, ctrlrange "
            f"{list(a_l.ctrlrange)} / {list(a_r.ctrlrange)}, forcerange {list(a_l.forcerange)} / "
            f"{list(a_r.forcerange)})",
        )

    casters = _casters(model, spec, chassis_id)
    robot = RobotModel(spec=spec, actuators=(a_l.name, a_r.name), casters=casters, params=_placeholder())
    params = robot_params(model, "", robot, given_footprint=False)
    for key, value in (("wheel_radius", params.wheel_radius_m), ("track_width", params.track_width_m)):
        n = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, key)
        if n >= 0:
            stated = float(model.numeric_data[model.numeric_adr[n]])
            if abs(stated - value) > NUMERIC_TOLERANCE_M:
                raise RobotModelError(
                    "robot.model",
                    f"{f}: custom numeric {key} = {stated:g} m disagrees with the geometry's {value:.6g} m",
                )
    given = spec.footprint_radius_m
    if given is not None:
        if given < params.footprint_radius_m - 1e-9:
            raise RobotModelError(
                "robot.footprint_radius",
                f"{given:g} m is smaller than the reach of {f}'s collision geoms ({params.footprint_radius_m:.4g} m)",
            )
        params = RobotParams(**{**params.__dict__, "footprint_radius_m": float(given)})
    return RobotModel(spec=spec, actuators=robot.actuators, casters=casters, params=params)


def _placeholder() -> RobotParams:
    return RobotParams(*([math.nan] * 7))


def _wheel_radius(model: mujoco.MjModel, data: mujoco.MjData, body: int, joint: int, key: str, f: str) -> float:
    """The radius of the wheel body's collision geoms: spheres or cylinders centred on the axle (m)."""
    name = model.joint(joint).name
    axis, anchor = data.xaxis[joint], data.xanchor[joint]
    radius = 0.0
    for g in range(model.ngeom):
        if model.geom_bodyid[g] != body or not _collides(model, g):
            continue
        gtype = model.geom_type[g]
        gname = model.geom(g).name or f"#{g}"
        offset = data.geom_xpos[g] - anchor
        off_axis = float(np.linalg.norm(offset - (offset @ axis) * axis))
        round_on_axle = gtype == mujoco.mjtGeom.mjGEOM_SPHERE or (
            gtype == mujoco.mjtGeom.mjGEOM_CYLINDER and abs(data.geom_xmat[g].reshape(3, 3)[:, 2] @ axis) > 1 - 1e-6
        )
        if not round_on_axle or off_axis > FRAME_TOLERANCE_M:
            kind = mujoco.mjtGeom(gtype).name.removeprefix("mjGEOM_").lower()
            raise RobotModelError(
                key,
                f"{f}: wheel {name!r}: collision geom {gname!r} is a {kind}"
                + (f" {off_axis:.3g} m off the axle" if round_on_axle else "")
                + ": a wheel collides as a sphere or a cylinder centred on its axle",
            )
        radius = max(radius, float(model.geom_size[g][0]))
    if radius == 0.0:
        raise RobotModelError(key, f"{f}: wheel {name!r} has no collision geom (a sphere or a cylinder on its axle)")
    return radius


def _collides(model: mujoco.MjModel, g: int) -> bool:
    return bool(model.geom_contype[g] != 0 or model.geom_conaffinity[g] != 0)


def _wheel_actuator(model: mujoco.MjModel, joint: int, key: str, f: str) -> int:
    """The one velocity servo on ``joint``: gear 1, symmetric ctrlrange and forcerange."""
    name = model.joint(joint).name
    on = [
        a
        for a in range(model.nu)
        if model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT and model.actuator_trnid[a][0] == joint
    ]
    if len(on) != 1:
        found = "no actuator" if not on else f"{len(on)} actuators ({', '.join(model.actuator(a).name for a in on)})"
        raise RobotModelError(key, f"{f}: {found} on joint {name!r}: a wheel needs one velocity servo (<velocity>)")
    a = on[0]
    act = model.actuator(a)
    aname = act.name or f"#{a}"
    kv = float(act.gainprm[0])
    bias = act.biasprm[:3]
    velocity = (
        model.actuator_dyntype[a] == mujoco.mjtDyn.mjDYN_NONE
        and model.actuator_gaintype[a] == mujoco.mjtGain.mjGAIN_FIXED
        and model.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_AFFINE
        and kv > 0
        and bias[0] == 0
        and bias[1] == 0
        and bias[2] == -kv
    )
    if not velocity:
        if model.actuator_dyntype[a] != mujoco.mjtDyn.mjDYN_NONE:
            kind = "has activation dynamics (an intvelocity or filtered actuator)"
        elif model.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_NONE:
            kind = "is a motor (torque) actuator"
        elif bias[1] != 0:
            kind = "is a position servo"
        else:
            kind = f"is not a velocity servo (gain {kv:g}, bias {list(bias)})"
        raise RobotModelError(key, f"{f}: actuator {aname!r} on joint {name!r} {kind}, not a velocity servo")
    if act.gear[0] != 1 or np.any(act.gear[1:] != 0):
        raise RobotModelError(key, f"{f}: actuator {aname!r}: gear {act.gear[0]:g}, expected 1 (commands in rad/s)")
    for what, limited, (lo, hi), unit in (
        ("ctrlrange", model.actuator_ctrllimited[a], act.ctrlrange, "the wheel speed limit, rad/s"),
        ("forcerange", model.actuator_forcelimited[a], act.forcerange, "the torque limit, N m"),
    ):
        if not limited or not (hi > 0 and lo == -hi):
            got = f"[{lo:g}, {hi:g}]" if limited else "none"
            raise RobotModelError(
                key, f"{f}: actuator {aname!r}: {what} {got}, expected a symmetric range -L L ({unit})"
            )
    return a


def _casters(model: mujoco.MjModel, spec: RobotModelSpec, chassis_id: int) -> tuple[str, ...]:
    """The caster geoms: the given names (each a collision geom of the robot), else every collision geom whose
    name starts with ``caster``."""
    robot_geoms = {
        model.geom(g).name: g for g in range(model.ngeom) if model.body_rootid[model.geom_bodyid[g]] == chassis_id
    }
    if spec.casters is None:
        return tuple(n for n, g in robot_geoms.items() if n.startswith("caster") and _collides(model, g))
    for name in spec.casters:
        if name not in robot_geoms or not _collides(model, robot_geoms[name]):
            raise RobotModelError("robot.casters", f"{spec.file}: no collision geom {name!r} on the robot")
    return tuple(spec.casters)


def robot_params(
    model: mujoco.MjModel, prefix: str = "", robot: RobotModel | None = None, *, given_footprint: bool = True
) -> RobotParams:
    """Measure the robot's parameters on a compiled model: the stand-alone robot (``prefix=""``) or an arena
    (``prefix=ROBOT_PREFIX``), possibly perturbed (resized wheels, a payload).

    ``robot`` names the parts (None: models/diffdrive.xml). Wheel radius is the largest collision geom of the
    wheel bodies (mean of both wheels), track width the distance between the two wheel joints, mass the sum
    over the robot's bodies; the footprint radius is computed at the chassis' home pose from every robot
    collision geom (sphere and cylinder: centre distance + radius; box: farthest corner; other types: centre
    distance + bounding radius), or is the model's given one when larger (``given_footprint``).
    """
    robot = robot or load_robot()
    chassis = model.body(prefix + robot.spec.chassis)
    root = chassis.id
    robot_bodies = [b for b in range(model.nbody) if model.body_rootid[b] == root]
    mass_kg = float(sum(model.body_mass[b] for b in robot_bodies))

    # Footprint in the chassis frame, at the home pose (qpos0): the compile-time body positions.
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    c_pos = data.xpos[root].copy()
    c_mat = data.xmat[root].reshape(3, 3)
    joints = [model.joint(prefix + w).id for w in robot.wheels]
    wheel_bodies = [int(model.jnt_bodyid[j]) for j in joints]
    radii = [
        max(
            (
                float(model.geom_size[g][0])
                for g in range(model.ngeom)
                if model.geom_bodyid[g] == b and _collides(model, g)
            ),
            default=0.0,
        )
        for b in wheel_bodies
    ]
    y_left, y_right = ((c_mat.T @ (data.xanchor[j] - c_pos))[1] for j in joints)
    footprint = 0.0
    for g in range(model.ngeom):
        if model.geom_bodyid[g] not in robot_bodies or not _collides(model, g):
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
    if given_footprint and robot.spec.footprint_radius_m is not None:
        footprint = max(footprint, float(robot.spec.footprint_radius_m))

    act = model.actuator(prefix + robot.actuators[0])
    return RobotParams(
        wheel_radius_m=0.5 * (radii[0] + radii[1]),
        track_width_m=float(abs(y_left - y_right)),
        mass_kg=mass_kg,
        footprint_radius_m=footprint,
        kv_nm_s_per_rad=float(act.gainprm[0]),
        torque_limit_nm=float(act.forcerange[1]),
        wheel_speed_limit_rad_s=float(act.ctrlrange[1]),
    )


def nominal_robot_params(robot: RobotModelSpec | RobotModel | None = None) -> RobotParams:
    """Parameters of the unmodified robot model (None: models/diffdrive.xml); cached."""
    if isinstance(robot, RobotModel):
        return robot.params
    return load_robot(robot).params


def _top_of(model: mujoco.MjModel, body: int) -> float:
    """The highest point of a body's geoms above its origin at the home pose (m, from their bounding boxes)."""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    top = 0.0
    for g in range(model.ngeom):
        if model.geom_bodyid[g] != body:
            continue
        centre, half = model.geom_aabb[g][:3], model.geom_aabb[g][3:]
        corners = centre + np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
        z = data.geom_xpos[g][2] + corners @ data.geom_xmat[g].reshape(3, 3)[2]
        top = max(top, float(z.max()) - float(data.xpos[body][2]))
    return top


def robot_spec(
    robot: RobotModel | RobotModelSpec | None = None, *, wheel_radius_scale: float = 1.0, payload_kg: float = 0.0
) -> mujoco.MjSpec:
    """Load the robot model (None: models/diffdrive.xml) as an ``MjSpec``, optionally modified.

    Args:
        robot: the checked model (or its spec, checked here).
        wheel_radius_scale: multiply the true wheel radius (every sphere and cylinder geom of the wheel bodies)
            by this factor (1.0 = nominal). The wheel bodies are moved vertically so that the chassis keeps
            its height and the casters stay on the floor; a controller that uses the nominal radius then sees
            a wheel-radius mismatch of ``wheel_radius_scale - 1``.
        payload_kg: add a rigid payload (solid box 0.20 x 0.14 x 0.05 m) on top of the chassis' geoms,
            centred over the axle (kg).
    """
    if not isinstance(robot, RobotModel):
        robot = load_robot(robot)
    spec = _read(robot.spec)
    if wheel_radius_scale != 1.0:
        model = spec.compile()
        r_nom = robot.params.wheel_radius_m
        r_new = r_nom * wheel_radius_scale
        for wheel in robot.wheels:
            body = spec.body(model.body(model.joint(wheel).bodyid[0]).name)
            for geom in body.geoms:
                if geom.type in (mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_CYLINDER):
                    geom.size[0] = geom.size[0] * wheel_radius_scale
            body.pos = [body.pos[0], body.pos[1], body.pos[2] + (r_new - r_nom)]
    if payload_kg > 0.0:
        sx, sy, sz = 0.20, 0.14, 0.05
        model = spec.compile()
        top = _top_of(model, model.body(robot.spec.chassis).id)
        chassis = spec.body(robot.spec.chassis)
        payload = chassis.add_body(name="payload", pos=[0.0, 0.0, top + sz / 2])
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


def wheel_speed_needed(params: RobotParams, speed_mps: float, turn_rate_rad_s: float) -> float:
    """The fastest wheel speed (rad/s) a plan at ``speed_mps`` turning at up to ``turn_rate_rad_s`` asks of the
    robot: (v + |omega| L / 2) / r, the outer wheel of the tightest turn."""
    return (abs(speed_mps) + abs(turn_rate_rad_s) * 0.5 * params.track_width_m) / params.wheel_radius_m


def scenario_robot(scenario: Scenario) -> RobotModel:
    """The scenario's robot, checked (:func:`load_robot`), and checked against the scenario: the plans' wheel
    speeds (``robot.speed`` at ``robot.max_turn_rate``, :func:`wheel_speed_needed`) within the wheel speed
    limit, the footprint within the soft-obstacle zone and the workspace's border margin. Any problem is a
    one-line :class:`~planner.model.scenario.ScenarioError` naming the scenario file and the key."""
    src = scenario.source
    try:
        robot = load_robot(scenario.robot)
    except RobotModelError as exc:
        raise ScenarioError(src, exc.key, str(exc)) from None
    p, car, f = robot.params, scenario.car, robot.spec.file
    need = wheel_speed_needed(p, car.speed, car.max_turn_rate)
    if need > p.wheel_speed_limit_rad_s:
        raise ScenarioError(
            src,
            "robot.speed",
            f"{car.speed:g} m/s turning at up to {car.max_turn_rate:.4g} rad/s needs wheel speeds up to "
            f"{need:.4g} rad/s, beyond the {p.wheel_speed_limit_rad_s:g} rad/s ctrlrange of {f} (wheel radius "
            f"{p.wheel_radius_m:g} m, track {p.track_width_m:g} m): lower robot.speed or robot.max_turn_rate",
        )
    world = scenario.world
    for key, room, what in (
        ("zone.radius", float(world.zone_radius), "the soft-obstacle zone radius"),
        ("robot.model", float(world.border_margin), "the border margin free states keep from the walls"),
    ):
        if p.footprint_radius_m > room:
            raise ScenarioError(
                src,
                key,
                f"the robot's footprint radius {p.footprint_radius_m:.4g} m ({f}) exceeds {what} ({room:g} m): "
                "a plan could drive the robot's body into an obstacle or a wall",
            )
    return robot
