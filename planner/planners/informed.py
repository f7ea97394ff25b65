"""``ce-rrt-informed``: CE-RRT that learns from its incumbent.

The paper's CE-RRT (:mod:`planner.planners.cerrt`) stops at its first path to the goal, and every run of
the deadline protocol starts again from nothing, so the route a run finds is left to chance, and
refinement cannot change routes (docs/design/informed-cerrt.md has the counts). This planner grows one
CE-RRT tree (the paper's sampling, D-nearest selection and CE extension, the same parameters) for its
whole budget and lets what it has found steer what it does next.

It is anytime (``budget_use = "anytime"``: one call improves its plan until the budget ends, with its
best-so-far curve in ``stats["anytime"]``, see :mod:`planner.methods.anytime`). That is this planner's way of
letting later runs reuse what earlier ones found: within the call the tree, the incumbent, the routes and
their refined plans persist from one solution to the next, instead of being handed from run to run by
the protocol (a protocol run that starts after this one ends starts afresh). Each choice is a parameter:

* **Admissible bounds** (``field_resolution`` = 0.2 m): the fast-marching cost-to-go T_goal and
  cost-to-come T_start of :mod:`planner.methods.fields` (heading-free, so lower bounds of the cost of any
  feasible path between a point and the goal, or the start and a point), scaled by 1 -
  ``heuristic_margin`` = 0.98, which covers the 0.2 m grid's overestimate next to zones
  (docs/design/lower-bound.md). Computed inside the budget.
* **Pruning** (``prune``): once a solution exists, an extension whose new node has g + T_goal >= J_prune
  is discarded and nodes with g + T_goal >= J_prune are no longer selected (g: the cost-to-come along the
  tree): nothing through them can beat J_prune, the cost of the ``routes``-th best route found (the
  incumbent's when ``routes`` = 1) or, while fewer routes are known, the incumbent's times 1 +
  ``route_slack`` = 1.1 (so the tree keeps room for other routes).
* **Informed sampling** (``informed_rate`` = 0.7): with that probability, when x_rand is not the goal, it
  is drawn uniformly from the informed set {p : T_start(p) + T_goal(p) < J_prune} (a node of the fields'
  grid in the set, jittered within its cell, kept if free): the points a path through which could beat
  J_prune. Otherwise, by the paper's rejection sampling on the cost map (which keeps the planner
  probabilistically complete). Before the first solution the set is the corridor T_start + T_goal <
  (1 + ``corridor``) T_goal(start), ``corridor`` = 0.02 (0: the paper's sampling until then).
* **Geodesic connections** (``connect_rate`` = 0.1): the root, and each new node with that probability,
  tries to reach the goal along the geodesic of T_goal from its pose (:mod:`planner.methods.geodesic`: steepest
  descent of the field, pure pursuit with each of ``lookaheads``, the cheapest feasible tracked plan); a
  success is a solution (the tree's path to the node, then the tracked geodesic). CE extensions steer to
  points a few metres away, and a path of them stays far above the bound, which the refinement, a local
  method, mostly keeps; a tracked geodesic is close to the best path from its node. The tree explores
  (routes, headings) and the field finishes. The root's connection
  is the first answer; when every look-ahead cut a zone's corner it is repaired by the refinement.
* **Routes** (``routes`` = 3): a solution's route is its :func:`~planner.model.routes.route_signature` (which
  side of each obstacle it passes). A solution on a new route, or one cheaper before refinement than its
  route's refined plan, is refined (:func:`planner.methods.refine.refine_controls`, the ``refine_`` parameters);
  the incumbent's route is then deep refined once (``deep_iterations`` = 300 per stage of
  ``deep_blocks`` = (2, 1), as in ``geodesic-refined``; 0 skips it). The k cheapest distinct routes set
  J_prune.
* **Grafting** (``graft``): the refined incumbent is added to the tree as a chain of nodes every tau
  seconds (with its exact cost-to-come), so that later extensions branch from the best route known rather
  than from the raw path it came from: the incumbent's nodes are reused.
* **Elites ranked by J** (``elite_key`` = "cost", the paper's "mean_cost" ranks by J / T): J is what the
  refinement, the pruning and the incumbent minimise; J / T favours detours through cheap ground (the
  loops of :mod:`planner.planners.cerrt`).
* **Work limits**: ``max_extensions`` = 3000 extensions in all (the paper's 500 is per run), and
  ``patience`` = 400 extensions without a cheaper incumbent (after the first solution) end the call
  early; without a budget these make a run deterministic, bit for bit.

Not reused: the CE distributions of earlier extensions. An extension's CE starts from the uniform
distribution over its segment box, as the paper's: a distribution learnt for one (node, target) pair
describes controls relative to that node's heading and that target's distance, and what the incumbent
teaches (where good paths run) reaches the extensions through the informed set and the pruning instead.

``record_samples`` defaults to 0 here (the paper's planner keeps the CE samples of every extension for
recordings; a long anytime run makes thousands).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from planner.methods.anytime import AnytimeBudget, Incumbent
from planner.methods.budget import Budget
from planner.methods.fields import cost_to_come, cost_to_go
from planner.methods.geodesic import geodesic_plans
from planner.methods.refine import RefineFields, RefineParams, refine_controls
from planner.model import kernel
from planner.model.result import PlanResult, result_from_controls
from planner.model.routes import route_signature
from planner.planners.base import FRACTION, NON_NEGATIVE, register
from planner.planners.cerrt import CERRT, CERRTParams
from planner.planners.rrt import GrowingTree

__all__ = ["InformedCERRT", "InformedCERRTParams"]


@dataclass(frozen=True)
class InformedParams(CERRTParams):
    """CE-RRT's parameters (the paper's values, but elite_key "cost", max_extensions 3000 in all,
    record_samples 0) and this planner's (module docstring): field_resolution (m), heuristic_margin
    (fraction), prune, informed_rate (probability), corridor (fraction of the bound), connect_rate
    (probability), lookaheads (m), routes (count), route_slack (fraction), graft, deep_iterations,
    deep_blocks (periods), patience (extensions), reserve_s (s)."""

    max_extensions: int = 3000
    record_samples: int = 0
    elite_key: str = "cost"
    field_resolution: float = 0.2
    heuristic_margin: float = 0.02
    prune: bool = True
    informed_rate: float = 0.7
    corridor: float = 0.02
    connect_rate: float = 0.1
    lookaheads: tuple[float, ...] = (0.5, 1.0, 1.5, 2.0, 3.0)
    routes: int = 3
    route_slack: float = 0.1
    graft: bool = True
    deep_iterations: int = 300
    deep_blocks: tuple[int, ...] = (2, 1)
    patience: int = 400
    reserve_s: float = 0.05

    RANGES: ClassVar[dict] = {
        "heuristic_margin": FRACTION,
        "informed_rate": FRACTION,
        "connect_rate": FRACTION,
        "corridor": NON_NEGATIVE,
        "route_slack": NON_NEGATIVE,
        "deep_iterations": NON_NEGATIVE,
        "reserve_s": NON_NEGATIVE,
    }


@dataclass(frozen=True)
class InformedCERRTParams(RefineFields, InformedParams):
    """The informed search's parameters, then the refinement's (:class:`~planner.methods.refine.RefineFields`)."""


class _Bounds:
    """The admissible bounds k T_goal and k T_start (k = 1 - heuristic_margin) on one node grid, and the
    informed set's nodes for a threshold (kept until the threshold changes)."""

    def __init__(self, scenario, resolution: float, margin: float) -> None:

        self.goal = cost_to_go(scenario, resolution)
        self.start = cost_to_come(scenario, resolution)
        self.k = 1.0 - margin
        free = self.goal.free & self.start.free
        self.total = np.where(free, self.k * (self.goal.values + self.start.values), np.inf).ravel()
        self.root = self.to_go(np.array(scenario.start[:2], dtype=float))
        self._threshold: float | None = None
        self._nodes = np.empty(0, dtype=np.intp)

    def to_go(self, xy: np.ndarray) -> float:
        return self.k * float(self.goal.at_xy(np.array(xy[0]), np.array(xy[1])))

    def informed_nodes(self, threshold: float) -> np.ndarray:
        if threshold != self._threshold:
            self._threshold = threshold
            self._nodes = np.flatnonzero(self.total < threshold)
        return self._nodes


