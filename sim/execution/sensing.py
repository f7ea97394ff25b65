"""The robot senses its own pose: simulated wheel encoders, a yaw gyro and absolute position fixes, fused by an
extended Kalman filter that the tracking controller reads instead of the truth.

Sensors, simulated every control tick from MuJoCo's true state:
  * wheel encoders: the true wheel hinge angle in counts, ``round(angle cpr / 2 pi + N(0, noise^2))``;
  * a yaw gyro: the mean true yaw rate over the last tick (what a high-rate IMU averaged to the control rate
    gives) + a constant bias + white noise;
  * position fixes: the true chassis (x, y) + N(0, fix_noise^2) per axis, at ``fix_rate_hz``, each lost with
    probability ``fix_dropout``.

The filter's state is (x m, y m, theta rad, b rad/s, k, q s^2/m): the unicycle pose plus the gyro bias b, the
odometry scale error k (distance rolled = encoder distance at the nominal radius x (1 + k)) and the sideslip
coefficient q (in a turn the robot skids outwards by the angle q v omega: MuJoCo's robot, 0.006 s^2/m, i.e. 2 cm
per m rolled at 2 m/s and 1.6 rad/s, measured). All three are constant errors that
a pose-only filter cannot be consistent with (its error grows as b t or k s while white noise grows as sqrt(t)):
MuJoCo's soft contact alone makes the robot roll 0.27 % short of the nominal radius, i.e. 12 cm of along-track
drift over 44 m, which a pose-only filter with 5 Hz fixes turned into a steady 4 cm lag. Prediction: distance from
the mean encoder increment x (1 + k), heading increment from the gyro minus b, midpoint integration. Update: the
position fix, when one arrives. Only (x, y, theta) are reported.

Defaults, a small field robot (the sources are datasheet classes, not one unit's measurements):
  * encoder_cpr = 4096: a 1024-line incremental quadrature encoder (e.g. the US Digital E6 / CUI AMT10 class,
    256-2048 lines) decoded x4, on the wheel shaft; encoder_noise_counts = 0.5 (edge jitter, miscounts).
  * gyro_noise_rad_s = 0.0025: Bosch BMI088 gyro noise density 0.014 deg/s/sqrt(Hz) x sqrt(100 Hz) = 0.14 deg/s
    per 100 Hz sample (the TDK ICM-42688 class is 0.0028 deg/s/sqrt(Hz), five times quieter).
  * gyro_bias_rad_s = 0.001 (0.057 deg/s): the std of the residual bias after a standstill calibration (the
    BMI088's uncalibrated zero-rate offset is +-1 deg/s, its bias instability ~2 deg/h); the bias is DRAWN once
    per run from N(0, gyro_bias_rad_s^2) with the seed and held constant.
  * fix_rate_hz = 5, fix_noise_m = 0.02, fix_dropout = 0.05: an RTK fix from a u-blox ZED-F9P class receiver
    (0.01 m + 1 ppm CEP, up to 20 Hz); plain GNSS would be ~1 Hz and 0.3-1 m.
  * latency_s = 0.02: sensing-to-actuation delay, the low end of a small robot stack's 20-50 ms, rounded to whole
    control ticks: the command applied at tick i is computed from the estimate of tick i - round(latency_s / tick).
    The default Kanayama gains (w_n = 10 rad/s at 2 m/s) do not tolerate much more: at 30 ms the ce-rrt plan on
    smooth-1 (a 2.5 rad/s step of u at t = 40 s) makes the robot spin and miss the goal on every seed (measured).
  * initial_position_std_m = 0.02, initial_heading_std_rad = 0.01: the robot is localised at the start to a fix's
    accuracy and half a degree; the filter starts from the true start pose plus an error drawn from this prior.

``mode = "ideal"`` ignores every other field: the controller reads the true pose with no delay. Every random
stream is seeded from ``seed``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from planner.model.kernel import jit
from sim.execution.arena import ROBOT_PREFIX
from sim.execution.robot import RobotParams

__all__ = ["MODES", "PoseEstimator", "Sensing", "predict_reference", "update_reference", "warm_up"]

MODES = ("ekf", "ideal")

# The filter's own model of what the sensors do not see: wheel slip and contact compression, as a std per wheel of
# the fraction of the distance rolled (white, beside the constant scale error k the filter estimates), the prior of
# k, and the random walks of the gyro bias (bias instability ~2 deg/h) and of k.
SLIP_FRACTION = 0.005
BIAS_RANDOM_WALK_RAD_S_SQRT_S = 1e-5
SCALE_PRIOR_STD = 0.01  # the wheel radius known to 1 %
LATERAL_SLIP_FRACTION = 0.003  # white sideways slip per m rolled, beside the modelled sideslip
MAX_SIDESLIP_RAD = 0.1  # the modelled sideslip is clamped; beyond, the wheels slip (inflated noise below)
SIDESLIP_PRIOR_STD_S2_M = 0.01  # prior of the sideslip coefficient (the MuJoCo robot: ~0.006 s^2/m)
SCALE_RANDOM_WALK_SQRT_S = 1e-5


@dataclass(frozen=True)
class Sensing:
    """What the robot senses of its own pose and how the controller gets it (module docstring: the defaults and
    their sources).

    Attributes:
        mode: "ekf" (the controller reads the EKF estimate) or "ideal" (the true pose, no latency).
        encoder_cpr: encoder counts per wheel revolution (after quadrature decoding), >= 1.
        encoder_noise_counts: std of Gaussian noise on each count reading (counts), >= 0.
        gyro_noise_rad_s: std of the white noise on each gyro sample, one per control tick (rad/s), >= 0.
        gyro_bias_rad_s: std of the constant gyro bias, drawn once per run (rad/s), >= 0.
        fix_rate_hz: absolute position fixes per second, 0 = none, >= 0.
        fix_noise_m: std of each fix per axis (m), >= 0.
        fix_dropout: probability that a fix is lost, in [0, 1].
        latency_s: control latency (s), >= 0, rounded to whole control ticks.
        initial_position_std_m, initial_heading_std_rad: std of the filter's initial error per axis, >= 0.
        seed: seeds every random stream (encoders, gyro, fixes, initial error).
    """

    mode: str = "ekf"
    encoder_cpr: int = 4096
    encoder_noise_counts: float = 0.5
    gyro_noise_rad_s: float = 0.0025
    gyro_bias_rad_s: float = 0.001
    fix_rate_hz: float = 5.0
    fix_noise_m: float = 0.02
    fix_dropout: float = 0.05
    latency_s: float = 0.02
    initial_position_std_m: float = 0.02
    initial_heading_std_rad: float = 0.01
    seed: int = 0

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode: expected one of {', '.join(MODES)}, got {self.mode!r}")
        for name in ("encoder_cpr", "seed"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or value != int(value):
                raise ValueError(f"{name}: expected an integer, got {value!r}")
            object.__setattr__(self, name, int(value))
        if self.encoder_cpr < 1:
            raise ValueError(f"encoder_cpr: expected >= 1 counts per revolution, got {self.encoder_cpr}")
        if self.seed < 0:
            raise ValueError(f"seed: expected >= 0, got {self.seed}")
        for name in (
            "encoder_noise_counts",
            "gyro_noise_rad_s",
            "gyro_bias_rad_s",
            "fix_rate_hz",
            "fix_noise_m",
            "fix_dropout",
            "latency_s",
            "initial_position_std_m",
            "initial_heading_std_rad",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise ValueError(f"{name}: expected a finite number, got {value!r}")
            if value < 0:
                raise ValueError(f"{name}: expected >= 0, got {value}")
        if self.fix_dropout > 1:
            raise ValueError(f"fix_dropout: expected a probability in [0, 1], got {self.fix_dropout}")
        if self.fix_rate_hz > 0 and self.fix_noise_m == 0:
            raise ValueError("fix_noise_m: expected > 0 when fix_rate_hz > 0 (a fix without noise is singular)")

    @property
    def ideal(self) -> bool:
        return self.mode == "ideal"

    def latency_ticks(self, tick_s: float) -> int:
        """The control latency in whole control ticks (0 in ideal mode)."""
        return 0 if self.ideal else int(round(self.latency_s / tick_s))


NOISE_BLOCK = 1024  # noise samples drawn per call of a stream (the same numbers as one call per tick, fewer calls)


class _Noise:
    """A seeded stream of standard normals handed out one at a time, drawn in blocks: ``rng.standard_normal(n)``
    gives the numbers of n successive ``rng.standard_normal()`` calls, so the values do not depend on the block."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.buf: list[float] = []
        self.pos = 0

    def next(self) -> float:
        if self.pos == len(self.buf):
            self.buf, self.pos = self.rng.standard_normal(NOISE_BLOCK).tolist(), 0
        self.pos += 1
        return self.buf[self.pos - 1]


