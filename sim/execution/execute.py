"""Execute a kinematic Dubins-car plan on the MuJoCo differential-drive robot.

The plan is a sequence of angular velocities ``controls[k]`` (rad/s), each held for
``ts`` seconds, at constant forward speed ``speed`` (m/s), from ``start`` = (x m, y m,
theta rad).  Its continuous reference is the exact arc rollout
theta(t) = theta_k + u_k (t - t_k), position by the exact circular arc (straight
segment for u_k = 0).  After the plan ends the reference keeps driving straight
(u = 0) at ``speed`` for the ``settle_s`` settling time: a Dubins car cannot stop,
and the goal disk is normally entered within a few centimetres of the plan's end.

How a run starts: the robot is placed on the plan's start pose (plus any
``Perturbation`` offset) ALREADY MOVING: chassis linear velocity ``speed`` along its
heading, yaw rate ``controls[0]`` and both wheels spinning at the matching rolling
speeds (v -+ u L/2) / r_true.  A robot started from rest lags ~0.36 m behind the
kinematic plan after 1 s.

Physics runs at 2 ms (implicitfast).  The controller runs at ``control_rate_hz``
(default 100 Hz); between control ticks MuJoCo advances ``mj_step(..., nstep)``
without returning to Python.  At every tick the run records time, chassis pose,
reference pose, position / heading / cross-track errors, commanded and measured
wheel speeds and an actuator-saturation flag.

Modes:
  ``"closed"``: Kanayama tracking law (sim.execution.control) on the sensed chassis pose (``sensing``:
      by default an EKF estimate, commands delayed by its latency; ``Sensing(mode="ideal")``: the true pose),
      with latency compensation: the pose is predicted through the queued commands to the tick the command
      takes effect and compared with that tick's reference (``_predict_through_latency``),
      converted to wheel speed commands with the NOMINAL wheel radius / track width.
  ``"open"``: wheel speed commands from the plan's (speed, u_k) only.

Cost: J_sim = integral of running_cost(chassis xy) dt (trapezoid over control
ticks) from t = 0 until the chassis centre enters the goal disk (entry time linearly
interpolated between ticks), or until plan duration + ``settle_s`` (then
``reached_goal=False``), or until a collision.

Collision: any contact between a robot geom and an obstacle / wall geom, checked
after every control tick (i.e. on the contacts of the last physics step of each
tick), ends the run as a failure; time, chassis position and geom names are reported.

Divergence: a run whose physics blows up ends as a failure, not as numbers. After every control tick the run
checks MuJoCo's instability warnings (NaN, Inf or huge values in qpos, qvel, qacc or ctrl: MuJoCo then resets
the state and would carry on from it) and the chassis pose; on either it stops as ``diverged`` with
``diverge_reason`` (which quantity, at ``diverge_time_s``), keeping the ticks before it, and ``reached_goal``
is False. MuJoCo's warnings never reach the terminal or a ``MUJOCO_LOG.TXT``: the run keeps their text in
``mujoco_warnings``.

Energy: ``energy_j`` = integral over time of max(0, tau_w omega_w) summed over both wheels, tau_w the wheel
actuator's force (N m) and omega_w its joint speed (rad/s) read from MuJoCo after every physics step (2 ms,
rectangle rule): the mechanical work the motors deliver, braking not recovered.

Stall: a slope the motors cannot climb ends the run as a failure, not a silent drift. The run stops as
``stalled`` when, over the last ``STALL_TIME_S`` (1.0 s) of control ticks, the chassis advanced along the path
(its true xy displacement of each tick projected on the reference's heading, summed) less than
``STALL_PROGRESS_FRACTION`` (0.5) of what the reference advanced, while BOTH wheel motors pushed it forward
hard: the weaker wheel's forward torque (tick-end actuator force, min of the two wheels), averaged over the
window, at least ``STALL_TORQUE_FRACTION`` (0.3) of the torque limit. Both at once, on any ground. Up a slope
too steep for the plan's speed both motors sit near their limit (measured, 1 s windows of the plane ramps of
tests/test_terrain_sim.py that stall: 0.46-0.56); a run that lags, oscillates or spins after a bad start
drives its wheels in turn or against each other (examples/short.toml's 200 noisy, offset validate trials:
slow windows <= -0.13, any window <= 0.11) and is not a stall, whatever its error: it fails by missing the
goal instead. ``stall_time_s`` is when the window began (the run ends ``STALL_TIME_S`` later),
``reached_goal`` is False.

Clearance: ``min_clearance_m`` = min over ticks of world.signed_distance(chassis
centre) - robot footprint radius (so it is a lower bound on the true geometric
clearance of the robot's collision geoms to obstacles); ``min_wall_clearance_m`` is
the same w.r.t. the workspace boundary.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from planner.model.dubins import DubinsCar
from planner.model.robot import RobotModelSpec
from sim.execution.arena import ROBOT_PREFIX, arena_spec, obstacle_geom_names
from sim.execution.control import (
    DEFAULT_GAINS,
    KanayamaGains,
    cross_track_error,
    kanayama_control_scalar,
    wheel_speeds_from_twist,
    wrap_angle,
)
from sim.execution.robot import RobotModel, RobotParams, load_robot, nominal_robot_params, robot_params
from sim.execution.sensing import PoseEstimator, Sensing
from sim.execution.sensing import warm_up as warm_up_sensing

RunningCost = Callable[[np.ndarray], np.ndarray]


STALL_TIME_S = 1.0  # s: the stall rule's window (module docstring)
STALL_PROGRESS_FRACTION = 0.5  # along-path advance over the window below this fraction of the reference's ...
STALL_TORQUE_FRACTION = 0.3  # ... while the weaker wheel's mean forward torque is at least this fraction of the limit

MIN_FRICTION_SCALE = 0.01  # the wheels slip but MuJoCo stays stable; far lower is unstable (docs/design/execution.md)
MAX_FRICTION_SCALE = 3.0  # mu = 3: beyond any floor a rubber wheel meets (Perturbation docstring)
MAX_PAYLOAD_FACTOR = 100.0  # payload_kg at most this many times the robot's own mass (Perturbation docstring)
_INSTABILITY = {  # MuJoCo's warnings that the simulation went unstable, and the quantity each names
    mujoco.mjtWarning.mjWARN_BADQPOS: "qpos",
    mujoco.mjtWarning.mjWARN_BADQVEL: "qvel",
    mujoco.mjtWarning.mjWARN_BADQACC: "qacc",
    mujoco.mjtWarning.mjWARN_BADCTRL: "ctrl",
}
_MUJOCO_WARNINGS: list[str] = []  # the messages MuJoCo gave during the current run (_on_mujoco_warning)


@dataclass(frozen=True)
class Perturbation:
    """Deviations of the simulated robot from the nominal model.

    Attributes:
        offset_x_m, offset_y_m: initial chassis position offset from the plan start (m).
        offset_theta_rad: initial heading offset (rad).
        wheel_radius_mismatch: true wheel radius = nominal * (1 + this) (fraction);
            the controller keeps using the nominal radius.
        floor_friction_scale: multiplies the floor's sliding friction (nominal 1.0).
        actuator_noise_rad_s: std of zero-mean Gaussian noise added independently to
            each wheel speed command at every control tick (rad/s).
        rng: generator for the actuator noise; None -> np.random.default_rng(0).
        payload_kg: rigid payload added on top of the chassis (kg).

    Every number must be finite, and within physical bounds (a ValueError names the field otherwise):

    * ``wheel_radius_mismatch`` > -1 (a positive radius; the arena checks that the wheels fit the zone);
    * ``floor_friction_scale`` in [MIN_FRICTION_SCALE, MAX_FRICTION_SCALE] = [0.01, 3]: below, MuJoCo's contact
      solver goes unstable; mu = 3 is beyond any floor a rubber wheel meets (dry concrete is about 1, racing
      slicks under 2), and from 5 MuJoCo's contacts grip the wheels so hard that the run goes wild (measured:
      6 m off the path at 5, upside down at 10);
    * ``payload_kg`` in [0, MAX_PAYLOAD_FACTOR x the robot's mass] = [0, 460 kg]: the motors (2 x 1.2 N m at
      0.065 m) give up well before (measured on smooth-1: 2.5 m off the path at 100 kg, stalled at 460 kg), and
      far above MuJoCo's contacts give way (at 1e20 kg the robot sinks through the floor, at 1e300 kg MuJoCo
      resets an unstable state);
    * ``actuator_noise_rad_s`` in [0, the wheel speed limit] = [0, 45 rad/s]: noise larger than the motors'
      whole range is no longer a perturbation of the commands;
    * ``offset_theta_rad`` in [-pi, pi]: a heading offset beyond half a turn is a smaller one the other way;
      ``offset_x_m`` and ``offset_y_m`` are bounded by the workspace (:func:`start_problem`, checked by
      :func:`execute` and before a command runs).
    """

    offset_x_m: float = 0.0
    offset_y_m: float = 0.0
    offset_theta_rad: float = 0.0
    wheel_radius_mismatch: float = 0.0
    floor_friction_scale: float = 1.0
    actuator_noise_rad_s: float = 0.0
    rng: np.random.Generator | None = None
    payload_kg: float = 0.0

    def __post_init__(self) -> None:
        for name in (
            "offset_x_m",
            "offset_y_m",
            "offset_theta_rad",
            "wheel_radius_mismatch",
            "floor_friction_scale",
            "actuator_noise_rad_s",
            "payload_kg",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise ValueError(f"{name}: expected a finite number, got {value!r}")
        if not self.wheel_radius_mismatch > -1.0:
            raise ValueError(
                f"wheel_radius_mismatch: expected > -1 (the true radius is nominal x (1 + this)), "
                f"got {self.wheel_radius_mismatch}"
            )
        if not self.floor_friction_scale >= MIN_FRICTION_SCALE:
            raise ValueError(
                f"floor_friction_scale: expected >= {MIN_FRICTION_SCALE} (below, MuJoCo's contact "
                f"solver goes unstable), got {self.floor_friction_scale}"
            )
        if not self.floor_friction_scale <= MAX_FRICTION_SCALE:
            raise ValueError(
                f"floor_friction_scale: expected <= {MAX_FRICTION_SCALE:g} (mu = {MAX_FRICTION_SCALE:g} is beyond any "
                f"floor), got {self.floor_friction_scale:g}"
            )
        for name in ("actuator_noise_rad_s", "payload_kg"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: expected >= 0, got {getattr(self, name)}")
        robot = nominal_robot_params()
        heaviest = round(MAX_PAYLOAD_FACTOR * robot.mass_kg, 6)  # 460 kg, not 459.99999999999994
        if self.payload_kg > heaviest:
            raise ValueError(
                f"payload_kg: expected <= {heaviest:g} kg ({MAX_PAYLOAD_FACTOR:g} x the robot's {robot.mass_kg:g} "
                f"kg), got {self.payload_kg:g}"
            )
        if self.actuator_noise_rad_s > robot.wheel_speed_limit_rad_s:
            raise ValueError(
                f"actuator_noise_rad_s: expected <= {robot.wheel_speed_limit_rad_s:g} rad/s (the wheel speed "
                f"limit), got {self.actuator_noise_rad_s:g}"
            )
        if abs(self.offset_theta_rad) > math.pi:
            raise ValueError(f"offset_theta_rad: expected within [-pi, pi], got {self.offset_theta_rad:g}")
        if self.rng is not None and not isinstance(self.rng, np.random.Generator):
            raise ValueError(f"rng: expected a numpy.random.Generator or None, got {type(self.rng).__name__}")


def start_problem(world: Any, start: Sequence[float], perturbation: Perturbation | None) -> str | None:
    """Why the robot cannot start at ``start`` (x m, y m, theta rad) moved by the perturbation's offsets (one
    phrase naming offset_x_m / offset_y_m), or None: the offset start must lie inside the workspace."""
    if perturbation is None:
        return None
    x, y = float(start[0]) + perturbation.offset_x_m, float(start[1]) + perturbation.offset_y_m
    if not world.workspace.contains_xy(x, y):
        return (
            f"offset_x_m/offset_y_m: the robot would start at ({x:g}, {y:g}), outside the workspace "
            f"{world.workspace.extent}"
        )
    return None


@dataclass(frozen=True)
class CollisionEvent:
    """First robot-obstacle/wall contact: time (s), chassis position (m), geom names."""

    time_s: float
    position_m: tuple[float, float]
    geom_name: str
    robot_geom_name: str


@dataclass
class SimResult:
    """Outcome and per-tick log of one execution (arrays have one row per tick)."""

    mode: str
    reached_goal: bool
    collided: bool
    collision: CollisionEvent | None
    goal_time_s: float | None
    cost: float  # J_sim (cost units = integral of cost/s over s)
    sim_time_s: float
    wall_time_s: float  # model build + simulation loop
    real_time_factor: float  # sim_time_s / wall_time_s
    plan_duration_s: float
    control_rate_hz: float
    time_s: np.ndarray = field(repr=False)  # (N,)
    pose: np.ndarray = field(repr=False)  # (N, 3) chassis x m, y m, theta rad
    ref_pose: np.ndarray = field(repr=False)  # (N, 3)
    position_error_m: np.ndarray = field(repr=False)  # (N,)
    heading_error_rad: np.ndarray = field(repr=False)  # (N,) wrap(theta - theta_ref)
    cross_track_error_m: np.ndarray = field(repr=False)  # (N,) + = left of the reference
    wheel_cmd_rad_s: np.ndarray = field(repr=False)  # (N, 2) left, right (0 on last tick)
    wheel_meas_rad_s: np.ndarray = field(repr=False)  # (N, 2) left, right
    saturated: np.ndarray = field(repr=False)  # (N,) bool, during the interval after the tick
    max_position_error_m: float = 0.0
    rms_position_error_m: float = 0.0
    final_position_error_m: float = 0.0
    max_heading_error_rad: float = 0.0
    max_cross_track_error_m: float = 0.0
    min_clearance_m: float = math.inf
    min_wall_clearance_m: float = math.inf
    saturation_fraction: float = 0.0
    energy_j: float = 0.0  # mechanical energy the wheel motors delivered (J, module docstring)
    stalled: bool = False  # the run stopped on a stall (module docstring)
    stall_time_s: float | None = None  # when the stall window began (s)
    diverged: bool = False  # the run stopped because the physics blew up (module docstring)
    diverge_time_s: float | None = None  # the tick at which it was seen (s)
    diverge_reason: str | None = None  # what blew up, one phrase
    mujoco_warnings: list[str] = field(default_factory=list)  # MuJoCo's messages during the run (distinct)
    plan_cost: float | None = None  # J of the executed plan (cost units), when the caller knows it
    sensing: str = "ideal"  # Sensing.mode of the run
    est_pose: np.ndarray | None = field(default=None, repr=False)  # (N, 3) the pose the controller read
    est_cov: np.ndarray | None = field(default=None, repr=False)  # (N, 3, 3) EKF pose covariance (None: ideal)
    estimation_error_m: np.ndarray | None = field(default=None, repr=False)  # (N,) |est xy - true xy|
    max_estimation_error_m: float = 0.0
    rms_estimation_error_m: float = 0.0
    fixes_used: int = 0
    fixes_lost: int = 0

    def summary(self) -> str:
        """One-line human-readable summary."""
        col = f" COLLISION t={self.collision.time_s:.2f}s with {self.collision.geom_name}" if self.collision else ""
        col += f" STALL t={self.stall_time_s:.2f}s" if self.stalled else ""
        col += f" DIVERGED t={self.diverge_time_s:.2f}s: {self.diverge_reason}" if self.diverged else ""
        return (
            f"{self.mode}: goal={self.reached_goal} err max/rms/final="
            f"{self.max_position_error_m:.4f}/{self.rms_position_error_m:.4f}/"
            f"{self.final_position_error_m:.4f} m heading max={self.max_heading_error_rad:.4f} rad "
            f"est err max/rms={self.max_estimation_error_m:.4f}/{self.rms_estimation_error_m:.4f} m ({self.sensing}) "
            f"clear={self.min_clearance_m:.3f} m J={self.cost:.3f} E={self.energy_j:.2f}J sim={self.sim_time_s:.2f}s "
            f"wall={self.wall_time_s:.3f}s RTF={self.real_time_factor:.0f}x "
            f"sat={self.saturation_fraction:.3f}{col}"
        )


def reference_rollout(
    start: Sequence[float],
    controls: Sequence[float] | np.ndarray,
    ts: float,
    speed: float,
    times_s: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Exact arc rollout of a Dubins plan at arbitrary times (vectorised).

    Args:
        start: (x m, y m, theta rad) at t = 0.
        controls: angular velocities u_k (rad/s), u_k held on [k ts, (k+1) ts).
        ts: control period (s).
        speed: forward speed (m/s).
        times_s: query times (s), >= 0; beyond the plan end u = 0 (straight).

    Returns:
        x (m), y (m), theta (rad, unwrapped), v (m/s), omega (rad/s) at ``times_s``.
    """
    u = np.asarray(controls, dtype=float).ravel()
    t = np.asarray(times_s, dtype=float)
    # The reference is the planning model's own exact rollout; its bound is checked by the caller.
    car = DubinsCar(speed=float(speed), max_turn_rate=math.inf, ts=float(ts))
    poses = car.pose_at(start, u, t)
    k = np.floor(t / ts).astype(int)
    u_t = np.where((k >= 0) & (k < u.size), u[np.clip(k, 0, max(u.size - 1, 0))] if u.size else 0.0, 0.0)
    x, y, theta = poses[:, 0], poses[:, 1], poses[:, 2]
    return x, y, theta, np.full_like(t, float(speed)), u_t


