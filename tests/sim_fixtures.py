"""Synthetic worlds and plans for the MuJoCo execution tests (on planner.model.world's geometry)."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from planner.model.world import CircleObstacle, RectObstacle, Workspace, World
from sim.execution.execute import SimResult, execute, plan_cost, reference_rollout
from sim.execution.sensing import Sensing

SPEED_MPS = 2.0
TS_S = 0.1
U_MAX_RAD_S = math.pi / 2 - 0.01
ALPHA = 1.0  # time weight of the running cost (cost / s)


# The sim tests use the planner's own world (one geometry implementation); SimWorld is its name here.
SimWorld = World


def synthetic_world(zone_radius: float = 0.3) -> SimWorld:
    """80 m x 60 m workspace with two circular obstacles and one rotated box, placed
    away from the synthetic test plans below."""
    return SimWorld(
        workspace=Workspace(-10.0, 70.0, -30.0, 30.0),
        obstacles=[
            CircleObstacle(20.0, 6.0, 2.0),
            CircleObstacle(40.0, -8.0, 3.0),
            RectObstacle(60.0, 20.0, 2.0, 1.0, 0.5),
        ],
        zone_radius=zone_radius,
    )


def running_cost(points: np.ndarray) -> np.ndarray:
    """Analytic running cost (cost / s): ALPHA + 0.5 + 0.5 sin(x/5) cos(y/5)."""
    p = np.atleast_2d(np.asarray(points, dtype=float))
    return ALPHA + 0.5 + 0.5 * np.sin(p[:, 0] / 5.0) * np.cos(p[:, 1] / 5.0)


def straight_plan(duration_s: float = 30.0) -> tuple[tuple[float, float, float], np.ndarray]:
    """Straight line along +x from (0, 0, 0)."""
    return (0.0, 0.0, 0.0), np.zeros(int(round(duration_s / TS_S)))


def circle_plan(turns: float = 5.0, exit_s: float = 10.0) -> tuple[tuple[float, float, float], np.ndarray]:
    """``turns`` full constant maximum-rate left circles (radius v / u_max = 1.28 m)
    from (0, -10, 0), then a straight exit of ``exit_s`` seconds (so the goal at the
    plan end is not on the circle)."""
    n_circle = int(round(turns * 2.0 * math.pi / U_MAX_RAD_S / TS_S))
    n_exit = int(round(exit_s / TS_S))
    return (0.0, -10.0, 0.0), np.concatenate([np.full(n_circle, U_MAX_RAD_S), np.zeros(n_exit)])


def random_smooth_plan(duration_s: float = 45.0, seed: int = 7) -> tuple[tuple[float, float, float], np.ndarray]:
    """Seeded random-smooth control sequence: low-pass-filtered noise, saturated at
    U_MAX, plus a small heading-hold term so it wanders but stays inside the world
    (it is rolled out once and regenerated with the next seed if it leaves the
    workspace or the zone)."""
    world = synthetic_world()
    for s in range(seed, seed + 50):
        rng = np.random.default_rng(s)
        n = int(round(duration_s / TS_S))
        raw = rng.standard_normal(n) * 1.5
        u = np.zeros(n)
        acc = 0.0
        for k in range(n):
            acc = 0.85 * acc + 0.15 * raw[k] * 3.0
            u[k] = acc
        u = np.clip(u, -U_MAX_RAD_S, U_MAX_RAD_S)
        start = (0.0, 0.0, 0.0)
        t = np.linspace(0.0, duration_s, int(duration_s * 50) + 1)
        x, y, _, _, _ = reference_rollout(start, u, TS_S, SPEED_MPS, t)
        ws = world.workspace
        inside = (x.min() > ws.xmin + 1) & (x.max() < ws.xmax - 1)
        inside &= (y.min() > ws.ymin + 1) & (y.max() < ws.ymax - 1)
        clear = world.signed_distance(np.column_stack([x, y])).min() > 1.0
        if inside and clear:
            return start, u
    raise RuntimeError("no admissible random plan found")


def plan_end(start: tuple[float, float, float], controls: np.ndarray) -> tuple[float, float]:
    """Reference position at the end of the plan (used as the goal centre)."""
    x, y, _, _, _ = reference_rollout(start, controls, TS_S, SPEED_MPS, np.array([len(controls) * TS_S]))
    return float(x[0]), float(y[0])


GOAL_RADIUS_M = 0.5

PLANS = {
    "straight": straight_plan,
    "circle": circle_plan,
    "random": random_smooth_plan,
}


@functools.cache
def plan_case(name: str) -> tuple[tuple[float, float, float], np.ndarray, tuple[float, float], float]:
    """(start, controls, goal, J_plan) of a named synthetic plan (cached).

    The goal disk (radius GOAL_RADIUS_M) is centred on the plan's end point; J_plan is
    the running cost integrated along the exact kinematic reference until it enters
    the goal disk (sim.execution.execute.plan_cost, 1 ms trapezoid)."""
    start, controls = PLANS[name]()
    goal = plan_end(start, controls)
    j_plan, _ = plan_cost(running_cost, start, controls, TS_S, SPEED_MPS, goal=goal, goal_radius=GOAL_RADIUS_M)
    return start, controls, goal, j_plan


@functools.cache
def nominal_run(name: str, mode: str) -> SimResult:
    """Unperturbed execution of a named plan in ``synthetic_world()`` (cached), the controller reading the true
    pose (these runs test the controller's math, not the estimator)."""
    start, controls, goal, _ = plan_case(name)
    return execute(
        synthetic_world(),
        running_cost,
        start,
        controls,
        TS_S,
        SPEED_MPS,
        goal=goal,
        goal_radius=GOAL_RADIUS_M,
        mode=mode,
        sensing=Sensing(mode="ideal"),
    )


@pytest.fixture
def world() -> SimWorld:
    """Fresh synthetic world (zone radius 0.3 m)."""
    return synthetic_world()
