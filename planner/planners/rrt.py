"""RRT planners of Suh & Oh: the basic RRT (B-RRT, Sec. II-B) and the cost-aware RRT (CA-RRT, refs [10],
[11], [13]), plus the tree machinery that CE-RRT shares.

Shared rules (the paper is silent on them; each is a parameter):

* Goal bias: x_rand is the goal with probability ``goal_bias`` = 0.2, otherwise uniform over the free
  space (workspace minus soft-obstacle zones). The paper samples the goal without giving a rate; B-RRT,
  CA-RRT and CE-RRT use the same one, so that the comparison is not confounded by it. 0.2 rather than the
  usual 0.1: lower mean J and shorter runs for all three (docs/design/rrt-defaults.md).
* Node selection uses the metric D of Sec. IV-C. A random point has no heading; we give it, for each
  node, the bearing from that node (``bearing_heading``), so D's heading term counts how far a node must
  turn to face x_rand. Without it the nearest node is often one pointing away from x_rand, which a
  Dubins car with a 1.28 m turning radius cannot extend towards.
* Extension of B-RRT: each of the 99 controls of Sec. IV-D applied for ``extension_duration`` = 2.0 s
  (20 periods, 4 m of arc, about 3 turning radii: long enough to turn 180 degrees, short enough for the
  tree to bend around the obstacles; with 1.0 s far fewer runs reach the goal within the extension cap,
  docs/design/rrt-defaults.md). Every candidate is truncated at its first infeasible period
  (Evaluation.feasible_prefix); the kept control is the one whose (truncated) end is nearest to x_rand
  by D (position only, x_rand has no heading).
* Goal: an added edge whose states enter the goal disk is cut at the first state inside; the run stops.
* A node whose extension fails ``max_node_failures`` = 3 times (nothing feasible: it is stuck facing a
  soft-obstacle zone) is no longer selected.
* A run that hits the extension cap or the budget returns the path to the node nearest the goal (a
  feasible, unsuccessful result), so failures are counted rather than hidden.

CA-RRT rule (cost to come plus segment cost weighed against distance, in the spirit of Urmson & Simmons'
quality-biased selection and Ferguson & Stentz's cost-based RRT):

* node: among the ``k_nearest`` = 3 nodes nearest to x_rand by D, the one minimising
  g(node) + h(node, x_rand), g the cost to come (integral of C, cost x s) and h the straight-line
  estimate of the cost from the node to x_rand: |p - x_rand| / v times the mean running cost C at
  ``line_points`` = 8 points on the segment. Restricting to the k nearest keeps RRT's Voronoi bias
  (exploration); the cost term picks, among nearby nodes, the one with the cheaper history.
* control: among the 99 candidates, the one minimising segment cost + h(end, x_rand): the estimated
  cost of reaching x_rand through that control, so distance still matters (h grows with it) but cheap
  detours win over expensive straight lines.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.methods.budget import Budget
from planner.methods.metric import DistanceMetric
from planner.model import kernel
from planner.model.dubins import PAPER_MAX_TURN_RATE
from planner.model.result import PlanResult, Tree, result_from_controls
from planner.planners.base import register

__all__ = [
    "BRRTParams",
    "BasicRRT",
    "CARRTParams",
    "CostAwareRRT",
    "GrowingTree",
    "RRTBase",
    "basic_extension",
    "fixed_controls",
    "line_cost",
]


def fixed_controls(n: int = 99, u_max: float = PAPER_MAX_TURN_RATE) -> np.ndarray:
    """The paper's fixed control set: n angular velocities (rad/s) evenly spaced over [-u_max, u_max]."""
    return np.linspace(-u_max, u_max, n)


class GrowingTree:
    """Amortised-growth tree: nodes (x m, y m, theta rad), parents, cost to come J (cost x s), and for
    each node the edge into it as states (L+1, 3) (starting at the parent) and controls (L,) rad/s."""

    def __init__(self, root: np.ndarray, capacity: int = 512) -> None:
        self.nodes = np.empty((capacity, 3))
        self.parents = np.empty(capacity, dtype=np.intp)
        self.cost = np.empty(capacity)
        self.nodes[0] = root
        self.parents[0] = -1
        self.cost[0] = 0.0
        self.edges: list[np.ndarray] = [np.asarray(root, dtype=float).reshape(1, 3)]
        self.edge_controls: list[np.ndarray] = [np.empty(0)]
        self.failures = np.zeros(capacity, dtype=np.intp)
        self.size = 1

    def add(self, parent: int, states: np.ndarray, controls: np.ndarray, segment_cost: float) -> int:
        if self.size == self.nodes.shape[0]:
            grow = self.nodes.shape[0]
            self.nodes = np.concatenate([self.nodes, np.empty((grow, 3))])
            self.parents = np.concatenate([self.parents, np.empty(grow, dtype=np.intp)])
            self.cost = np.concatenate([self.cost, np.empty(grow)])
            self.failures = np.concatenate([self.failures, np.zeros(grow, dtype=np.intp)])
        i = self.size
        self.nodes[i] = states[-1]
        self.parents[i] = parent
        self.cost[i] = self.cost[parent] + segment_cost
        self.edges.append(states)
        self.edge_controls.append(controls)
        self.size += 1
        return i

    @property
    def active_nodes(self) -> np.ndarray:
        return self.nodes[: self.size]

    def path_controls(self, node: int) -> np.ndarray:
        """Controls (K,) rad/s from the root to ``node``."""
        parts = []
        while node > 0:
            parts.append(self.edge_controls[node])
            node = int(self.parents[node])
        return np.concatenate(parts[::-1]) if parts else np.empty(0)

    def freeze(self) -> Tree:
        return Tree(self.nodes[: self.size].copy(), self.parents[: self.size].copy(), list(self.edges))