def plan_cost(
    running_cost: RunningCost,
    start: Sequence[float],
    controls: Sequence[float] | np.ndarray,
    ts: float,
    speed: float,
    *,
    goal: Sequence[float] | None = None,
    goal_radius: float = 0.0,
    dt_s: float = 1e-3,
) -> tuple[float, float]:
    """Integral of running_cost along the kinematic reference (trapezoid, step dt_s).

    Integrates from t = 0 to the first entry of the goal disk (linear interpolation)
    or to the plan end if ``goal`` is None / not reached.  Returns (cost, end time s).
    """
    duration = len(controls) * ts
    n = int(math.ceil(duration / dt_s))
    t = np.linspace(0.0, n * dt_s, n + 1)
    x, y, _, _, _ = reference_rollout(start, controls, ts, speed, t)
    pts = np.column_stack([x, y])
    t_end_idx = n
    if goal is not None:
        dist = np.hypot(x - goal[0], y - goal[1])
        inside = np.nonzero(dist <= goal_radius)[0]
        if inside.size:
            t_end_idx = int(inside[0])
    return _integrate_until(running_cost, t, pts, t_end_idx, goal, goal_radius)


def _integrate_until(
    running_cost: RunningCost,
    t: np.ndarray,
    pts: np.ndarray,
    end_idx: int,
    goal: Sequence[float] | None,
    goal_radius: float,
) -> tuple[float, float]:
    """Trapezoid of running_cost over pts[:end_idx+1]; if pts[end_idx] is inside the
    goal disk, the last interval is cut at the interpolated entry time."""
    t = t[: end_idx + 1]
    pts = pts[: end_idx + 1]
    if goal is not None and end_idx > 0:
        d1 = math.hypot(pts[-1, 0] - goal[0], pts[-1, 1] - goal[1])
        if d1 <= goal_radius:
            d0 = math.hypot(pts[-2, 0] - goal[0], pts[-2, 1] - goal[1])
            frac = (d0 - goal_radius) / (d0 - d1) if d0 > d1 else 1.0
            frac = min(max(frac, 0.0), 1.0)
            t = t.copy()
            pts = pts.copy()
            t[-1] = t[-2] + frac * (t[-1] - t[-2])
            pts[-1] = pts[-2] + frac * (pts[-1] - pts[-2])
    if t.size < 2:
        return 0.0, float(t[-1]) if t.size else 0.0
    c = np.asarray(running_cost(pts), dtype=float)
    return float(np.sum(0.5 * (c[1:] + c[:-1]) * np.diff(t))), float(t[-1])


