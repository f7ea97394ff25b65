"""The optimisation objective: joins a cost map, a world and a trajectory into J and feasibility.

Running cost C(p) = alpha + C_map(p) + w_Phi Phi(p) (per s); trajectory cost J = integral of C dt along
the continuous trajectory; mean cost J / T is the paper's eq. (8) objective. Terminal cost
C_T(x_T) = beta |p_T - p_goal|^2 (position only, Sec. IV-D); the goal region is the disk C_T < tau_T,
i.e. |p_T - p_goal| < goal_radius with tau_T = beta goal_radius^2.

Integration rule: every control period is cut into S equal sub-intervals (S even, chosen so that
consecutive sample points are at most ``resolution_m`` = 0.05 m apart along the arc: S = 4 at 2 m/s and
t_s = 0.1 s), the exact arc poses are evaluated at the S + 1 nodes, and composite Simpson's rule gives
the period's integral. Simpson's error is (t_s / S)^4 t_s max|d^4 C/dt^4| / 180 per period; on the
bilinear grid map (piecewise smooth) the error is dominated by the kinks at cell edges, of order
h^2 |grad C| / 8 per crossing for grid spacing h, well below 1e-4 of J on the built-in maps (a test
compares with a 64-point rule).

This module is the reference implementation, in separate numpy passes; :mod:`planner.model.kernel` computes
the same numbers (rollout, J, feasibility, goal entry) in one compiled pass per trajectory, and the
planners use it. A test checks the two against each other to 1e-9.

Feasibility: every sample node (every <= 0.05 m along the arc) lies inside the workspace and outside
every soft-obstacle zone. Between two nodes a chord can dip into a circular zone of radius R by at most
(0.05)^2 / (8 R) (0.2 mm for R = 1.5 m), negligible against the zone radius itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from planner.maps.costmap import CostMap
from planner.model.dubins import DubinsCar, arc_poses
from planner.model.world import World

__all__ = ["Evaluation", "Objective", "PlanMetrics"]


EVAL_RESOLUTION_M = 0.05  # default spacing (m) of the cost-evaluation nodes along a trajectory


@dataclass
class Evaluation:
    """Batched evaluation of N trajectories of K control periods.

    states (N, K+1, 3); step_cost (N, K), the integral of C over each period (cost units x s);
    step_free (N, K), True where period k (its nodes after the start) is feasible; start_free (N,);
    goal_distance (N, K+1), |p_k - p_goal| (m).
    """

    states: np.ndarray
    step_cost: np.ndarray
    step_free: np.ndarray
    start_free: np.ndarray
    goal_distance: np.ndarray

    @property
    def cost(self) -> np.ndarray:
        """J of each whole trajectory, shape (N,)."""
        return self.step_cost.sum(axis=1)

    @property
    def feasible(self) -> np.ndarray:
        """True where the whole trajectory is feasible, shape (N,)."""
        return self.start_free & self.step_free.all(axis=1)

    def feasible_prefix(self) -> np.ndarray:
        """Number of leading feasible periods of each trajectory, shape (N,) (0..K)."""
        bad = ~self.step_free
        if bad.shape[1] == 0:  # no periods: argmax of an empty row is undefined
            return np.zeros(bad.shape[0], dtype=np.intp)
        first_bad = np.where(bad.any(axis=1), bad.argmax(axis=1), bad.shape[1])
        return np.where(self.start_free, first_bad, 0)


@dataclass(frozen=True)
class PlanMetrics:
    """Summary of one plan: J (cost x s), T (s), mean cost J / T, length (m), feasibility, goal."""

    cost: float
    duration: float
    mean_cost: float
    length: float
    feasible: bool
    reached_goal: bool
    final_goal_distance: float


@dataclass(frozen=True)
class Objective:
    """J, feasibility and goal test for a car on a cost map in a world."""

    costmap: CostMap
    world: World
    car: DubinsCar
    goal: tuple[float, float]
    goal_radius: float
    alpha: float = 0.1
    beta: float = 1.0
    phi_weight: float = 0.0
    resolution_m: float = EVAL_RESOLUTION_M

    @cached_property
    def kernel_problem(self):
        """The arrays the compiled kernel reads (:class:`~planner.model.kernel.KernelProblem`), built once.
        The kernel is imported here, on first use, so that the objective loads without numba."""
        from planner.model.kernel import build_kernel_problem

        return build_kernel_problem(self)

    @property
    def substeps(self) -> int:
        """Simpson sub-intervals per control period (even, spacing <= resolution_m)."""
        s = max(2, math.ceil(self.car.step_length / self.resolution_m - 1e-9))
        return s + (s % 2)

    @property
    def tau_terminal(self) -> float:
        """tau_T of eq. (8): the terminal cost at the goal disk's edge."""
        return self.beta * self.goal_radius**2

    def running_cost_xy(self, x: np.ndarray, y: np.ndarray, distance: np.ndarray | None = None) -> np.ndarray:
        """C = alpha + C_map (+ w_Phi Phi) at coordinate arrays (per s)."""
        c = self.alpha + self.costmap.values_xy(x, y)
        if self.phi_weight:
            pts = np.stack([x, y], axis=-1)
            c = c + self.phi_weight * self.world.phi(pts)
        return c

    def running_cost(self, points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, dtype=float)
        return self.running_cost_xy(p[..., 0], p[..., 1])

    def terminal_cost(self, positions: np.ndarray) -> np.ndarray:
        """C_T = beta |p - p_goal|^2 for positions (..., >=2)."""
        p = np.asarray(positions, dtype=float)
        return self.beta * ((p[..., 0] - self.goal[0]) ** 2 + (p[..., 1] - self.goal[1]) ** 2)

    def in_goal(self, positions: np.ndarray) -> np.ndarray:
        p = np.asarray(positions, dtype=float)
        return np.hypot(p[..., 0] - self.goal[0], p[..., 1] - self.goal[1]) < self.goal_radius

    def evaluate(self, start: np.ndarray, controls: np.ndarray) -> Evaluation:
        """Roll out controls (N, K) from start (3,) or (N, 3) and evaluate cost and feasibility."""
        states = self.car.rollout(start, controls)
        u = np.asarray(controls, dtype=float).reshape(states.shape[0], -1)
        return self.evaluate_states(states, u)

    def evaluate_states(self, states: np.ndarray, controls: np.ndarray) -> Evaluation:
        """As :meth:`evaluate`, for states already rolled out from these controls."""
        s = self.substeps
        # nodes j / S, j = 1..S of every period; the last is the period's end state, already rolled out
        xi, yi, _ = arc_poses(states, controls, self.car.speed, self.car.ts, np.arange(1, s) / s)
        x = np.concatenate([xi, states[:, 1:, 0, None]], axis=2)  # (N, K, S)
        y = np.concatenate([yi, states[:, 1:, 1, None]], axis=2)
        c_sub = self.running_cost_xy(x, y)
        x0, y0 = states[:, 0, 0], states[:, 0, 1]
        c_start = self.running_cost_xy(x0, y0)
        c_first = np.concatenate([c_start[:, None], c_sub[:, :-1, -1]], axis=1)  # node 0 of each period
        simpson = np.full(s, 2.0)
        simpson[0::2] = 4.0
        simpson[-1] = 1.0
        h = self.car.ts / s
        step_cost = (h / 3.0) * (c_first + c_sub @ simpson)
        step_free = self.world.is_free_xy(x, y).all(axis=2)
        start_free = self.world.is_free_xy(x0, y0)
        goal_distance = np.hypot(states[:, :, 0] - self.goal[0], states[:, :, 1] - self.goal[1])
        return Evaluation(states, step_cost, step_free, start_free, goal_distance)

    def plan_metrics(self, start: np.ndarray, controls: np.ndarray) -> PlanMetrics:
        """Metrics of one plan (controls (K,)), as every planner and the simulator report them."""
        u = np.asarray(controls, dtype=float).reshape(1, -1)
        ev = self.evaluate(start, u)
        cost = float(ev.cost[0])
        duration = u.shape[1] * self.car.ts
        final = float(ev.goal_distance[0, -1])
        return PlanMetrics(
            cost=cost,
            duration=duration,
            mean_cost=cost / duration if duration > 0 else float("nan"),
            length=duration * self.car.speed,
            feasible=bool(ev.feasible[0]),
            reached_goal=final < self.goal_radius,
            final_goal_distance=final,
        )