@dataclass
class _Route:
    """A route's cheapest plan so far (controls (K,) rad/s, J) and whether it was deep refined."""

    controls: np.ndarray
    cost: float
    deep: bool = False


@dataclass
class _Run:
    """The state of one call: tree, bounds, routes, incumbent, counters."""

    scenario: object
    params: object
    clock: AnytimeBudget
    incumbent: Incumbent
    bounds: _Bounds
    tree: GrowingTree
    alive: np.ndarray
    to_go: list[float]
    stats: dict
    routes: dict[tuple, _Route] = field(default_factory=dict)

    def threshold(self) -> float:
        """J_prune (module docstring); before any solution the corridor's bound (inf without one)."""
        p = self.params
        costs = sorted(r.cost for r in self.routes.values())
        if not costs:
            return (1.0 + p.corridor) * self.bounds.root if p.corridor > 0 else math.inf
        if len(costs) >= p.routes:
            return costs[p.routes - 1]
        return (1.0 + p.route_slack) * costs[0]


@register("ce-rrt-informed", InformedCERRTParams)
class InformedCERRT(CERRT):
    """CE-RRT with admissible pruning, informed sampling, geodesic connections, refined routes and grafting
    (see the module docstring)."""

    budget_use: ClassVar[str] = "anytime"

    def __init__(self, params=None) -> None:
        super().__init__(params if params is not None else InformedCERRTParams())
        self._run: _Run | None = None

    def refine_params(self) -> RefineParams:
        """The refinement's parameters (checked when the planner is made)."""
        return self.params.refinement()

    def distances(self, tree: GrowingTree, target: np.ndarray) -> np.ndarray:
        """D to every node (the paper's selection), inf for the nodes pruned (they cannot lead to a plan
        below J_prune)."""
        d = super().distances(tree, target)
        if self._run is not None:
            d = np.where(self._run.alive[: tree.size], d, np.inf)
        return d

    # ------------------------------------------------------------------------------------------- the loop
    def plan(self, scenario, rng: np.random.Generator, budget: Budget | None = None) -> PlanResult:
        budget = budget if budget is not None else Budget(None)
        p = self.params
        t0 = budget.elapsed()
        clock = AnytimeBudget(budget, p.reserve_s)
        stats = self.new_stats()
        stats.update(
            pruned=0,
            informed_samples=0,
            solutions=0,
            refinements=0,
            grafted=0,
            connections=0,
            connected=0,
            repaired=False,
        )
        start = np.array(scenario.start, dtype=float)
        if clock.expired():  # a budget already over: nothing is started
            stats.pop("ce_samples", None)
            stats.update(
                tree_size=1,
                wall_time_s=budget.elapsed() - t0,
                reached_goal=False,
                unfinished=True,
                stopped_by_budget=True,
                anytime=[],
                anytime_labels=[],
                routes={},
                reserve_s=clock.reserve_s,
            )
            return result_from_controls(
                self.name,
                p,
                scenario,
                np.zeros(0),
                stats=stats,
                tree=GrowingTree(start).freeze(),
                extras={"anytime_controls": []},
            )
        bounds = _Bounds(scenario, p.field_resolution, p.heuristic_margin)
        stats["field_time_s"] = budget.elapsed() - t0
        run = _Run(
            scenario,
            p,
            clock,
            Incumbent(clock),
            bounds,
            GrowingTree(start),
            np.ones(512, dtype=bool),
            [bounds.root],
            stats,
        )
        self._run = run
        try:
            if p.connect_rate > 0 and not clock.expired():
                self._connect(run, 0, repair=True)
            ext_s = 0.0
            since = 0  # extensions since the incumbent last improved
            while stats["extensions"] < p.max_extensions and since < p.patience:
                tic = budget.elapsed()
                if clock.expired(ahead_s=1.5 * ext_s):
                    break
                before = run.incumbent.cost
                self._iterate(run, rng)
                ext_s = max(budget.elapsed() - tic, 0.9 * ext_s)
                if run.incumbent.controls is not None:  # patience counts from the first solution on
                    since = 0 if run.incumbent.cost < before else since + 1
        finally:
            self._run = None
        tree, inc = run.tree, run.incumbent
        stats.update(
            tree_size=tree.size,
            wall_time_s=budget.elapsed() - t0,
            reached_goal=inc.controls is not None,
            unfinished=clock.stopped and inc.controls is None,
            stopped_by_budget=clock.stopped,
            anytime=[list(c) for c in inc.curve],
            anytime_labels=list(inc.labels),
            routes={str(s): r.cost for s, r in run.routes.items()},
            reserve_s=clock.reserve_s,
            threshold=run.threshold(),
        )
        stats.pop("ce_samples", None)
        if inc.controls is not None:
            controls = inc.controls
        else:  # the node nearest the goal: a feasible, unsuccessful plan, reported as such
            d = np.hypot(tree.active_nodes[:, 0] - scenario.goal[0], tree.active_nodes[:, 1] - scenario.goal[1])
            controls = tree.path_controls(int(np.argmin(d)))
        return result_from_controls(
            self.name,
            p,
            scenario,
            controls,
            stats=stats,
            tree=tree.freeze(),
            extras={"anytime_controls": list(inc.plans)},
        )

    def _iterate(self, run: _Run, rng: np.random.Generator) -> None:
        """One extension: sample, select, extend, prune; a solution or a connection when it comes."""
        p, sc, stats, tree = self.params, run.scenario, run.stats, run.tree
        limit = run.threshold()
        target, is_goal = None, False
        if rng.random() < p.goal_bias:
            target, is_goal = np.array(sc.goal, dtype=float), True
        elif math.isfinite(limit) and rng.random() < p.informed_rate:
            target = self._informed_sample(run, rng, limit)
            stats["informed_samples"] += target is not None
        if target is None:
            target = self.sample_costmap(sc, rng)
        out = self.step(sc, tree, target, is_goal, rng, stats)
        if out is None:
            return
        near, u, states, seg, reached = out
        g = float(tree.cost[near]) + seg
        h = 0.0 if reached else run.bounds.to_go(states[-1, :2])
        if p.prune and run.routes and g + h >= limit:
            stats["pruned"] += 1
            return
        node = self._add(run, near, states, u, seg, alive=not reached)
        if reached:
            controls = tree.path_controls(node)
            self._solution(run, controls, g, sc.car.rollout(np.array(sc.start), controls)[0], "tree")
        elif p.connect_rate > 0 and rng.random() < p.connect_rate:
            self._connect(run, node)

    def _informed_sample(self, run: _Run, rng: np.random.Generator, threshold: float) -> np.ndarray | None:
        """x_rand uniform over the informed set {T_start + T_goal < threshold} (None when the set is empty or
        8 draws in a row were not free)."""
        nodes = run.bounds.informed_nodes(threshold)
        if not len(nodes):
            return None
        g = run.bounds.goal
        nx = g.values.shape[1]
        x0, _, y0, _ = g.extent
        for _ in range(8):
            iy, ix = divmod(int(nodes[rng.integers(len(nodes))]), nx)
            pt = np.array([x0 + ix * g.h, y0 + iy * g.h]) + rng.uniform(-0.5 * g.h, 0.5 * g.h, 2)
            if bool(run.scenario.world.is_free_xy(pt[:1], pt[1:])[0]):
                return pt
        return None

    @staticmethod
    def _add(run: _Run, parent: int, states: np.ndarray, u: np.ndarray, seg: float, alive: bool) -> int:
        node = run.tree.add(parent, states, u, seg)
        if node >= len(run.alive):
            run.alive = np.concatenate([run.alive, np.ones(len(run.alive), dtype=bool)])
        run.to_go.append(run.bounds.to_go(states[-1, :2]))
        run.alive[node] = alive
        return node

    # ------------------------------------------------------------------------------------------ solutions
    def _connect(self, run: _Run, node: int, repair: bool = False) -> None:
        """The tracked geodesic of T_goal from ``node``'s pose; a solution if one look-ahead is feasible
        (else, with ``repair``, the refinement's repair of the shortest look-ahead's plan)."""

        sc, tree = run.scenario, run.tree
        run.stats["connections"] += 1
        cands = geodesic_plans(sc, run.bounds.goal, self.params.lookaheads, start=tree.nodes[node])
        feasible = [c for c in cands if c.feasible]
        head = tree.path_controls(node)
        g = float(tree.cost[node])
        if feasible:
            best = min(feasible, key=lambda c: c.cost)
            u, cost = np.concatenate([head, best.controls]), g + best.cost
        elif repair and cands and not run.clock.expired():
            raw = np.concatenate([head, min(cands, key=lambda c: c.lookahead).controls])
            out = refine_controls(sc, raw, run.clock, self.refine_params(), partial=False, repair=True)
            if not out.improved:
                return
            u, cost = out.controls, out.cost
            run.stats["repaired"] = True
        else:
            return
        if self.params.prune and run.routes and cost >= run.threshold():
            return
        run.stats["connected"] += 1
        self._solution(run, u, cost, sc.car.rollout(np.array(sc.start), u)[0], "geodesic connection")

    def _offer(self, run: _Run, u: np.ndarray, cost: float, label: str) -> None:
        if run.incumbent.offer(u, cost, label):
            budget = run.clock.budget
            t = budget.elapsed()
            run.scenario.objective.plan_metrics(np.array(run.scenario.start), run.incumbent.controls)
            run.clock.reserve(2.0 * (budget.elapsed() - t))  # what returning it costs, twice

    def _solution(self, run: _Run, u: np.ndarray, raw: float, states: np.ndarray, label: str) -> None:
        """A path to the goal (controls (K,), J): offered as it is; refined if it is on a new route or
        cheaper than its route's plan; then the incumbent's route deep refined once and grafted."""

        p, sc, clock = self.params, run.scenario, run.clock
        run.stats["solutions"] += 1
        self._offer(run, u, raw, label)
        sig = route_signature(sc, states)
        known = run.routes.get(sig)
        if (known is not None and raw >= known.cost) or clock.expired():
            return
        run.stats["refinements"] += 1
        out = refine_controls(
            sc, u, clock, self.refine_params(), partial=False, on_improve=lambda v, c: self._offer(run, v, c, "refined")
        )
        plan = _Route(out.controls, out.cost) if out.improved else _Route(u, raw)
        if known is None or plan.cost < known.cost:
            run.routes[sig] = plan
        best_sig = min(run.routes, key=lambda s: run.routes[s].cost)
        best = run.routes[best_sig]
        if p.deep_iterations and not best.deep and not clock.expired():
            deep = dataclasses.replace(
                self.refine_params(),
                blocks=tuple(p.deep_blocks),
                iterations=p.deep_iterations,
                polish_iterations=p.deep_iterations,
            )
            out = refine_controls(
                sc,
                best.controls,
                clock,
                deep,
                partial=False,
                on_improve=lambda v, c: self._offer(run, v, c, "deep refined"),
            )
            if out.improved:
                best.controls, best.cost = out.controls, out.cost
            best.deep = not clock.expired()
        if p.graft and best_sig == sig:
            self._graft(run, best.controls)
        if p.prune:  # the threshold fell: retire the nodes that can no longer beat it
            n = run.tree.size
            run.alive[:n] &= run.tree.cost[:n] + np.asarray(run.to_go) < run.threshold()
            run.alive[0] = True

    def _graft(self, run: _Run, u: np.ndarray) -> None:
        """The plan's trajectory into the tree: a chain of nodes every tau seconds from the root (the last
        piece, into the goal disk, is not a node to extend from)."""
        sc = run.scenario
        ev = kernel.evaluate(sc.objective, np.array(sc.start, dtype=float), u)
        states, step = ev.states[0], ev.step_cost[0]
        every = max(1, round(self.params.tau / sc.car.ts))
        parent, k = 0, 0
        while k + every < len(u):
            parent = self._add(
                run,
                parent,
                states[k : k + every + 1].copy(),
                u[k : k + every].copy(),
                float(step[k : k + every].sum()),
                True,
            )
            k += every
            run.stats["grafted"] += 1