def _yaw(qw: float, qx: float, qy: float, qz: float) -> float:
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


# A run in four steps, each a function below: set up (arena, reference, initial state), then every control
# tick measure the chassis, stop on a collision / the goal / the end, and step with the next wheel command;
# finally the measured log becomes a SimResult.


@dataclass
class _Robot:
    """The compiled arena and the indices a run reads and writes every tick."""

    model: mujoco.MjModel
    data: mujoco.MjData
    true_params: RobotParams  # the simulated (possibly perturbed) robot
    nominal: RobotParams  # what the controller believes
    qpos_adr: int  # the free root joint's qpos (x, y, z, quaternion)
    qvel_adr: int
    wheel_dofs: tuple[int, int]  # left, right
    actuators: tuple[int, int]  # left, right
    wheels: tuple[str, str]  # the wheel joints' names in the robot model (left, right)
    obstacle_mask: np.ndarray  # (ngeom,) True for obstacle and wall geoms
    substeps: int  # physics steps per control tick
    tick_s: float  # control period (s)
    energy_j: float = 0.0  # wheel motors' positive mechanical work so far (J)


def _set_up_robot(
    world: Any, pert: Perturbation, control_rate_hz: float, terrain: Any = None, robot: RobotModel | None = None
) -> _Robot:
    """Assemble and compile the arena with the (perturbed) robot; find the handles the loop needs."""
    robot = robot or load_robot()
    spec = arena_spec(
        world,
        floor_friction_scale=pert.floor_friction_scale,
        wheel_radius_scale=1.0 + pert.wheel_radius_mismatch,
        payload_kg=pert.payload_kg,
        terrain=terrain,
        robot=robot,
    )
    model = spec.compile()
    dt = float(model.opt.timestep)
    substeps = int(round(1.0 / (control_rate_hz * dt)))
    if substeps < 1 or abs(substeps * dt * control_rate_hz - 1.0) > 1e-9:
        raise ValueError(f"1/control_rate_hz = {1.0 / control_rate_hz} s is not a multiple of {dt} s")
    root = model.joint(int(model.body(ROBOT_PREFIX + robot.spec.chassis).jntadr[0]))  # the chassis' free joint
    mask = np.zeros(model.ngeom, dtype=bool)
    for name in obstacle_geom_names(world):
        mask[model.geom(name).id] = True
    return _Robot(
        model=model,
        data=mujoco.MjData(model),
        true_params=robot_params(model, ROBOT_PREFIX, robot),
        nominal=robot.params,
        qpos_adr=int(root.qposadr[0]),
        qvel_adr=int(root.dofadr[0]),
        wheel_dofs=tuple(int(model.joint(ROBOT_PREFIX + w).dofadr[0]) for w in robot.wheels),
        actuators=tuple(model.actuator(ROBOT_PREFIX + a).id for a in robot.actuators),
        wheels=robot.wheels,
        obstacle_mask=mask,
        substeps=substeps,
        tick_s=substeps * dt,
    )