def line_cost(objective, p_from: np.ndarray, p_to: np.ndarray, n_points: int = 8) -> np.ndarray:
    """Straight-line estimate (cost x s) of the cost from points (M, 2) to one point (2,): distance / v
    times the mean running cost at ``n_points`` midpoints of equal sub-segments. Shape (M,)."""
    t = (np.arange(n_points) + 0.5) / n_points
    d = p_to[None, :2] - p_from[:, :2]
    x = p_from[:, 0, None] + t * d[:, 0, None]
    y = p_from[:, 1, None] + t * d[:, 1, None]
    c = objective.running_cost_xy(x, y).mean(axis=1)
    return c * np.hypot(d[:, 0], d[:, 1]) / objective.car.speed


def basic_extension(
    objective,
    x_near: np.ndarray,
    target: np.ndarray,
    controls: np.ndarray,
    n_steps: int,
    metric: DistanceMetric,
    cost_weighted: bool = False,
    line_points: int = 8,
):
    """Apply each fixed control for ``n_steps`` periods from ``x_near`` (one batched rollout), truncate
    each at its first infeasible period and keep the best: nearest end to ``target`` (x, y) by D, or with
    ``cost_weighted`` the least segment cost + straight-line cost to go (CA-RRT).

    Returns (controls (L,), states (L+1, 3), segment cost (cost x s)), or None if no candidate moves.
    """
    u = np.repeat(controls[:, None], n_steps, axis=1)
    ev = kernel.evaluate(objective, x_near, u, stop_at_infeasible=True)
    pre = ev.n_free
    ok = pre > 0
    if not ok.any():
        return None
    rows = np.arange(len(controls))
    ends = ev.states[rows, pre]
    if cost_weighted:
        score = ev.prefix_cost(pre) + line_cost(objective, ends, target, line_points)
    else:
        score = metric(ends, np.array([target[0], target[1], np.nan]))
    score = np.where(ok, score, np.inf)
    j = int(np.argmin(score))
    k = int(pre[j])
    return u[j, :k].copy(), ev.states[j, : k + 1].copy(), float(ev.step_cost[j, :k].sum())


@dataclass(frozen=True)
class BRRTParams:
    """B-RRT parameters. n_controls and u_max (rad/s) are the paper's; the rest are our choices (module
    docstring): goal_bias (probability), extension_duration (s), metric weights of D (Sec. IV-C)."""

    max_extensions: int = 500
    n_controls: int = 99
    u_max: float = PAPER_MAX_TURN_RATE
    goal_bias: float = 0.2
    extension_duration: float = 2.0
    bearing_heading: bool = True
    w_a: float = 1.0
    w_a_near: float = 10.0
    eps_b: float = 9.0
    max_node_failures: int = 3


@dataclass(frozen=True)
class CARRTParams(BRRTParams):
    """CA-RRT parameters: B-RRT's plus k_nearest (nodes considered) and line_points (cost-to-go estimate)."""

    k_nearest: int = 3
    line_points: int = 8


