"""CE-RRT: the cost-aware navigation strategy of Suh & Oh (Algorithm 2, Sec. III-C).

The RRT loop of :mod:`planner.planners.rrt` with three changes:

1. x_rand by rejection sampling on the cost map: a candidate uniform over the free space (never in a
   soft-obstacle zone) is accepted with probability max(floor, (C_max - C(p)) / (C_max - C_min)), so
   low-cost regions get more samples. ``accept_floor`` = 0.1 keeps the most expensive regions reachable
   (at most a 10:1 density ratio), which RRT's probabilistic completeness needs. With probability
   ``goal_bias`` = 0.2 x_rand is the goal (the paper samples the goal, Sec. IV-D, without a rate; B-RRT and
   CA-RRT use the same rate: docs/design/rrt-defaults.md).
2. The extension from x_near (nearest by D) towards x_rand is the modified Algorithm 1: segment vectors
   as in :mod:`planner.planners.cepp` (``n_segments`` = 3: turn, run, turn is enough to reach any point
   with a Dubins car), N_t = 50 samples and N_iter = 20 iterations (100 and 50 when x_rand is the goal),
   two-layer elites: the eta_a = 25 samples with the smallest C_T (distance to x_rand), then the
   eta_b = 10 of those with the smallest running cost (J / T of the sample, the discrete-time objective of
   (8)). The CE stops early once the distribution has collapsed (every std < ``collapse_std``).
   Samples are cut at their first infeasible period, so every candidate is feasible. A sample's total
   turn sum_j |u_j| d_j is limited to ``max_turn`` = pi (see "Turn limit" below).
3. Only the first tau seconds of the best trajectory (the first of the eta_b elites of the last
   iteration; a sample that entered the goal disk wins over those that did not) are added to the tree,
   re-checked with the exact feasibility test. tau = 4 s (8 m, ~6 turning radii): long enough that about
   15 good extensions span the 113 m diagonal of the paper's scenarios, short enough that the tree keeps
   branching. A trajectory that reaches the goal region is added whole (``connect_goal``): truncating a
   solution of (8) would only force more extensions to re-find it.

Speed: one extension is one compiled call (:func:`planner.methods.ce.ce_extension`): sampling (the random
numbers come from the run's generator, in numpy's order), segment-to-control conversion, the fused
rollout / cost / feasibility of every sample, both elite layers and the Gaussian update, with no Python
between iterations. The parameters are the paper's; only the implementation is faster.

Turn limit. A sample's total turn sum_j |u_j| d_j is at most ``max_turn`` = pi: samples outside that set
are scaled back onto it (all u_j by one factor, like the box clipping; the update uses the effective
samples). A point outside the car's turning circles is reached by turning less than pi towards it and
going straight (closer points get the basic extension below), so the limit costs a CE extension nothing
it needs, and it removes most full 360-degree loops: without it, a sample that circles in the cheap ground
around x_near has the lower J / T of the paper's second elite layer, and tau keeps exactly the circling
part. The loop counts behind pi are in docs/design/cerrt-turn-limit.md.

Choices where the paper is silent (all parameters):

* ``steer_distance`` = 10 m: a target farther than this is moved onto the segment x_near -> x_rand at
  that distance. The CE horizon, and so its cost, grows with the target distance, and only tau = 4 s of
  it is kept; 10 m (5 s) still lets the optimiser see the cost map well beyond the kept part.
* ``elite_key`` = "mean_cost": the second elite layer ranks by the sample's J / T, the discrete-time
  objective of (8), as the paper says; "cost" ranks by J (docs/design/j-and-jt.md).
* ``max_turn`` = pi rad: the limit on a sample's total turn (see "Turn limit"); inf removes it.
* ``record_samples`` = 12: the last CE iteration of each successful extension (12 of its samples and its
  elites, as state trajectories) is kept in ``PlanResult.extras["ce_samples"]`` for recordings; 0 keeps
  nothing.
* ``close_distance`` = 2.5 m (about two turning radii of 1.28 m): below it the basic RRT extension (99
  fixed controls, 1 s) is used, as the paper does when "x_near and x_rand are too close"; a 3-segment CE
  cannot steer a car to a point inside its own turning circles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.methods import ce
from planner.methods.budget import Budget
from planner.model import kernel
from planner.model.result import PlanResult
from planner.planners.base import register
from planner.planners.cepp import coarse_objective, segments_to_controls
from planner.planners.rrt import BRRTParams, GrowingTree, RRTBase

__all__ = ["CERRT", "CERRTParams"]


@dataclass(frozen=True)
class CERRTParams(BRRTParams):
    """CE-RRT parameters. Paper values: max_extensions 500, N_t 50 / 100, N_iter 20 / 50, eta_a 25,
    eta_b 10, the 99 fixed controls of the basic extension. Our choices (module docstring): tau (s),
    n_segments, steer_distance (m), close_distance (m), accept_floor, goal_bias, smoothing, collapse_std
    (rad/s and s), segment duration bounds (s, and factors of T_0 / M), ce_resolution_m (m), max_turn
    (rad, a sample's total turn)."""

    n_samples: int = 50
    n_iterations: int = 20
    n_samples_goal: int = 100
    n_iterations_goal: int = 50
    eta_a: int = 25
    eta_b: int = 10
    tau: float = 4.0
    n_segments: int = 3
    steer_distance: float = 10.0
    close_distance: float = 2.5
    accept_floor: float = 0.1
    smoothing: float = 0.7
    collapse_std: float = 0.05
    d_min: float = 0.1
    d_init: tuple[float, float] = (0.5, 1.5)
    d_max_factor: float = 2.0
    ce_resolution_m: float = 0.1
    connect_goal: bool = True
    goal_bias: float = 0.2
    elite_key: str = "mean_cost"
    extension_duration: float = 1.0
    record_samples: int = 12
    max_turn: float = math.pi


@register("ce-rrt", CERRTParams)
class CERRT(RRTBase):
    """Algorithm 2: rejection-sampled x_rand, D-nearest node, CE extension with two-layer elites."""

    @staticmethod
    def compile_kernels() -> None:
        """Compile or load the compiled functions it calls now, not inside a deadline."""
        kernel.warm_up("rollout")
        ce.warm_up()

    def plan(self, scenario, rng: np.random.Generator, budget: Budget | None = None) -> PlanResult:
        result = super().plan(scenario, rng, budget)
        raw = result.extras.get("ce_samples")
        if raw:
            result.extras["ce_samples"] = _sample_records(scenario.objective, raw, self.params.n_segments)
        return result

    def new_stats(self) -> dict:
        return {
            "extensions": 0,
            "rollouts": 0,
            "failed_extensions": 0,
            "ce_extensions": 0,
            "basic_extensions": 0,
            "goal_extensions": 0,
            "ce_iterations": 0,
        }

    def sample(self, scenario, rng: np.random.Generator) -> tuple[np.ndarray, bool]:
        if rng.random() < self.params.goal_bias:
            return np.array(scenario.goal, dtype=float), True
        return self.sample_costmap(scenario, rng), False

    def sample_costmap(self, scenario, rng: np.random.Generator) -> np.ndarray:
        """x_rand (x, y) by rejection sampling on the cost map (item 1 of the module docstring)."""
        p = self.params
        lo, hi = scenario.costmap.value_range
        span = max(hi - lo, 1e-12)
        while True:  # rejection sampling on the cost map, 32 candidates at a time
            cand = scenario.world.sample_free(rng, 32)
            c = scenario.costmap.values_xy(cand[:, 0], cand[:, 1])
            accept = np.maximum(p.accept_floor, (hi - c) / span)
            ok = rng.random(len(cand)) < accept
            if ok.any():
                return cand[int(np.argmax(ok))]

    def extend(
        self,
        scenario,
        tree: GrowingTree,
        near: int,
        target: np.ndarray,
        is_goal: bool,
        rng: np.random.Generator,
        stats: dict,
    ):
        p = self.params
        obj = scenario.objective
        car = scenario.car
        x_near = tree.nodes[near]
        delta = target[:2] - x_near[:2]
        dist = float(np.hypot(*delta))
        if dist < p.close_distance:
            stats["basic_extensions"] += 1
            return super().extend(scenario, tree, near, target, is_goal, rng, stats)
        if dist > p.steer_distance:
            target = x_near[:2] + delta * (p.steer_distance / dist)
            dist = p.steer_distance
        stats["ce_extensions"] += 1
        stats["goal_extensions"] += int(is_goal)
        n, iters = (p.n_samples_goal, p.n_iterations_goal) if is_goal else (p.n_samples, p.n_iterations)
        m = p.n_segments
        seg = dist / car.speed / m
        u_max = min(p.u_max, car.max_turn_rate)
        lo = np.concatenate([np.full(m, -u_max), np.full(m, p.d_min)])
        hi = np.concatenate([np.full(m, u_max), np.full(m, p.d_max_factor * seg)])
        eta_a, eta_b = min(p.eta_a, n), min(p.eta_b, p.eta_a, n)
        coarse = coarse_objective(obj, p.ce_resolution_m)
        xs, length, reached, elites, best, n_iter = ce.ce_extension(
            coarse,
            x_near,
            target,
            lo,
            hi,
            (p.d_init[0] * seg, p.d_init[1] * seg),
            m,
            iters,
            eta_a,
            eta_b,
            p.smoothing,
            p.collapse_std,
            rng,
            n,
            rank_by_cost=p.elite_key == "cost",
            max_turn=p.max_turn,
        )
        stats["rollouts"] += n * n_iter
        stats["ce_iterations"] += n_iter
        keep = int(length[best])
        if not (reached[best] and p.connect_goal):
            keep = min(keep, max(1, round(p.tau / car.ts)))
        if keep == 0:
            return None
        u = segments_to_controls(xs[best : best + 1], m, car.ts)[0][0, :keep]
        # exact feasibility (the ranking used a coarser spacing)
        ev = kernel.evaluate(obj, x_near, u, stop_at_infeasible=True)
        k = int(ev.n_free[0])
        if k == 0:
            return None
        if p.record_samples:  # the segment vectors only; states for all extensions at the end of the run
            rows = np.linspace(0, n - 1, min(p.record_samples, n)).round().astype(np.intp)
            stats.setdefault("ce_samples", []).append(
                {
                    "step": tree.size,
                    "start": x_near.copy(),
                    "samples": (xs[rows], length[rows]),
                    "elites": (xs[elites], length[elites]),
                }
            )
        return u[:k].copy(), ev.states[0, : k + 1].copy(), float(ev.step_cost[0, :k].sum())


def _sample_records(objective, raw: list[dict], n_segments: int, n_points: int = 30) -> list[dict]:
    """The recording form of the CE samples kept per extension (``PlanResult.extras["ce_samples"]``): for
    each, its step, and its samples and elites as state trajectories (float32 (n, <= n_points, 3), each held
    at its own end, decimated to at most ``n_points`` states). One kernel call for the whole run."""
    groups = [(i, key, rec["start"], *rec[key]) for i, rec in enumerate(raw) for key in ("samples", "elites")]
    xs = np.vstack([g[3] for g in groups])
    lens = np.concatenate([g[4] for g in groups])
    starts = np.repeat(np.array([g[2] for g in groups]), [len(g[4]) for g in groups], axis=0)
    u, _ = segments_to_controls(xs, n_segments, objective.car.ts)
    k = max(int(lens.max()), 1)
    states = kernel.evaluate(objective, starts, u[:, :k], np.minimum(lens, k)).states
    out = [{"step": int(rec["step"])} for rec in raw]
    row = 0
    for i, key, _, _, glens in groups:
        top = int(glens.max())
        idx = np.minimum(np.linspace(0, top, min(n_points, top + 1)).round().astype(np.intp)[None, :], glens[:, None])
        rows = np.arange(row, row + len(glens))
        out[i][key] = states[rows[:, None], idx].astype(np.float32)
        row += len(glens)
    return out
