"""The robot model: a Dubins car at constant speed (Suh & Oh, Sec. IV-B).

    dx/dt = v cos(theta),  dy/dt = v sin(theta),  dtheta/dt = u,   |u| <= u_max,

with v = 2 m/s, u_max = pi/2 - 0.01 rad/s (the paper's control range) and u piecewise constant over
control periods t_s = 0.1 s. Rollouts integrate each period exactly: a circular arc of angle
phi = u t_s, whose chord has length v t_s sinc(phi / 2) and direction theta + phi / 2 (a straight
segment when u = 0). No Euler steps, so the rollout equals the continuous trajectory to round-off.

Batched in the style of ``mujoco.rollout``: controls (N, K) and starts (N, 3) or (3,) give states
(N, K+1, 3), with shapes validated up front. Headings are not wrapped (theta accumulates), so they stay
continuous along a trajectory. This module knows controls and states, nothing of cost.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["DubinsCar", "arc_poses", "wrap_angle"]

PAPER_MAX_TURN_RATE = math.pi / 2 - 0.01  # rad/s


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Wrap angles (rad) to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def _chord(v_dt: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Chord length of an arc of length v_dt (m) and angle phi (rad): v_dt sin(phi/2) / (phi/2)."""
    half = 0.5 * np.asarray(phi, dtype=float)
    ratio = np.ones_like(half)
    # sin(h)/h is accurate to round-off down to the smallest h; only h = 0 needs the limit 1
    np.divide(np.sin(half), half, out=ratio, where=half != 0.0)
    return v_dt * ratio


def arc_poses(
    states: np.ndarray, controls: np.ndarray, speed: float, ts: float, fractions: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact poses inside every control period.

    states (N, K+1, 3) from :meth:`DubinsCar.rollout`, controls (N, K) rad/s, fractions (S,) in [0, 1]
    of the period. Returns x, y, theta, each (N, K, S): the pose at time t_k + f t_s on arc k.
    """
    f = np.asarray(fractions, dtype=float)
    th0 = states[:, :-1, 2, None]
    phi = controls[:, :, None] * (f * ts)
    chord = _chord(speed * ts * f, phi)
    mid = th0 + 0.5 * phi
    return (states[:, :-1, 0, None] + chord * np.cos(mid), states[:, :-1, 1, None] + chord * np.sin(mid), th0 + phi)


@dataclass(frozen=True)
class DubinsCar:
    """Constant-speed Dubins car: speed (m/s), max_turn_rate (rad/s), ts control period (s)."""

    speed: float = 2.0
    max_turn_rate: float = PAPER_MAX_TURN_RATE
    ts: float = 0.1

    @property
    def turn_radius(self) -> float:
        """Minimum turning radius v / u_max (m)."""
        return self.speed / self.max_turn_rate

    @property
    def step_length(self) -> float:
        """Arc length travelled in one control period (m)."""
        return self.speed * self.ts

    def check_controls(self, controls: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        """Validate a control array (..., K) in rad/s: finite and within |u| <= u_max."""
        u = np.asarray(controls, dtype=float)
        if not np.all(np.isfinite(u)):
            raise ValueError("controls: expected finite angular velocities (rad/s), found NaN or inf")
        if u.size and np.max(np.abs(u)) > self.max_turn_rate + tol:
            raise ValueError(
                f"controls: |u| = {np.max(np.abs(u)):.6g} rad/s exceeds the bound "
                f"u_max = {self.max_turn_rate:.6g} rad/s"
            )
        return u

    def as_batch(self, start: np.ndarray, controls: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Validated batch inputs: starts (N, 3) (from (3,) or (N, 3), finite) and controls (N, K) (from
        (N, K) or (K,), finite, within the bound). Raises ValueError saying what was expected."""
        u = self.check_controls(controls)
        if u.ndim == 1:
            u = u[None, :]
        if u.ndim != 2:
            raise ValueError(f"controls: expected shape (N, K) or (K,) of angular velocities (rad/s), got {u.shape}")
        n = u.shape[0]
        x0 = np.asarray(start, dtype=float)
        if x0.shape == (3,):
            x0 = np.broadcast_to(x0, (n, 3))
        elif x0.shape != (n, 3):
            raise ValueError(
                f"start: expected shape (3,) or ({n}, 3) of (x m, y m, theta rad) to match "
                f"controls {u.shape}, got {x0.shape}"
            )
        if not np.all(np.isfinite(x0)):
            raise ValueError("start: expected finite (x m, y m, theta rad), found NaN or inf")
        return x0, u

    def rollout(self, start: np.ndarray, controls: np.ndarray) -> np.ndarray:
        """States (N, K+1, 3) of (x m, y m, theta rad) for controls (N, K) from starts (N, 3) or (3,).

        A 1-D control vector (K,) is treated as N = 1. Controls are validated against the bound.
        """
        x0, u = self.as_batch(start, controls)
        n, k = u.shape
        phi = u * self.ts
        theta = np.empty((n, k + 1))
        theta[:, 0] = x0[:, 2]
        np.cumsum(phi, axis=1, out=theta[:, 1:])
        theta[:, 1:] += x0[:, 2, None]
        chord = _chord(self.step_length, phi)
        mid = theta[:, :-1] + 0.5 * phi
        states = np.empty((n, k + 1, 3))
        states[:, 0, :2] = x0[:, :2]
        np.cumsum(chord * np.cos(mid), axis=1, out=states[:, 1:, 0])
        np.cumsum(chord * np.sin(mid), axis=1, out=states[:, 1:, 1])
        states[:, 1:, 0] += x0[:, 0, None]
        states[:, 1:, 1] += x0[:, 1, None]
        states[:, :, 2] = theta
        return states

    def pose_at(self, start: np.ndarray, controls: np.ndarray, times: np.ndarray) -> np.ndarray:
        """Exact poses (M, 3) of one plan (controls (K,)) at arbitrary times (M,) in s.

        Times beyond the plan's end continue straight ahead at the final heading (u = 0).
        """
        u = self.check_controls(controls).ravel()
        t = np.asarray(times, dtype=float)
        states = self.rollout(start, u)[0]
        k = np.clip(np.floor(t / self.ts).astype(np.intp), 0, max(len(u) - 1, 0))
        if len(u) == 0:
            dt = t
            uk = np.zeros_like(t)
        else:
            dt = t - k * self.ts
            uk = np.where(t >= len(u) * self.ts, 0.0, u[k])
            end = t >= len(u) * self.ts
            k = np.where(end, len(u), k)
            dt = np.where(end, t - len(u) * self.ts, dt)
        base = states[k]
        phi = uk * dt
        chord = _chord(self.speed * dt, phi)
        mid = base[:, 2] + 0.5 * phi
        return np.column_stack([base[:, 0] + chord * np.cos(mid), base[:, 1] + chord * np.sin(mid), base[:, 2] + phi])