@dataclass
class _Reference:
    """The plan's continuous kinematic reference at every control tick, plus its feed-forward wheel speeds
    (nominal kinematics). Python lists as well as arrays: the loop reads one scalar per tick."""

    times: np.ndarray
    pose: np.ndarray  # (N, 3)
    pose_rows: list[list[float]]
    v: list[float]
    omega: list[float]
    ff: list[tuple[float, float]]  # (left, right) rad/s

    @classmethod
    def at_ticks(
        cls, start: Sequence[float], u: np.ndarray, ts: float, speed: float, robot: _Robot, settle_s: float
    ) -> _Reference:
        n_ticks = int(math.ceil((u.size * ts + settle_s) / robot.tick_s - 1e-9))
        times = np.arange(n_ticks + 1) * robot.tick_s
        x, y, theta, v, omega = reference_rollout(start, u, ts, speed, times)
        left, right = wheel_speeds_from_twist(v, omega, robot.nominal.wheel_radius_m, robot.nominal.track_width_m)
        pose = np.column_stack([x, y, theta])
        return cls(
            times,
            pose,
            pose.tolist(),
            v.tolist(),
            omega.tolist(),
            list(zip(left.tolist(), right.tolist(), strict=True)),
        )


def _place_at_start(
    robot: _Robot, start: Sequence[float], speed: float, u0: float, pert: Perturbation, terrain: Any = None
) -> None:
    """Put the chassis on the (offset) start pose, already moving with the plan's v and u_0, wheels rolling;
    on a terrain, tilted to the ground's normal and at the wheel radius above the ground along it."""
    data, qa, va = robot.data, robot.qpos_adr, robot.qvel_adr
    x0 = float(start[0]) + pert.offset_x_m
    y0 = float(start[1]) + pert.offset_y_m
    th0 = float(start[2]) + pert.offset_theta_rad
    if terrain is None:
        data.qpos[qa : qa + 7] = [x0, y0, robot.nominal.wheel_radius_m, math.cos(th0 / 2), 0.0, 0.0, math.sin(th0 / 2)]
        data.qvel[va : va + 6] = [speed * math.cos(th0), speed * math.sin(th0), 0.0, 0.0, 0.0, u0]
    else:
        gx, gy = terrain.gradient(x0, y0)
        normal = np.array([-gx, -gy, 1.0]) / math.sqrt(gx * gx + gy * gy + 1.0)
        ahead = np.array([math.cos(th0), math.sin(th0), 0.0])
        ahead -= (ahead @ normal) * normal
        ahead /= np.linalg.norm(ahead)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, np.column_stack([ahead, np.cross(normal, ahead), normal]).ravel())
        centre = np.array([x0, y0, terrain.height(x0, y0)]) + robot.true_params.wheel_radius_m * normal
        data.qpos[qa : qa + 7] = [*centre.tolist(), *quat.tolist()]
        data.qvel[va : va + 6] = [*(speed * ahead).tolist(), 0.0, 0.0, u0]
    wheels = wheel_speeds_from_twist(speed, u0, robot.true_params.wheel_radius_m, robot.true_params.track_width_m)
    for dof, act, w in zip(robot.wheel_dofs, robot.actuators, wheels, strict=True):
        data.qvel[dof] = w
        data.ctrl[act] = w
    mujoco.mj_forward(robot.model, data)