class PoseEstimator:
    """The sensors and the EKF of one run. Call :meth:`step` once per control tick with the TRUE chassis pose (the
    sensors are simulated from it and from the wheel angles in ``data``); it returns the estimated pose.

    The filter's predict and fix update have two implementations: :func:`predict_reference` and
    :func:`update_reference` (numpy, the reference) and :func:`_predict_compiled` / :func:`_update_compiled`
    (numba, the default: the same formulas in scalar loops, equal to round-off; tests/test_sensing.py checks the
    two over whole runs). ``compiled=False`` runs the reference."""

    compiled = True  # the default for new estimators (tests switch it off to run the reference)

    def __init__(
        self,
        sensing: Sensing,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        nominal: RobotParams,
        tick_s: float,
        compiled: bool | None = None,
        wheel_joints: tuple[str, str] = ("wheel_left", "wheel_right"),
    ) -> None:
        self.s = sensing
        self.data = data
        self.tick_s = float(tick_s)
        self.use_compiled = self.compiled if compiled is None else bool(compiled)
        if self.use_compiled:
            warm_up()
        self.wheel_qpos = tuple(int(model.joint(ROBOT_PREFIX + w).qposadr[0]) for w in wheel_joints)
        self.m_per_count = 2.0 * math.pi * nominal.wheel_radius_m / sensing.encoder_cpr
        self.count_scale = sensing.encoder_cpr / (2.0 * math.pi)
        self.track_m = nominal.track_width_m
        seeds = np.random.SeedSequence(sensing.seed).spawn(4)
        self.rng_enc, self.rng_gyro, self.rng_fix, self.rng_init = (np.random.default_rng(q) for q in seeds)
        self.bias = float(self.rng_gyro.standard_normal()) * sensing.gyro_bias_rad_s
        self.noise_enc, self.noise_gyro = _Noise(self.rng_enc), _Noise(self.rng_gyro)
        self.fix_period_ticks = (1.0 / (sensing.fix_rate_hz * self.tick_s)) if sensing.fix_rate_hz > 0 else math.inf
        self.next_fix = 0.0 if sensing.fix_rate_hz > 0 else math.inf  # the tick (fractional) of the next fix
        self.fixes_used = 0
        self.fixes_lost = 0
        self.counts: tuple[int, int] | None = None
        self.true_yaw = 0.0
        self.state = np.zeros(6)
        self.P = np.zeros((6, 6))
        # the filter's constants: (tick s, track m, variance of an encoder distance m^2, gyro noise rad/s, fix var m^2)
        var_count = (1.0 / 6.0 + 2.0 * sensing.encoder_noise_counts**2) * self.m_per_count**2
        self.prm = np.array([self.tick_s, self.track_m, var_count, sensing.gyro_noise_rad_s, sensing.fix_noise_m**2])
        self._cov = np.empty((NOISE_BLOCK, 3, 3))  # (3, 3) pose covariance after each step, grown as needed
        self._n = 0

    @property
    def cov(self) -> np.ndarray:
        """(steps, 3, 3): the pose covariance after each step."""
        return self._cov[: self._n]

    def _read_counts(self) -> tuple[int, int]:
        q, (a_l, a_r), sd, scale = self.data.qpos, self.wheel_qpos, self.s.encoder_noise_counts, self.count_scale
        n_l, n_r = self.noise_enc.next() * sd, self.noise_enc.next() * sd
        return int(round(float(q[a_l]) * scale + n_l)), int(round(float(q[a_r]) * scale + n_r))

    def step(self, i: int, x: float, y: float, th: float) -> tuple[float, float, float]:
        s = self.s
        counts = self._read_counts()
        if self.counts is None:  # tick 0: the prior around the true start pose
            p0, h0 = s.initial_position_std_m, s.initial_heading_std_rad
            err = self.rng_init.standard_normal(3) * (p0, p0, h0)
            self.state = np.array([x + err[0], y + err[1], th + err[2], 0.0, 0.0, 0.0])
            self.P = np.diag(
                [p0**2, p0**2, h0**2, s.gyro_bias_rad_s**2, SCALE_PRIOR_STD**2, SIDESLIP_PRIOR_STD_S2_M**2]
            )
        else:  # the odometry and the gyro over the last tick, then the filter's prediction
            d_l = (counts[0] - self.counts[0]) * self.m_per_count
            d_r = (counts[1] - self.counts[1]) * self.m_per_count
            rate = math.remainder(th - self.true_yaw, 2.0 * math.pi) / self.tick_s  # the mean true yaw rate
            gyro = rate + self.bias + self.noise_gyro.next() * s.gyro_noise_rad_s
            if self.use_compiled:
                _predict_compiled(self.state, self.P, d_l, d_r, gyro, self.prm)
            else:
                self.state, self.P = predict_reference(self.state, self.P, d_l, d_r, gyro, self.prm)
        self.counts = counts
        self.true_yaw = th
        if i >= self.next_fix - 1e-9:
            self.next_fix += self.fix_period_ticks
            if s.fix_dropout > 0 and self.rng_fix.random() < s.fix_dropout:
                self.fixes_lost += 1
            else:
                z = np.array([x, y]) + self.rng_fix.standard_normal(2) * s.fix_noise_m
                if self.use_compiled:
                    _update_compiled(self.state, self.P, z[0], z[1], self.prm)
                else:
                    self.state, self.P = update_reference(self.state, self.P, z, self.prm)
                self.fixes_used += 1
        if self._n == len(self._cov):
            self._cov = np.concatenate([self._cov, np.empty_like(self._cov)])
        self._cov[self._n] = self.P[:3, :3]
        self._n += 1
        ex, ey, eth = self.state[:3].tolist()
        return ex, ey, eth


