"""Wheel kinematics and a Kanayama trajectory-tracking controller.

All functions are stateless and accept floats or numpy arrays (broadcasting).
Conventions: pose = (x m, y m, theta rad), theta measured from +x counter-clockwise;
twist = (v m/s forward, omega rad/s counter-clockwise); wheel speeds in rad/s,
positive when driving forward; the left wheel is at +y.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from planner.model.dubins import wrap_angle

ArrayLike = TypeVar("ArrayLike", float, np.ndarray)


def wheel_speeds_from_twist(
    v_mps: ArrayLike, omega_rad_s: ArrayLike, wheel_radius_m: float, track_width_m: float
) -> tuple[ArrayLike, ArrayLike]:
    """Inverse kinematics: chassis twist -> (left, right) wheel speeds (rad/s).

    left = (v - omega L / 2) / r,  right = (v + omega L / 2) / r.
    """
    half = 0.5 * track_width_m * omega_rad_s
    return (v_mps - half) / wheel_radius_m, (v_mps + half) / wheel_radius_m


def twist_from_wheel_speeds(
    left_rad_s: ArrayLike, right_rad_s: ArrayLike, wheel_radius_m: float, track_width_m: float
) -> tuple[ArrayLike, ArrayLike]:
    """Forward kinematics: (left, right) wheel speeds (rad/s) -> (v m/s, omega rad/s)."""
    v = 0.5 * wheel_radius_m * (left_rad_s + right_rad_s)
    omega = wheel_radius_m * (right_rad_s - left_rad_s) / track_width_m
    return v, omega


@dataclass(frozen=True)
class KanayamaGains:
    """Gains of the Kanayama et al. (1990) tracking law.

    v     = v_r cos(e_theta) + k_x e_x
    omega = omega_r + v_r (k_y e_y + k_theta sin(e_theta))

    with (e_x, e_y) the reference position expressed in the robot frame and
    e_theta = theta_r - theta.  For small errors the lateral error obeys
    e_y'' + v_r k_theta e_y' + v_r^2 k_y e_y = 0, i.e. natural frequency
    w_n = v_r sqrt(k_y) and damping ratio zeta = k_theta / (2 sqrt(k_y)).
    Defaults: at v_r = 2 m/s, w_n = 10 rad/s, zeta = 1; along-track time constant
    1 / k_x = 0.125 s.

    Attributes:
        k_x_per_s: along-track gain (1/s).
        k_y_per_m2: cross-track gain (1/m^2).
        k_theta_per_m: heading gain (1/m).
    """

    k_x_per_s: float = 8.0
    k_y_per_m2: float = 25.0
    k_theta_per_m: float = 10.0


DEFAULT_GAINS = KanayamaGains()


def tracking_errors(
    ref_x_m: ArrayLike,
    ref_y_m: ArrayLike,
    ref_theta_rad: ArrayLike,
    x_m: ArrayLike,
    y_m: ArrayLike,
    theta_rad: ArrayLike,
) -> tuple[ArrayLike, ArrayLike, ArrayLike]:
    """Errors of the robot pose w.r.t. the reference, in the robot frame.

    Returns (e_x m, e_y m, e_theta rad): e_x/e_y are the reference position minus the
    robot position rotated into the robot frame; e_theta = wrap(theta_r - theta).
    """
    dx = ref_x_m - x_m
    dy = ref_y_m - y_m
    c = np.cos(theta_rad)
    s = np.sin(theta_rad)
    return c * dx + s * dy, -s * dx + c * dy, wrap_angle(ref_theta_rad - theta_rad)


def cross_track_error(
    ref_x_m: ArrayLike,
    ref_y_m: ArrayLike,
    ref_theta_rad: ArrayLike,
    x_m: ArrayLike,
    y_m: ArrayLike,
) -> ArrayLike:
    """Signed cross-track error (m) of the robot in the reference frame (+ = left of it)."""
    return -np.sin(ref_theta_rad) * (x_m - ref_x_m) + np.cos(ref_theta_rad) * (y_m - ref_y_m)


def kanayama_control(
    ref_x_m: ArrayLike,
    ref_y_m: ArrayLike,
    ref_theta_rad: ArrayLike,
    ref_v_mps: ArrayLike,
    ref_omega_rad_s: ArrayLike,
    x_m: ArrayLike,
    y_m: ArrayLike,
    theta_rad: ArrayLike,
    gains: KanayamaGains = DEFAULT_GAINS,
) -> tuple[ArrayLike, ArrayLike]:
    """Kanayama tracking law: returns the commanded twist (v m/s, omega rad/s)."""
    e_x, e_y, e_th = tracking_errors(ref_x_m, ref_y_m, ref_theta_rad, x_m, y_m, theta_rad)
    v = ref_v_mps * np.cos(e_th) + gains.k_x_per_s * e_x
    omega = ref_omega_rad_s + ref_v_mps * (gains.k_y_per_m2 * e_y + gains.k_theta_per_m * np.sin(e_th))
    return v, omega


def kanayama_control_scalar(
    ref_x_m: float,
    ref_y_m: float,
    ref_theta_rad: float,
    ref_v_mps: float,
    ref_omega_rad_s: float,
    x_m: float,
    y_m: float,
    theta_rad: float,
    gains: KanayamaGains = DEFAULT_GAINS,
) -> tuple[float, float]:
    """Same law as ``kanayama_control`` on Python floats (math module, ~10x faster
    than numpy on scalars; used once per control tick in sim.execution.execute)."""
    dx = ref_x_m - x_m
    dy = ref_y_m - y_m
    c = math.cos(theta_rad)
    s = math.sin(theta_rad)
    e_x = c * dx + s * dy
    e_y = -s * dx + c * dy
    e_th = (ref_theta_rad - theta_rad + math.pi) % (2.0 * math.pi) - math.pi
    v = ref_v_mps * math.cos(e_th) + gains.k_x_per_s * e_x
    omega = ref_omega_rad_s + ref_v_mps * (gains.k_y_per_m2 * e_y + gains.k_theta_per_m * math.sin(e_th))
    return v, omega