def _measure(robot: _Robot) -> tuple[float, float, float, float, float]:
    """Chassis x (m), y (m), yaw (rad) and measured left / right wheel speeds (rad/s)."""
    qa = robot.qpos_adr
    x, y, _z, qw, qx, qy, qz = robot.data.qpos[qa : qa + 7].tolist()
    qvel = robot.data.qvel
    return x, y, _yaw(qw, qx, qy, qz), float(qvel[robot.wheel_dofs[0]]), float(qvel[robot.wheel_dofs[1]])


def _first_collision(robot: _Robot, time_s: float, x: float, y: float) -> CollisionEvent | None:
    """The first contact of a robot geom with an obstacle or wall geom in the last physics step, if any."""
    data = robot.data
    if not data.ncon:
        return None
    geoms = data.contact.geom[: data.ncon]
    hit = robot.obstacle_mask[geoms]
    if not hit.any():
        return None
    row = int(np.nonzero(hit.any(axis=1))[0][0])
    g_obs, g_rob = geoms[row] if hit[row, 0] else geoms[row, ::-1]
    return CollisionEvent(
        time_s=time_s,
        position_m=(x, y),
        geom_name=robot.model.geom(int(g_obs)).name,
        robot_geom_name=robot.model.geom(int(g_rob)).name,
    )


def _on_mujoco_warning(message: str) -> None:
    """MuJoCo's warning handler while this module runs: keep the text for the run, print and log nothing."""
    message = message.strip()
    if message not in _MUJOCO_WARNINGS and len(_MUJOCO_WARNINGS) < 10:
        _MUJOCO_WARNINGS.append(message)


