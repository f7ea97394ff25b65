"""CEPP: Kobilarov's cross-entropy path planning (Suh & Oh, Sec. II-C, Algorithm 1) over the whole
trajectory from start to goal, plus the CE machinery CE-RRT reuses.

Parametrisation (the paper leaves it open): a trajectory is M segments of (angular velocity u_j rad/s,
duration d_j s), the vector X = (u_1..u_M, d_1..d_M); controls at t_s are u_j over the periods whose
midpoints fall in segment j. p(X; v) is a Gaussian N(mu, Sigma); iteration 0 draws from a uniform
distribution (Algorithm 1, step 2): u_j ~ U(-u_max, u_max), d_j ~ U(0.5, 2) T_0 / M with T_0 the
straight-line time |p_start - p_goal| / v. Samples are clipped to |u| <= u_max and d_min <= d_j <= d_max
before use, and the update uses the clipped (effective) samples so the mean stays admissible. Update:
mu <- a mu_elite + (1 - a) mu, Sigma <- a Sigma_elite + (1 - a) Sigma + reg I with smoothing a = 0.7
(Kroese et al.'s usual range 0.5-0.9). Stop when every standard deviation is below ``collapse_std`` (the
distribution is a delta, step 6) or at ``max_iterations``.

``covariance`` = "diagonal": Sigma_elite is the elites' per-component variance (independent components,
the textbook CE for continuous optimisation), not their full covariance. The paper does not say; with
rho N = 10 elites a full 16 x 16 covariance has rank at most 9, so the sampling collapses onto a
9-dimensional subspace of the segment space it can never leave. The full covariance reproduces the paper's
finding that CEPP fails with obstacles (Fig. 4, Table IV), which largely disappears with the diagonal one;
the default is the diagonal (a comparison should not rest on a degenerate baseline), ``--param
covariance=full`` gives the other. The success counts: docs/design/cepp-covariance.md.

Every sample is cut at its first infeasible period (so it is feasible by construction: a sample that
runs into an obstacle "stops" there) and at its first state inside the goal disk. The goal is handled
as in (8): samples that reach the goal rank first, by their mean running cost J / T; the others follow by
terminal cost C_T. M = 8 segments (Kobilarov used a handful of primitives; 8 gives ~7 s per segment on a
60 s trajectory, enough to bend around one or two obstacles), N = 100 samples, rho = 0.1.

When CEPP gets stuck (Fig. 4; with the full covariance, most runs with obstacles), its best sample stops
short of the goal and the result is a feasible, unsuccessful plan. Failures are returned as such, never
hidden.

Ranking inside CE uses a coarser Simpson rule (``ce_resolution_m`` = 0.1 m between cost nodes instead of
0.05 m) to halve the cost of a CE iteration; the returned controls are re-scored by the exact objective
(result_from_controls), and CE-RRT re-checks the kept prefix with the exact feasibility test. Samples are
evaluated by the compiled kernel (:func:`planner.methods.ce.evaluate_segments`), the Gaussian's update and
sampling by :func:`planner.methods.ce.ce_update` and :func:`planner.methods.ce.ce_sample`, the same functions
CE-RRT's compiled extension uses.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from planner.methods import ce
from planner.methods.budget import Budget
from planner.model import kernel
from planner.model.dubins import PAPER_MAX_TURN_RATE
from planner.model.result import PlanResult, result_from_controls
from planner.planners.base import register

__all__ = [
    "CEBatch",
    "CEPPParams",
    "CrossEntropyPlanner",
    "GaussianCE",
    "coarse_objective",
    "evaluate_segments",
    "segments_to_controls",
]


def coarse_objective(objective, resolution_m: float):
    """The same objective with a coarser quadrature / feasibility spacing (m), for ranking CE samples (made
    once per objective and resolution)."""
    if resolution_m <= objective.resolution_m:
        return objective
    cache = objective.__dict__.setdefault("_coarse", {})  # a frozen dataclass: the cache goes in its __dict__
    if resolution_m not in cache:
        cache[resolution_m] = dataclasses.replace(objective, resolution_m=resolution_m)
    return cache[resolution_m]


def segments_to_controls(x: np.ndarray, n_segments: int, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Segment vectors (N, 2M) = (u_1..u_M, d_1..d_M) -> controls (N, K_max) rad/s and lengths K (N,).

    Period k carries the control of the segment containing its midpoint (k + 1/2) t_s; periods beyond a
    sample's own length K_i = round(sum d / t_s) (at least 1) repeat its last control and are masked by
    the caller. (:func:`planner.methods.ce.segment_controls`, the rule the compiled evaluation uses.)
    """
    return ce.segment_controls(x, n_segments, ts)


CEBatch = ce.SegmentBatch


def evaluate_segments(objective, start: np.ndarray, x: np.ndarray, n_segments: int, target: np.ndarray) -> CEBatch:
    """Roll out and score segment vectors (N, 2M) from ``start``, each cut at its first infeasible period
    and its first state in the goal disk (:func:`planner.methods.ce.evaluate_segments`)."""
    return ce.evaluate_segments(objective, start, x, n_segments, target)


