"""The robot as the viewer draws it: the visual geoms of the MuJoCo model the run drove (the scenario's
``[robot] model``, else models/diffdrive.xml) in the chassis frame, at their true size, with a marker and a
heading arrow that stay visible at any zoom; and its parameters as text. The chassis pose itself is a
/world/robot transform on sim_time (see docs/recording.md).

Visual geoms are the robot's non-colliding geoms (contype = conaffinity = 0); a model without any is drawn by
its collision geoms. Boxes, cylinders and spheres are drawn (other shapes are left out; the footprint circle
always shows the robot's reach).
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import rerun as rr

from planner.model.robot import RobotModelSpec
from sim.execution.robot import load_robot, robot_spec
from sim.recording.geometry import Layout, circle
from sim.recording.style import COLORS, Z, ui
from sim.recording.summary import json_text

__all__ = ["log_robot", "log_robot_info"]


@functools.lru_cache(maxsize=8)
def _robot_geometry(robot: RobotModelSpec | None) -> tuple[list, list, list]:
    """Visual geoms of the robot model in the chassis frame (z from the floor): boxes, cylinders, spheres as
    (centre, quaternion xyzw, rgba u8, size) tuples."""
    import mujoco

    checked = load_robot(robot)
    model = robot_spec(checked).compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    chassis = model.body(checked.spec.chassis).id
    c_pos = data.xpos[chassis].copy()
    ours = [g for g in range(model.ngeom) if model.body_rootid[model.geom_bodyid[g]] == chassis]
    visual = [g for g in ours if model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0]
    boxes, cyls, spheres = [], [], []
    for g in visual or ours:
        centre = data.geom_xpos[g] - np.array([c_pos[0], c_pos[1], 0.0])  # chassis frame, z from the floor
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, data.geom_xmat[g])
        quat = [q[1], q[2], q[3], q[0]]  # wxyz -> xyzw
        rgba = (np.asarray(model.geom_rgba[g]) * 255).astype(np.uint8)
        size = model.geom_size[g]
        entry = (centre, quat, rgba, size)
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
            boxes.append(entry)
        elif model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER:
            cyls.append(entry)
        elif model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE:
            spheres.append(entry)
    return boxes, cyls, spheres


def log_robot_info(rec: rr.RecordingStream, robot: RobotModelSpec | None = None) -> None:
    """The robot's model (its name and file) and nominal parameters, as JSON text (static)."""
    checked = load_robot(robot)
    info = {"model": checked.spec.name, "file": checked.spec.file, **dataclasses.asdict(checked.params)}
    rec.log("/info/robot", json_text(info), static=True)


def log_robot(rec: rr.RecordingStream, lay: Layout, robot: RobotModelSpec | None = None) -> None:
    """The robot (``robot``: the scenario's model, None for models/diffdrive.xml) in its chassis frame, on
    sim_time only (it has no pose on the planning timelines)."""

    boxes, cyls, spheres = _robot_geometry(robot)
    if boxes:
        rec.log(
            "/world/robot/geometry/boxes",
            rr.Boxes3D(
                half_sizes=[e[3] for e in boxes],
                centers=[e[0] for e in boxes],
                quaternions=[e[1] for e in boxes],
                colors=[e[2] for e in boxes],
                fill_mode="solid",
            ),
        )
    if cyls:
        rec.log(
            "/world/robot/geometry/wheels",
            rr.Cylinders3D(
                lengths=[2 * e[3][1] for e in cyls],
                radii=[e[3][0] for e in cyls],
                centers=[e[0] for e in cyls],
                quaternions=[e[1] for e in cyls],
                colors=[e[2] for e in cyls],
                fill_mode="solid",
            ),
        )
    if spheres:
        rec.log(
            "/world/robot/geometry/casters",
            rr.Ellipsoids3D(
                half_sizes=[[e[3][0]] * 3 for e in spheres],
                centers=[e[0] for e in spheres],
                colors=[e[2] for e in spheres],
                fill_mode="solid",
            ),
        )
    footprint = load_robot(robot).params.footprint_radius_m
    rec.log(
        "/world/robot/geometry/footprint",
        rr.LineStrips3D([circle(0.0, 0.0, footprint, Z["trail"] + 0.01)], colors=[[255, 255, 255]], radii=0.01),
    )
    zm = Z["marker"] + 0.02
    rec.log(
        "/world/robot/marker",
        rr.Points3D([[0.0, 0.0, zm]], colors=[COLORS["robot"]], radii=ui("robot")),
        rr.Arrows3D(
            origins=[[0.0, 0.0, zm]],
            vectors=[[lay.arrow_length, 0.0, 0.0]],
            colors=[COLORS["robot"]],
            radii=ui("robot_arrow"),
        ),
    )