def _divergence(robot: _Robot, x: float, y: float, th: float) -> str | None:
    """Why the physics of this tick cannot be trusted (one phrase), or None (module docstring)."""
    counts = robot.data.warning.number
    for kind, name in _INSTABILITY.items():
        if counts[kind] > 0:
            return (
                f"MuJoCo found NaN, Inf or huge values in {name} (index {int(robot.data.warning.lastinfo[kind])}) "
                "and reset the unstable simulation"
            )
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(th)):
        return "the chassis pose is not finite"
    return None


def _stall_sums(robot: _Robot, ref: _Reference, i: int, x: float, y: float, prev: np.ndarray, sums: list) -> None:
    """Append tick i's running sums of the stall rule (module docstring) to ``sums`` = [along, ref, drive]: the
    chassis' advance along the reference heading (m), the reference's advance (m), the weaker wheel's forward
    torque as a fraction of the limit."""
    along, ref_adv, drive = sums
    rth = ref.pose_rows[i][2]
    along.append(along[-1] + (x - float(prev[0])) * math.cos(rth) + (y - float(prev[1])) * math.sin(rth))
    ref_adv.append(ref_adv[-1] + ref.v[i - 1] * robot.tick_s)
    force, (a_l, a_r) = robot.data.actuator_force, robot.actuators
    drive.append(drive[-1] + min(force[a_l], force[a_r]) / robot.true_params.torque_limit_nm)


def _stalled(sums: list, i: int, window: int) -> bool:
    """Whether the window of ticks (i - window, i] is a stall: little progress while both wheels push hard."""
    along, ref_adv, drive = sums
    j = i - window
    slow = along[i] - along[j] < STALL_PROGRESS_FRACTION * (ref_adv[i] - ref_adv[j])
    return slow and drive[i] - drive[j] >= STALL_TORQUE_FRACTION * window


def _wheel_command(
    closed: bool, ref: _Reference, i: int, x: float, y: float, th: float, gains: KanayamaGains, nominal: RobotParams
) -> tuple[float, float]:
    """Wheel speed commands (rad/s) for tick i: the Kanayama law on the measured pose, or the feed-forward.

    A closed-loop command beyond the wheel speed limit keeps the feed-forward (the plan's own wheel speeds,
    within the limit for a drivable plan) and scales the feedback correction by the largest factor in
    [0, 1] that brings both wheels to the limit. Why: clipping each wheel alone (what the actuator does)
    turns the correction into a different one, and from a large error the clipped loop winds up into a
    growing heading oscillation and loses the path; scaling the whole command keeps its curvature but slows
    the robot, which then lags (measured: docs/design/saturation.md)."""
    if not closed:
        return ref.ff[i]
    rx, ry, rth = ref.pose_rows[i]
    v_c, w_c = kanayama_control_scalar(rx, ry, rth, ref.v[i], ref.omega[i], x, y, th, gains)
    half = 0.5 * nominal.track_width_m * w_c
    c_l, c_r = (v_c - half) / nominal.wheel_radius_m, (v_c + half) / nominal.wheel_radius_m
    lim = nominal.wheel_speed_limit_rad_s
    if abs(c_l) <= lim and abs(c_r) <= lim:
        return c_l, c_r
    f_l, f_r = ref.ff[i]
    k = 1.0
    for c, f in ((c_l, f_l), (c_r, f_r)):
        if abs(c) > lim and c != f:  # f + k (c - f) reaches the limit on c's side
            k = min(k, max(0.0, (math.copysign(lim, c) - f) / (c - f)))
    return f_l + k * (c_l - f_l), f_r + k * (c_r - f_r)


def _predict_through_latency(
    x: float, y: float, th: float, queued: Sequence[tuple[float, float]], nominal: RobotParams, tick_s: float
) -> tuple[float, float, float]:
    """The pose (x m, y m, theta rad) at the tick the command computed now takes effect: the sensed pose
    propagated with the nominal unicycle model through the wheel commands still queued in the latency FIFO
    (oldest first, each held one control tick, clipped to the wheel speed limit as the actuator clips them).

    Why: with a latency of L ticks the command computed from the pose of tick i acts from tick i + L, when
    the robot has moved on by the queued commands; a tracking law fed the old pose reacts L ticks late, which
    with the stiff Kanayama gains and wheel saturation throws a large initial error into a growing limit cycle.
    Predicting over the known queue (a Smith predictor) removes the delay from the loop up to the model error
    (actuator lag, slip, noise); the caller compares this pose with the reference of tick i + L."""
    r, b, lim = nominal.wheel_radius_m, nominal.track_width_m, nominal.wheel_speed_limit_rad_s
    for c_l, c_r in queued:
        c_l, c_r = min(max(c_l, -lim), lim), min(max(c_r, -lim), lim)
        ds = 0.5 * r * (c_l + c_r) * tick_s
        dth = r * (c_r - c_l) / b * tick_s
        x += ds * math.cos(th + 0.5 * dth)  # midpoint rule: error O(dth^2 ds), < 1e-5 m per tick here
        y += ds * math.sin(th + 0.5 * dth)
        th += dth
    return x, y, th


def _step_with(robot: _Robot, c_l: float, c_r: float) -> bool:
    """Apply the wheel commands for one control tick; True if the actuators saturated (a command at or beyond
    the speed limit, or the torque limit)."""
    ctrl, force = robot.data.ctrl, robot.data.actuator_force
    a_l, a_r = robot.actuators
    ctrl[a_l], ctrl[a_r] = c_l, c_r
    model, data, dt = robot.model, robot.data, float(robot.model.opt.timestep)
    d_l, d_r = robot.wheel_dofs
    qvel = data.qvel
    for _ in range(robot.substeps):  # one step at a time (the same states as mj_step(..., nstep)): the energy
        mujoco.mj_step(model, data)
        robot.energy_j += dt * (max(0.0, force[a_l] * qvel[d_l]) + max(0.0, force[a_r] * qvel[d_r]))
    lim = robot.true_params.wheel_speed_limit_rad_s
    force_lim = 0.999 * robot.true_params.torque_limit_nm
    return abs(c_l) >= lim or abs(c_r) >= lim or abs(force[a_l]) >= force_lim or abs(force[a_r]) >= force_lim