class GaussianCE:
    """The sampling distribution p(X; v) over segment vectors, with clipping to the admissible box.

    ``diagonal``: fit independent components (a diagonal covariance) instead of the full covariance.
    """

    def __init__(
        self,
        n_segments: int,
        u_max: float,
        d_min: float,
        d_max: float,
        d_init: tuple[float, float],
        smoothing: float,
        reg: float = 1e-6,
        diagonal: bool = False,
    ) -> None:
        self.m = n_segments
        self.lo = np.concatenate([np.full(n_segments, -u_max), np.full(n_segments, d_min)])
        self.hi = np.concatenate([np.full(n_segments, u_max), np.full(n_segments, d_max)])
        self.d_init = d_init
        self.smoothing = smoothing
        self.reg = reg
        self.diagonal = diagonal
        self.mu: np.ndarray | None = None
        self.cov: np.ndarray | None = None

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        if self.mu is None:  # iteration 0: uniform (Algorithm 1, step 2)
            r = rng.random((n, 2 * self.m))
            x = np.concatenate(
                [
                    self.lo[0] + (self.hi[0] - self.lo[0]) * r[:, : self.m],
                    self.d_init[0] + (self.d_init[1] - self.d_init[0]) * r[:, self.m :],
                ],
                axis=1,
            )
            return np.clip(x, self.lo, self.hi)
        x = np.empty((n, 2 * self.m))
        ce.ce_sample(
            self.mu, self.cov, rng.standard_normal((n, 2 * self.m)), self.lo, self.hi, x, np.empty_like(self.cov)
        )
        return x

    def update(self, elites: np.ndarray) -> None:
        first = self.mu is None
        if first:
            self.mu = np.zeros(2 * self.m)
            self.cov = np.zeros((2 * self.m, 2 * self.m))
        x = np.ascontiguousarray(elites, dtype=float)
        ce.ce_update(x, np.arange(len(x)), self.mu, self.cov, not first, self.smoothing, self.reg, self.diagonal)

    def max_std(self) -> float:
        return float(np.sqrt(np.max(np.diag(self.cov)))) if self.cov is not None else np.inf

    def eigenvalues(self) -> np.ndarray:
        """Eigenvalues of the current covariance (ascending); empty before the first update."""
        return np.linalg.eigvalsh(self.cov) if self.cov is not None else np.empty(0)


@dataclass(frozen=True)
class CEPPParams:
    """CEPP parameters (module docstring): N samples, elite fraction rho, M segments, iteration cap,
    smoothing a, collapse threshold (rad/s and s), segment duration bounds (s), coarse ranking spacing (m),
    covariance of the sampling distribution ("diagonal" or "full")."""

    n_samples: int = 100
    rho: float = 0.1
    n_segments: int = 8
    max_iterations: int = 100
    smoothing: float = 0.7
    collapse_std: float = 0.01
    u_max: float = PAPER_MAX_TURN_RATE
    d_min: float = 0.1
    d_init: tuple[float, float] = (0.5, 2.0)
    d_max_factor: float = 3.0
    ce_resolution_m: float = 0.1
    covariance: str = "diagonal"

    def __post_init__(self) -> None:
        if self.covariance not in ("full", "diagonal"):
            raise ValueError(f"covariance: expected 'full' or 'diagonal', got {self.covariance!r}")


def rank_to_goal(batch: CEBatch, beta: float) -> np.ndarray:
    """Order (best first) by (8): goal-reaching samples by mean running cost, then the rest by C_T."""
    key = np.where(batch.reached, batch.mean_cost, np.inf)
    return np.lexsort((beta * batch.end_dist**2, key, ~batch.reached))


@register("cepp", CEPPParams)
class CrossEntropyPlanner:
    """Algorithm 1 from the start to the goal over the whole trajectory."""

    def __init__(self, params: CEPPParams) -> None:
        self.params = params
        self.compile_kernels()

    @staticmethod
    def compile_kernels() -> None:
        """Compile or load the compiled functions it calls now, not inside a deadline."""
        kernel.warm_up("rollout")
        ce.warm_up()

    def plan(self, scenario, rng: np.random.Generator, budget: Budget | None = None) -> PlanResult:
        p = self.params
        budget = budget if budget is not None else Budget()
        obj = scenario.objective
        coarse = coarse_objective(obj, p.ce_resolution_m)
        start = np.array(scenario.start, dtype=float)
        goal = np.array(scenario.goal, dtype=float)
        t0 = max(np.hypot(*(goal - start[:2])) / scenario.car.speed, scenario.car.ts)
        seg = t0 / p.n_segments
        dist = GaussianCE(
            p.n_segments,
            min(p.u_max, scenario.car.max_turn_rate),
            p.d_min,
            p.d_max_factor * seg,
            (p.d_init[0] * seg, p.d_init[1] * seg),
            p.smoothing,
            diagonal=p.covariance == "diagonal",
        )
        n_elite = max(2, int(round(p.rho * p.n_samples)))
        best_u = np.empty(0)
        best_key: tuple | None = None
        stats = {"extensions": 0, "rollouts": 0, "iterations": 0, "collapsed": False, "unfinished": False}
        for _ in range(p.max_iterations):
            if budget.expired():
                stats["unfinished"] = True
                break
            x = dist.sample(rng, p.n_samples)
            batch = evaluate_segments(coarse, start, x, p.n_segments, goal)
            stats["rollouts"] += p.n_samples
            stats["iterations"] += 1
            order = rank_to_goal(batch, obj.beta)
            i = int(order[0])
            key = (not batch.reached[i], batch.mean_cost[i] if batch.reached[i] else batch.end_dist[i])
            if best_key is None or key < best_key:
                best_key = key
                best_u = segments_to_controls(x[i : i + 1], p.n_segments, scenario.car.ts)[0][0, : batch.length[i]]
            dist.update(x[order[:n_elite]])
            if dist.max_std() < p.collapse_std:
                stats["collapsed"] = True
                break
        if len(best_u):  # the exact feasibility test (finer than the ranking's) has the last word
            k = int(kernel.evaluate(obj, start, best_u, stop_at_infeasible=True).n_free[0])
            best_u = best_u[:k]
        stats["wall_time_s"] = budget.elapsed()
        return result_from_controls(self.name, p, scenario, best_u, stats=stats)