class RRTBase:
    """The RRT loop shared by B-RRT, CA-RRT and CE-RRT; subclasses override sampling, selection, extension."""

    name = "rrt"
    budget_use = "stops"  # a run stopped by its budget returns no path to the goal (planner.planners.base)

    def __init__(self, params) -> None:
        self.params = params
        self.metric = DistanceMetric(1.0, params.w_a, params.w_a_near, params.eps_b)
        self.compile_kernels()

    @staticmethod
    def compile_kernels() -> None:
        """Compile or load the compiled functions it calls now, not inside a deadline."""
        kernel.warm_up("rollout")

    # -- hooks ----------------------------------------------------------------------------------------
    def sample(self, scenario, rng: np.random.Generator) -> tuple[np.ndarray, bool]:
        """x_rand (x, y) in m and whether it is the goal."""
        if rng.random() < self.params.goal_bias:
            return np.array(scenario.goal, dtype=float), True
        return scenario.world.sample_free(rng, 1)[0], False

    def distances(self, tree: GrowingTree, target: np.ndarray) -> np.ndarray:
        nodes = tree.active_nodes
        if self.params.bearing_heading:
            heading = np.arctan2(target[1] - nodes[:, 1], target[0] - nodes[:, 0])
        else:
            heading = np.full(len(nodes), np.nan)
        d = self.metric(
            nodes,
            np.column_stack(
                [np.broadcast_to(target[0], heading.shape), np.broadcast_to(target[1], heading.shape), heading]
            ),
        )
        # a node whose extensions keep failing (stuck against a zone) is retired, so a goal-biased
        # sample does not pick it again and again; the root is never retired
        dead = tree.failures[: tree.size] >= self.params.max_node_failures
        dead[0] = False
        return np.where(dead, np.inf, d)

    def select(self, scenario, tree: GrowingTree, target: np.ndarray) -> int:
        return int(np.argmin(self.distances(tree, target)))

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
        n_steps = max(1, round(self.params.extension_duration / scenario.car.ts))
        stats["rollouts"] += self.params.n_controls
        return basic_extension(
            scenario.objective, tree.nodes[near], target, self._controls(scenario), n_steps, self.metric
        )

    def new_stats(self) -> dict:
        return {"extensions": 0, "rollouts": 0, "failed_extensions": 0}

    def _controls(self, scenario) -> np.ndarray:
        u_max = min(self.params.u_max, scenario.car.max_turn_rate)
        return fixed_controls(self.params.n_controls, u_max)

    # -- loop -----------------------------------------------------------------------------------------
    def step(
        self, scenario, tree: GrowingTree, target: np.ndarray, is_goal: bool, rng: np.random.Generator, stats: dict
    ) -> tuple[int, np.ndarray, np.ndarray, float, bool] | None:
        """One extension towards ``target``: select x_near, extend it, and cut the new edge at its first state
        inside the goal disk. Returns (x_near's index, controls, states, the edge's cost, whether it reached
        the goal), or None when the extension failed (counted in ``stats`` and on the node)."""
        near = self.select(scenario, tree, target)
        stats["extensions"] += 1
        out = self.extend(scenario, tree, near, target, is_goal, rng, stats)
        if out is None:
            stats["failed_extensions"] += 1
            tree.failures[near] += 1
            return None
        u, states, seg_cost = out
        obj = scenario.objective
        inside = obj.in_goal(states[1:])
        reached = bool(inside.any())
        if reached:
            k = int(np.argmax(inside)) + 1
            if k < len(u):
                seg_cost = float(kernel.evaluate(obj, states[0], u[:k]).step_cost.sum())
            u, states = u[:k], states[: k + 1]
        return near, u, states, seg_cost, reached

    def plan(self, scenario, rng: np.random.Generator, budget: Budget | None = None) -> PlanResult:
        budget = budget if budget is not None else Budget()
        tree = GrowingTree(np.array(scenario.start, dtype=float))
        stats = self.new_stats()
        reached = -1
        unfinished = False
        for _ in range(self.params.max_extensions):
            if budget.expired():
                unfinished = True
                break
            target, is_goal = self.sample(scenario, rng)
            out = self.step(scenario, tree, target, is_goal, rng, stats)
            if out is None:
                continue
            near, u, states, seg_cost, at_goal = out
            node = tree.add(near, states, u, seg_cost)
            if at_goal:
                reached = node
                break
        if reached < 0:
            # the node nearest the goal: a feasible but unsuccessful plan, reported as such
            d = np.hypot(tree.active_nodes[:, 0] - scenario.goal[0], tree.active_nodes[:, 1] - scenario.goal[1])
            best = int(np.argmin(d))
        else:
            best = reached
        stats.update(
            tree_size=tree.size, unfinished=unfinished, wall_time_s=budget.elapsed(), reached_goal=reached >= 0
        )
        samples = stats.pop("ce_samples", None)
        return result_from_controls(
            self.name,
            self.params,
            scenario,
            tree.path_controls(best),
            stats=stats,
            tree=tree.freeze(),
            extras={"ce_samples": samples} if samples else None,
        )


@register("b-rrt", BRRTParams)
class BasicRRT(RRTBase):
    """B-RRT (Sec. II-B): nearest node by D, best of the 99 fixed controls by D."""


@register("ca-rrt", CARRTParams)
class CostAwareRRT(RRTBase):
    """CA-RRT: cost-to-come plus straight-line cost-to-go among the k nearest nodes; segment cost plus
    cost-to-go among the 99 controls (module docstring)."""

    def select(self, scenario, tree: GrowingTree, target: np.ndarray) -> int:
        d = self.distances(tree, target)
        k = min(self.params.k_nearest, len(d))
        cand = np.argpartition(d, k - 1)[:k] if k < len(d) else np.arange(len(d))
        cand = np.sort(cand)  # a fixed order so ties break the same way every run
        score = tree.cost[cand] + line_cost(scenario.objective, tree.nodes[cand], target, self.params.line_points)
        return int(cand[np.argmin(score)])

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
        n_steps = max(1, round(self.params.extension_duration / scenario.car.ts))
        stats["rollouts"] += self.params.n_controls
        return basic_extension(
            scenario.objective,
            tree.nodes[near],
            target,
            self._controls(scenario),
            n_steps,
            self.metric,
            cost_weighted=True,
            line_points=self.params.line_points,
        )