def execute(
    world: Any,
    running_cost: RunningCost,
    start: Sequence[float],
    controls: Sequence[float] | np.ndarray,
    ts: float,
    speed: float,
    *,
    goal: Sequence[float],
    goal_radius: float,
    mode: str = "closed",
    control_rate_hz: float = 100.0,
    settle_s: float = 2.0,
    perturbation: Perturbation | None = None,
    gains: KanayamaGains = DEFAULT_GAINS,
    terrain: Any = None,
    sensing: Sensing | None = None,
    robot: RobotModel | RobotModelSpec | None = None,
) -> SimResult:
    """Run a plan on the MuJoCo robot and accumulate its cost (see module docstring).

    Args:
        world: planning world (workspace, obstacles, zone_radius, signed_distance).
        running_cost: cost per second at points (N, 2) -> (N,).
        start: plan start pose (x m, y m, theta rad).
        controls: angular velocities u_k (rad/s), each held for ``ts`` s.
        ts: control period of the plan (s).
        speed: constant forward speed of the plan (m/s).
        goal: goal centre (x m, y m); goal_radius: goal disk radius (m).
        mode: "closed" (Kanayama tracking) or "open" (feed-forward wheel speeds).
        control_rate_hz: controller rate (Hz); 1 / rate must be a multiple of 2 ms.
        settle_s: simulated time allowed after the plan's end (s).
        perturbation: optional model / initial-state deviations.
        gains: Kanayama gains (closed loop only).
        terrain: None (flat floor) or a planner.model.terrain.Terrain: the ground is its heightfield and the
            robot starts on it (sim.execution.arena).
        sensing: how the controller knows the pose (sim.execution.sensing); None -> Sensing() (an EKF on
            encoders, gyro and RTK fixes, with latency); Sensing(mode="ideal") reads the true pose.
        robot: the robot model (sim.execution.robot.load_robot, or its spec); None -> models/diffdrive.xml.
    """
    if sensing is None or not sensing.ideal:
        warm_up_sensing()  # compile or load the EKF's compiled functions before the clock starts (once)
    wall0 = time.perf_counter()
    if mode not in ("closed", "open"):
        raise ValueError(f"mode must be 'closed' or 'open', got {mode!r}")
    pert = perturbation or Perturbation()
    problem = start_problem(world, start, pert)
    if problem:
        raise ValueError(problem)
    u_plan = np.asarray(controls, dtype=float).ravel()
    mujoco.set_mju_user_warning(_on_mujoco_warning)  # MuJoCo's warnings go to the run, not the terminal
    _MUJOCO_WARNINGS.clear()

    # set up
    robot = _set_up_robot(
        world, pert, control_rate_hz, terrain, robot if isinstance(robot, RobotModel) else load_robot(robot)
    )
    ref = _Reference.at_ticks(start, u_plan, ts, speed, robot, settle_s)
    _place_at_start(robot, start, speed, float(u_plan[0]) if u_plan.size else 0.0, pert, terrain)
    n_ticks = ref.times.size - 1
    noise = None
    if pert.actuator_noise_rad_s > 0.0:
        rng = pert.rng if pert.rng is not None else np.random.default_rng(0)
        noise = (rng.standard_normal((n_ticks + 1, 2)) * pert.actuator_noise_rad_s).tolist()

    sense = sensing if sensing is not None else Sensing()
    estimator = (
        None
        if sense.ideal
        else PoseEstimator(sense, robot.model, robot.data, robot.nominal, robot.tick_s, wheel_joints=robot.wheels)
    )
    est = None if estimator is None else np.zeros((n_ticks + 1, 3))
    delayed = deque(ref.ff[: min(sense.latency_ticks(robot.tick_s), n_ticks + 1)]) if mode == "closed" else None

    pose = np.zeros((n_ticks + 1, 3))
    cmd = np.zeros((n_ticks + 1, 2))
    meas = np.zeros((n_ticks + 1, 2))
    sat = np.zeros(n_ticks + 1, dtype=bool)
    gx, gy, gr2 = float(goal[0]), float(goal[1]), float(goal_radius) ** 2
    closed = mode == "closed"
    reached = False
    collision: CollisionEvent | None = None
    stall_time = None  # the stall window's start (s)
    diverged: tuple[float, str] | None = None  # (time s, reason) of a run whose physics blew up
    energy_at_tick = 0.0  # the energy before the last tick's physics (kept when that tick diverged)
    window = max(1, round(STALL_TIME_S / robot.tick_s))  # control ticks in the stall window
    sums: list = [[0.0], [0.0], [0.0]]  # the stall rule's running sums (_stall_sums)
    last = n_ticks
    for i in range(n_ticks + 1):
        # measure
        x, y, th, meas[i, 0], meas[i, 1] = _measure(robot)
        pose[i] = x, y, th
        if estimator is not None:  # the controller reads the estimate; the errors below stay on the truth
            est[i] = ex, ey, eth = estimator.step(i, x, y, th)
        # stop: diverged physics, a collision in the last tick, the goal disk, or the end of the plan plus settling
        if i > 0:
            reason = _divergence(robot, x, y, th)
            if reason is not None:  # the run ends with the ticks before this one
                diverged, last, robot.energy_j = (i * robot.tick_s, reason), i - 1, energy_at_tick
                break
            collision = _first_collision(robot, i * robot.tick_s, x, y)
            if collision is not None:
                last = i
                break
        if (x - gx) ** 2 + (y - gy) ** 2 <= gr2:
            reached, last = True, i
            break
        if i > 0:
            _stall_sums(robot, ref, i, x, y, pose[i - 1], sums)
            if i >= window and _stalled(sums, i, window):
                stall_time, last = (i - window) * robot.tick_s, i
                break
        if i == n_ticks:
            break
        # step with control
        cx, cy, cth = (x, y, th) if estimator is None else (ex, ey, eth)  # the pose the controller reads
        j = i
        if delayed:  # latency compensation: the pose and the reference at the tick this command takes effect
            cx, cy, cth = _predict_through_latency(cx, cy, cth, delayed, robot.nominal, robot.tick_s)
            j = min(i + len(delayed), n_ticks)
        c_l, c_r = _wheel_command(closed, ref, j, cx, cy, cth, gains, robot.nominal)
        if delayed:  # latency: apply the command computed latency_ticks ago (the feed-forward before that)
            delayed.append((c_l, c_r))
            c_l, c_r = delayed.popleft()
        if noise is not None:
            c_l += noise[i][0]
            c_r += noise[i][1]
        cmd[i] = c_l, c_r
        energy_at_tick = robot.energy_j
        sat[i] = _step_with(robot, c_l, c_r)

    n = last + 1
    run = _result(
        world,
        running_cost,
        mode,
        ref,
        robot,
        pose[:n],
        cmd[:n],
        meas[:n],
        sat[:n],
        reached,
        collision,
        goal,
        goal_radius,
        u_plan.size * ts,
        control_rate_hz,
        wall0,
        stall_time_s=stall_time,
    )
    if diverged is not None:
        run.diverged, (run.diverge_time_s, run.diverge_reason) = True, diverged
    run.mujoco_warnings = list(_MUJOCO_WARNINGS)
    return _with_estimate(run, sense, estimator, None if est is None else est[:n])


