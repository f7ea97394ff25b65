"""What both sides of an OMPL peer share: the planners offered and how an OMPL path becomes our plan."""

from __future__ import annotations

import numpy as np

__all__ = ["BROKEN", "PLANNERS", "TUNED", "convert_path", "path_to_controls"]

# registered name -> (OMPL class in ompl.geometric, how it is run: "anytime" in slices, "improves" with
# solve() returning at each better solution, "batch" with a sample count)
PLANNERS: dict[str, tuple[str, str]] = {
    "ompl-rrtstar": ("RRTstar", "anytime"),
    "ompl-informedrrtstar": ("InformedRRTstar", "anytime"),
    "ompl-sorrtstar": ("SORRTstar", "anytime"),
    "ompl-bitstar": ("BITstar", "improves"),
    "ompl-aorrtc": ("AORRTC", "anytime"),
    "ompl-fmt": ("FMT", "batch"),
    "ompl-bfmt": ("BFMT", "batch"),
}

# per-planner defaults that differ from OmplParams' (the tuning sweep of docs/design/ompl-peers.md)
TUNED: dict[str, dict[str, int | float]] = {
    "ompl-rrtstar": {"range_m": 100.0},
    "ompl-informedrrtstar": {"range_m": 50.0},
    "ompl-sorrtstar": {"range_m": 50.0},
    "ompl-fmt": {"fmt_samples": 50},
}

# peers that crash in most runs, with the measured rate (docs/design/ompl-peers.md): registered and runnable,
# left out of the default benchmark and not ranked in its tables
BROKEN: dict[str, str] = {
    "ompl-aorrtc": "OMPL 2.0.1's AORRTC segfaults or hangs in AOXRRTConnect::solve: 61 of 63 measured runs "
    "crashed (49 of 51 in the anytime campaign, 12 of 12 in the tuning sweep), the other 2 hung",
}


def path_to_controls(states: np.ndarray, speed: float, ts: float, u_max: float) -> np.ndarray:
    """Piecewise-constant turn rates (K,) at period ``ts`` that follow a dense (x, y, yaw) path."""
    st = np.asarray(states, float)
    if len(st) < 2:
        return np.zeros(0)
    seg = np.hypot(np.diff(st[:, 0]), np.diff(st[:, 1]))
    s = np.concatenate([[0.0], np.cumsum(seg)])
    yaw = np.unwrap(st[:, 2])
    step = speed * ts
    k = int(np.ceil(s[-1] / step))
    grid = np.minimum(np.arange(k + 1) * step, s[-1])
    theta = np.interp(grid, s, yaw)
    u = np.diff(theta) / ts
    return np.clip(u, -u_max, u_max)


def convert_path(scenario, states: np.ndarray) -> tuple[np.ndarray, bool]:
    """Our controls for a dense (x, y, yaw) path: turn rates at t_s, cut at the first state inside the goal
    disk, kept to their feasible prefix. Returns (controls, clipped): clipped when the converted path
    left the free space (the prefix then does not reach the goal)."""
    car = scenario.car
    u = path_to_controls(states, car.speed, car.ts, car.max_turn_rate)
    start = np.array(scenario.start, dtype=float)
    rolled = car.rollout(start, u)[0]
    inside = scenario.objective.in_goal(rolled[1:, :2])
    if inside.any():
        u = u[: int(np.argmax(inside)) + 1]
    n_ok = int(scenario.objective.evaluate(start, u[None, :]).feasible_prefix()[0])
    return u[:n_ok], n_ok < len(u)