def predict_reference(
    state: np.ndarray, P: np.ndarray, d_l: float, d_r: float, gyro: float, prm: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The EKF prediction over one tick (numpy, the reference): the new (state, P) from the wheel distances d_l, d_r
    (m, at the nominal radius) and the gyro reading (rad/s); ``prm`` the filter's constants (PoseEstimator.prm)."""
    dt, track_m, var_count, gyro_noise = float(prm[0]), float(prm[1]), float(prm[2]), float(prm[3])
    d_enc = 0.5 * (d_l + d_r)
    x, y, th, b, k, q = state
    d = d_enc * (1.0 + k)
    dth = (gyro - b) * dt
    mid = th + 0.5 * dth
    c, sn = math.cos(mid), math.sin(mid)
    a_lat = (d / dt) * (dth / dt)  # lateral acceleration v omega (m/s^2)
    beta = min(max(q * a_lat, -MAX_SIDESLIP_RAD), MAX_SIDESLIP_RAD)
    lat = -beta * d  # the sideslip: the robot skids outwards in a turn, by q x lateral acceleration (rad)
    new_state = np.array([x + d * c - lat * sn, y + d * sn + lat * c, th + dth, b, k, q])
    F = np.eye(6)
    F[0, 2], F[1, 2] = -d * sn - lat * c, d * c - lat * sn
    F[0, 3], F[1, 3], F[2, 3] = 0.5 * d * sn * dt, -0.5 * d * c * dt, -dt
    F[0, 4], F[1, 4] = d_enc * c, d_enc * sn
    F[0, 5], F[1, 5] = a_lat * d * sn, -a_lat * d * c
    # noise: the distance d (quantisation of two readings, count noise, slip) and the heading increment
    var_d = 0.25 * (2.0 * var_count + (SLIP_FRACTION * d_l) ** 2 + (SLIP_FRACTION * d_r) ** 2)
    # wheels that disagree with the gyro slip: their disagreement (m of wheel travel) is odometry noise too
    slip = 0.5 * abs((d_r - d_l) - track_m * dth)
    var_d += slip**2
    var_dth = (gyro_noise * dt) ** 2
    g_d = np.array([c, sn, 0.0, 0.0, 0.0, 0.0])
    g_th = np.array([-0.5 * d * sn, 0.5 * d * c, 1.0, 0.0, 0.0, 0.0])
    g_lat = np.array([-sn, c, 0.0, 0.0, 0.0, 0.0])
    Q = var_d * np.outer(g_d, g_d) + var_dth * np.outer(g_th, g_th)
    Q += ((LATERAL_SLIP_FRACTION * d) ** 2 + slip**2) * np.outer(g_lat, g_lat)
    Q[3, 3] += BIAS_RANDOM_WALK_RAD_S_SQRT_S**2 * dt
    Q[4, 4] += SCALE_RANDOM_WALK_SQRT_S**2 * dt
    return new_state, F @ P @ F.T + Q


def update_reference(state: np.ndarray, P: np.ndarray, z: np.ndarray, prm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The EKF update with a position fix z (2,) m (numpy, the reference): the new (state, P)."""
    r = float(prm[4])
    S = P[:2, :2] + r * np.eye(2)
    K = P[:, :2] @ np.linalg.inv(S)
    new_state = state + K @ (z - state[:2])
    IKH = np.eye(6)
    IKH[:, :2] -= K
    return new_state, IKH @ P @ IKH.T + r * K @ K.T  # Joseph form: stays symmetric positive definite


@jit
def _predict_compiled(state, P, d_l, d_r, gyro, prm):
    """predict_reference in place on state (6,) and P (6, 6), in scalar loops (F is the identity but for
    columns 2-5 of rows 0-2; Q is zero but for its (x, y, theta) block and the two random walks)."""
    dt = prm[0]
    track_m = prm[1]
    var_count = prm[2]
    gyro_noise = prm[3]
    d_enc = 0.5 * (d_l + d_r)
    x, y, th, b, k, q = state[0], state[1], state[2], state[3], state[4], state[5]
    d = d_enc * (1.0 + k)
    dth = (gyro - b) * dt
    mid = th + 0.5 * dth
    c = math.cos(mid)
    sn = math.sin(mid)
    a_lat = (d / dt) * (dth / dt)
    beta = min(max(q * a_lat, -MAX_SIDESLIP_RAD), MAX_SIDESLIP_RAD)
    lat = -beta * d
    state[0] = x + d * c - lat * sn
    state[1] = y + d * sn + lat * c
    state[2] = th + dth
    F = np.eye(6)
    F[0, 2] = -d * sn - lat * c
    F[1, 2] = d * c - lat * sn
    F[0, 3] = 0.5 * d * sn * dt
    F[1, 3] = -0.5 * d * c * dt
    F[2, 3] = -dt
    F[0, 4] = d_enc * c
    F[1, 4] = d_enc * sn
    F[0, 5] = a_lat * d * sn
    F[1, 5] = -a_lat * d * c
    var_d = 0.25 * (2.0 * var_count + (SLIP_FRACTION * d_l) ** 2 + (SLIP_FRACTION * d_r) ** 2)
    slip = 0.5 * abs((d_r - d_l) - track_m * dth)
    var_d += slip**2
    var_dth = (gyro_noise * dt) ** 2
    var_lat = (LATERAL_SLIP_FRACTION * d) ** 2 + slip**2
    g_d = (c, sn, 0.0)
    g_th = (-0.5 * d * sn, 0.5 * d * c, 1.0)
    g_lat = (-sn, c, 0.0)
    FP = np.empty((6, 6))
    for i in range(6):
        for j in range(6):
            acc = 0.0
            for m in range(6):
                acc += F[i, m] * P[m, j]
            FP[i, j] = acc
    for i in range(6):
        for j in range(6):
            acc = 0.0
            for m in range(6):
                acc += FP[i, m] * F[j, m]
            P[i, j] = acc
    for i in range(3):
        for j in range(3):
            P[i, j] += var_d * (g_d[i] * g_d[j]) + var_dth * (g_th[i] * g_th[j]) + var_lat * (g_lat[i] * g_lat[j])
    P[3, 3] += BIAS_RANDOM_WALK_RAD_S_SQRT_S**2 * dt
    P[4, 4] += SCALE_RANDOM_WALK_SQRT_S**2 * dt


@jit
def _update_compiled(state, P, zx, zy, prm):
    """update_reference in place on state (6,) and P (6, 6), with the 2 x 2 inverse in closed form."""
    r = prm[4]
    s00 = P[0, 0] + r
    s01 = P[0, 1]
    s10 = P[1, 0]
    s11 = P[1, 1] + r
    det = s00 * s11 - s01 * s10
    i00 = s11 / det
    i01 = -s01 / det
    i10 = -s10 / det
    i11 = s00 / det
    K = np.empty((6, 2))
    for i in range(6):
        K[i, 0] = P[i, 0] * i00 + P[i, 1] * i10
        K[i, 1] = P[i, 0] * i01 + P[i, 1] * i11
    ex = zx - state[0]
    ey = zy - state[1]
    for i in range(6):
        state[i] += K[i, 0] * ex + K[i, 1] * ey
    IKH = np.eye(6)
    for i in range(6):
        IKH[i, 0] -= K[i, 0]
        IKH[i, 1] -= K[i, 1]
    A = np.empty((6, 6))
    for i in range(6):
        for j in range(6):
            acc = 0.0
            for m in range(6):
                acc += IKH[i, m] * P[m, j]
            A[i, j] = acc
    for i in range(6):
        for j in range(6):
            acc = 0.0
            for m in range(6):
                acc += A[i, m] * IKH[j, m]
            P[i, j] = acc + r * (K[i, 0] * K[j, 0] + K[i, 1] * K[j, 1])


_WARM: list[bool] = []


def warm_up() -> None:
    """Compile (the first time on a machine) or load from the cache the filter's compiled functions, outside any
    timed work: PoseEstimator calls it when it is built (once per process)."""
    if _WARM:
        return
    state, P, prm = np.zeros(6), np.eye(6), np.array([0.01, 0.5, 1e-8, 0.0025, 4e-4])
    _predict_compiled(state, P, 0.01, 0.01, 0.0, prm)
    _update_compiled(state, P, 0.0, 0.0, prm)
    _WARM.append(True)