def _with_estimate(
    run: SimResult, sense: Sensing, estimator: PoseEstimator | None, est: np.ndarray | None
) -> SimResult:
    """The run with the pose the controller read and its error against the truth (0 in ideal mode)."""
    run.sensing = sense.mode
    if estimator is None:
        run.est_pose = run.pose.copy()
        run.estimation_error_m = np.zeros(len(run.pose))
        return run
    run.est_pose = est
    run.est_cov = np.asarray(estimator.cov[: len(est)])
    err = np.hypot(est[:, 0] - run.pose[:, 0], est[:, 1] - run.pose[:, 1])
    run.estimation_error_m = err
    run.max_estimation_error_m = float(err.max())
    run.rms_estimation_error_m = float(np.sqrt(np.mean(err**2)))
    run.fixes_used, run.fixes_lost = estimator.fixes_used, estimator.fixes_lost
    return run


def _result(
    world: Any,
    running_cost: RunningCost,
    mode: str,
    ref: _Reference,
    robot: _Robot,
    pose: np.ndarray,
    cmd: np.ndarray,
    meas: np.ndarray,
    sat: np.ndarray,
    reached: bool,
    collision: CollisionEvent | None,
    goal: Sequence[float],
    goal_radius: float,
    plan_duration: float,
    control_rate_hz: float,
    wall0: float,
    stall_time_s: float | None = None,
) -> SimResult:
    """Errors, J_sim and clearances from the per-tick log of the first len(pose) ticks."""
    n = len(pose)
    t = ref.times[:n]
    rp = ref.pose[:n]
    pos_err = np.hypot(pose[:, 0] - rp[:, 0], pose[:, 1] - rp[:, 1])
    head_err = wrap_angle(pose[:, 2] - rp[:, 2])
    xte = cross_track_error(rp[:, 0], rp[:, 1], rp[:, 2], pose[:, 0], pose[:, 1])
    cost, t_end = _integrate_until(running_cost, t, pose[:, :2], n - 1, goal if reached else None, goal_radius)
    footprint = robot.true_params.footprint_radius_m
    sd = np.asarray(world.signed_distance(pose[:, :2]), dtype=float)
    ws = world.workspace
    wall_d = np.minimum.reduce([pose[:, 0] - ws.xmin, ws.xmax - pose[:, 0], pose[:, 1] - ws.ymin, ws.ymax - pose[:, 1]])
    wall_time = time.perf_counter() - wall0
    sim_time = float(t_end) if reached else float(t[-1])
    return SimResult(
        mode=mode,
        reached_goal=reached,
        collided=collision is not None,
        collision=collision,
        goal_time_s=float(t_end) if reached else None,
        cost=cost,
        sim_time_s=sim_time,
        wall_time_s=wall_time,
        real_time_factor=sim_time / wall_time if wall_time > 0 else math.inf,
        plan_duration_s=plan_duration,
        control_rate_hz=control_rate_hz,
        time_s=t,
        pose=pose,
        ref_pose=rp,
        position_error_m=pos_err,
        heading_error_rad=head_err,
        cross_track_error_m=xte,
        wheel_cmd_rad_s=cmd,
        wheel_meas_rad_s=meas,
        saturated=sat,
        max_position_error_m=float(pos_err.max()),
        rms_position_error_m=float(np.sqrt(np.mean(pos_err**2))),
        final_position_error_m=float(pos_err[-1]),
        max_heading_error_rad=float(np.abs(head_err).max()),
        max_cross_track_error_m=float(np.abs(xte).max()),
        min_clearance_m=float(sd.min() - footprint) if sd.size else math.inf,
        min_wall_clearance_m=float(wall_d.min() - footprint),
        saturation_fraction=float(sat[:-1].mean()) if n > 1 else 0.0,
        energy_j=robot.energy_j,
        stalled=stall_time_s is not None,
        stall_time_s=stall_time_s,
    )
