"""Lattice A*: the feasible near-optimal reference (``lattice-astar``).

A* over (x, y, theta) whose edges are Dubins-car motion primitives: arcs of constant turn rate
u = m dtheta / (n t_s) (m whole heading bins in n control periods, |u| <= u_max) and straight segments.
Headings stay exactly on the bins theta_0 + k dtheta (offset by the start heading), positions are
continuous (hybrid A*): a node keeps the exact end pose of its primitive chain, and one node per
(position cell, heading bin) survives, the cheapest. The plan is therefore a real control sequence at t_s,
and the search's J is the objective's J (same exact arcs, same Simpson rule, same feasibility test),
up to round-off; the result is rescored by :func:`result_from_controls` like every planner's.

The heuristic is the fast-marching cost-to-go from the goal disk (:mod:`planner.methods.fields`), which ignores
the heading and the turning limit: admissible up to its discretisation error (at 0.1 m it overestimates
by up to ~0.3 % next to zones, so the plan may be that much above the lattice optimum). Hybrid A*'s
one-node-per-cell pruning is the other approximation. The defaults (64 heading bins, 0.15 m cells,
primitives of 2, 4 and 8 control periods) keep the plan within a few tenths of a percent of the lower
bound on the built-in maps in seconds (docs/design/lattice-defaults.md). Expansions are batched:
the ``batch_size`` best open nodes are popped together, and every primitive of every popped node is
rolled out from the node's exact pose, costed and checked in one call of the compiled kernel
(:func:`planner.model.kernel.evaluate`, each primitive stopped at its first infeasible node or goal entry).

The plan ends at the first state (end of a control period) inside the goal disk: a primitive entering the
disk is truncated there and becomes a goal entry of the open list; the search stops when a goal entry is
the cheapest open entry.

The registered ``lattice-astar-refined`` (:mod:`planner.planners.refined`) is this search followed by
whole-plan refinement (:mod:`planner.methods.refine`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.methods import openlist
from planner.methods.budget import Budget
from planner.methods.fields import cost_to_go, fmm_estimate
from planner.methods.openlist import OpenList
from planner.model import kernel
from planner.model.result import PlanResult, result_from_controls
from planner.planners.base import register
from planner.util.sizes import SizeEstimate, side_text

__all__ = ["LatticeAStar", "LatticeParams"]


@dataclass(frozen=True)
class LatticeParams:
    """Resolution of the lattice and of the search.

    heading_bins: number of heading bins K (dtheta = 2 pi / K), offset by the start heading.
    cell_size: position cell (m) for duplicate detection: one node per (cell, heading bin).
    durations: primitive durations in control periods; every whole number of heading bins reachable within
        |u| <= u_max in that duration is a primitive (straight included).
    heuristic_resolution: node spacing (m) of the fast-marching heuristic field.
    heuristic_weight: f = g + w h; 1 keeps A* (near-)optimal.
    batch_size: open nodes expanded together.
    max_expansions: give up after this many expansions (returns no plan).
    """

    heading_bins: int = 64
    cell_size: float = 0.15
    durations: tuple[int, ...] = (2, 4, 8)
    heuristic_resolution: float = 0.1
    heuristic_weight: float = 1.0
    batch_size: int = 256
    max_expansions: int = 2_000_000

    def __post_init__(self) -> None:
        if self.heading_bins < 4:
            raise ValueError(f"heading_bins: expected >= 4, got {self.heading_bins}")
        if not self.cell_size > 0:
            raise ValueError(f"cell_size: expected > 0 m, got {self.cell_size}")
        if not self.durations or any(int(n) != n or n < 1 for n in self.durations):
            raise ValueError(f"durations: expected positive whole numbers of periods, got {self.durations}")
        if not self.heuristic_weight >= 0:
            raise ValueError(f"heuristic_weight: expected >= 0, got {self.heuristic_weight}")
        if self.batch_size < 1:
            raise ValueError(f"batch_size: expected >= 1, got {self.batch_size}")

    def size_estimates(
        self,
        workspace: tuple[float, float, float, float],
        who: str,
        key: str = "--param cell_size/heading_bins/heuristic_resolution",
    ) -> list[SizeEstimate]:
        """The search's (cell, heading bin) table and its heuristic's fast-marching grid over the workspace;
        ``who`` names the search in the message, ``key`` what sets the sizes."""
        ncx = int(math.ceil((workspace[1] - workspace[0]) / self.cell_size)) + 1
        ncy = int(math.ceil((workspace[3] - workspace[2]) / self.cell_size)) + 1
        keys = ncx * ncy * self.heading_bins
        return [
            SizeEstimate(
                "lattice_keys",
                key,
                f"{who} (cell_size = {self.cell_size:g} m, heading_bins = "
                f"{self.heading_bins}) over the {side_text(workspace)} workspace has {{n}} keys",
                keys,
                16.0 * keys,
            ),
            fmm_estimate(key, self.heuristic_resolution, workspace, f"{who}'s heuristic"),
        ]


@dataclass
class _Group:
    """Primitives of one duration n (control periods): turn bins m (P,) and their controls u (P,) rad/s."""

    n: int
    turns: np.ndarray
    u: np.ndarray


def _primitives(car, params: LatticeParams) -> list[_Group]:
    dtheta = 2 * math.pi / params.heading_bins
    groups = []
    for n in sorted(set(int(d) for d in params.durations)):
        m_max = int(math.floor(car.max_turn_rate * n * car.ts / dtheta + 1e-12))
        turns = np.arange(-m_max, m_max + 1)
        # round-off may put |u| a hair above u_max; the bound holds by construction
        u = np.clip(turns * dtheta / (n * car.ts), -car.max_turn_rate, car.max_turn_rate)
        groups.append(_Group(n, turns, u))
    return groups


class _Nodes:
    """Growable node table."""

    def __init__(self, capacity: int = 1 << 16) -> None:
        self.size = 0
        self.x = np.empty(capacity)
        self.y = np.empty(capacity)
        self.k = np.empty(capacity, dtype=np.intp)
        self.g = np.empty(capacity)
        self.parent = np.empty(capacity, dtype=np.intp)
        self.group = np.empty(capacity, dtype=np.intp)
        self.prim = np.empty(capacity, dtype=np.intp)
        self.periods = np.empty(capacity, dtype=np.intp)  # periods of the primitive used (truncated at goal)
        self.key = np.empty(capacity, dtype=np.intp)

    def add(self, **cols: np.ndarray) -> np.ndarray:
        m = len(cols["x"])
        if self.size + m > len(self.x):
            cap = max(2 * len(self.x), self.size + m)
            for name in ("x", "y", "k", "g", "parent", "group", "prim", "periods", "key"):
                old = getattr(self, name)
                new = np.empty(cap, dtype=old.dtype)
                new[: self.size] = old[: self.size]
                setattr(self, name, new)
        ids = np.arange(self.size, self.size + m)
        for name, value in cols.items():
            getattr(self, name)[ids] = value
        self.size += m
        return ids


@register("lattice-astar", LatticeParams)
class LatticeAStar:
    """Hybrid A* over Dubins motion primitives with a fast-marching heuristic (see the module docstring)."""

    def __init__(self, params: LatticeParams | None = None, heuristic=None) -> None:
        """``heuristic``: an optional precomputed :class:`~planner.methods.fields.CostToGo` of this scenario at
        ``params.heuristic_resolution`` (the reference report reuses the lower bound's field)."""
        self.params = params if params is not None else LatticeParams()
        self.heuristic = heuristic
        self.compile_kernels()

    @staticmethod
    def compile_kernels() -> None:
        """Compile or load the compiled functions it calls now, not inside a deadline."""
        kernel.warm_up("rollout")
        openlist.warm_up()

    budget_use = "stops"  # a search stopped by the budget returns no plan (planner.planners.base.BUDGET_USES)

    def plan(self, scenario, rng: np.random.Generator | None = None, budget: Budget | None = None) -> PlanResult:
        budget = budget if budget is not None else Budget(None)
        p = self.params
        t0 = budget.elapsed()
        heuristic = self.heuristic or cost_to_go(scenario, p.heuristic_resolution)
        t_heur = budget.elapsed() - t0
        controls, search = self._search(scenario, heuristic, budget)
        stats = dict(search)
        stats["heuristic_time_s"] = t_heur
        stats["search_time_s"] = budget.elapsed() - t0 - t_heur
        stats["refined"] = False
        stats["unfinished"] = stats["status"] == "budget expired"  # stopped by the budget, like every planner
        stats["wall_time_s"] = budget.elapsed() - t0
        if controls is None:
            controls = np.zeros(0)
        return result_from_controls(self.name, p, scenario, controls, stats=stats)

    # ------------------------------------------------------------------------------------------ search
    def search(
        self, scenario, heuristic, budget: Budget | None = None, free_start_heading: bool = False
    ) -> tuple[np.ndarray | None, dict]:
        """The lattice search alone: controls (K,) or None, and counters.

        ``free_start_heading`` (a diagnostic) starts from every heading bin at cost 0; the controls then
        start from ``stats["start_heading"]`` instead of the scenario's heading. The difference in J
        between the two searches is what the start heading costs the lattice plan (the bound ignores it).
        """
        return self._search(scenario, heuristic, budget if budget is not None else Budget(None), free_start_heading)

    def _search(
        self, scenario, heuristic, budget: Budget, free_start_heading: bool = False
    ) -> tuple[np.ndarray | None, dict]:
        p = self.params
        obj = scenario.objective
        car = scenario.car
        world = scenario.world
        ws = scenario.workspace
        k_bins = p.heading_bins
        theta0 = float(scenario.start[2])
        dtheta = 2 * math.pi / k_bins
        groups = _primitives(car, p)
        gx, gy = scenario.goal
        r_goal = scenario.goal_radius
        w = p.heuristic_weight

        ncx = int(math.ceil((ws.xmax - ws.xmin) / p.cell_size)) + 1
        ncy = int(math.ceil((ws.ymax - ws.ymin) / p.cell_size)) + 1
        n_keys = ncx * ncy * k_bins
        best_g = np.full(n_keys, np.inf)
        best_id = np.full(n_keys, -1, dtype=np.intp)

        def keys_of(x: np.ndarray, y: np.ndarray, k: np.ndarray) -> np.ndarray:
            cx = np.clip(((x - ws.xmin) / p.cell_size).astype(np.intp), 0, ncx - 1)
            cy = np.clip(((y - ws.ymin) / p.cell_size).astype(np.intp), 0, ncy - 1)
            return (cy * ncx + cx) * k_bins + k

        nodes = _Nodes()
        sx, sy = float(scenario.start[0]), float(scenario.start[1])
        stats = {
            "expansions": 0,
            "generated": 1,
            "batches": 0,
            "goal_entries": 0,
            "primitives": int(sum(len(gr.turns) for gr in groups)),
            "search_cost": None,
        }
        if not bool(world.is_free_xy(np.array(sx), np.array(sy))):
            stats["status"] = "start not free"
            return None, stats
        if math.hypot(sx - gx, sy - gy) < r_goal:
            stats["status"] = "start in goal"
            return None, stats
        k_roots = np.arange(k_bins) if free_start_heading else np.array([0])
        nr = len(k_roots)
        key0 = keys_of(np.full(nr, sx), np.full(nr, sy), k_roots)
        roots = nodes.add(
            x=np.full(nr, sx),
            y=np.full(nr, sy),
            k=k_roots,
            g=np.zeros(nr),
            parent=np.full(nr, -1),
            group=np.full(nr, -1),
            prim=np.full(nr, -1),
            periods=np.zeros(nr),
            key=key0,
        )
        best_g[key0] = 0.0
        best_id[key0] = roots
        h0 = float(heuristic.at_xy(np.array(sx), np.array(sy)))
        # Open entries: (f, id, goal). Goal entries are nodes too (key -1: never stale).
        heap = OpenList()
        heap.push(np.full(nr, w * h0), roots)
        goal_id = -1
        status = "exhausted"
        batch_s = 0.0  # the longest recent batch (s): the next one starts only if it can end in time
        t_prev = budget.elapsed()
        while heap:
            now = budget.elapsed()
            batch_s = max(now - t_prev, 0.9 * batch_s)
            t_prev = now
            if budget.expired(ahead_s=1.5 * batch_s):
                status = "budget expired"
                break
            if stats["expansions"] >= p.max_expansions:
                status = "max expansions"
                break
            # the best current entries (not superseded by a cheaper node of their key), or the goal on top
            ids, goal_id = heap.pop_batch(best_id, nodes.key, p.batch_size)
            if goal_id >= 0:
                status = "found"
                break
            if not len(ids):
                continue
            best_id[nodes.key[ids]] = -2  # expanded: a later node of the key must be strictly cheaper
            stats["expansions"] += len(ids)
            stats["batches"] += 1
            bx, by, bk, bg = nodes.x[ids], nodes.y[ids], nodes.k[ids], nodes.g[ids]
            for gi, gr in enumerate(groups):
                n = gr.n
                nprim = len(gr.turns)
                # every primitive of every popped node, rolled out, costed and checked by the kernel, each
                # stopped at its first infeasible node or its first state in the goal disk
                starts = np.column_stack(
                    [np.repeat(bx, nprim), np.repeat(by, nprim), np.repeat(theta0 + bk * dtheta, nprim)]
                )
                ev = kernel.evaluate(
                    obj,
                    starts,
                    np.repeat(np.tile(gr.u, len(ids))[:, None], n, axis=1),
                    stop_at_infeasible=True,
                    stop_at_goal=True,
                    keep_states=False,
                )
                rows = np.arange(len(starts))
                bi, pi = np.divmod(rows, nprim)
                enters = ev.goal_state > 0  # reached before any infeasible node
                if enters.any():
                    gsel = np.flatnonzero(enters)
                    ji = ev.goal_state[gsel]  # == evaluated: the search stopped there
                    gcost = bg[bi[gsel]] + ev.cost[gsel]
                    kk = (bk[bi[gsel]] + gr.turns[pi[gsel]]) % k_bins
                    gids = nodes.add(
                        x=ev.end[gsel, 0],
                        y=ev.end[gsel, 1],
                        k=kk,
                        g=gcost,
                        parent=ids[bi[gsel]],
                        group=np.full(len(gsel), gi),
                        prim=pi[gsel],
                        periods=ji,
                        key=np.full(len(gsel), -1),
                    )
                    heap.push(gcost, gids, goal=True)
                    stats["goal_entries"] += len(gsel)
                # Ordinary children: whole primitive feasible and not entering the goal.
                full = np.flatnonzero((ev.n_free == n) & ~enters)
                if not len(full):
                    continue
                bi, pi = bi[full], pi[full]
                cx, cy = ev.end[full, 0], ev.end[full, 1]
                kk = (bk[bi] + gr.turns[pi]) % k_bins
                g_child = bg[bi] + ev.cost[full]
                keys = keys_of(cx, cy, kk)
                order = np.lexsort((g_child, keys))  # by key, then g
                keys_s = keys[order]
                first_of_key = np.ones(len(order), dtype=bool)
                first_of_key[1:] = keys_s[1:] != keys_s[:-1]
                sel = order[first_of_key]
                sel = sel[g_child[sel] < best_g[keys[sel]] - 1e-12]
                if not len(sel):
                    continue
                bi, pi, keys, g_child = bi[sel], pi[sel], keys[sel], g_child[sel]
                cx, cy, kk = cx[sel], cy[sel], kk[sel]
                cids = nodes.add(
                    x=cx,
                    y=cy,
                    k=kk,
                    g=g_child,
                    parent=ids[bi],
                    group=np.full(len(bi), gi),
                    prim=pi,
                    periods=np.full(len(bi), n),
                    key=keys,
                )
                best_g[keys] = g_child
                best_id[keys] = cids
                fvals = g_child + w * heuristic.at_xy(cx, cy)
                stats["generated"] += len(cids)
                heap.push(fvals, cids)
        stats["status"] = status
        stats["open_size"] = len(heap)
        if goal_id < 0:
            return None, stats
        stats["search_cost"] = float(nodes.g[goal_id])
        chain = []
        nid = goal_id
        while nodes.parent[nid] >= 0:
            gr = groups[nodes.group[nid]]
            chain.append(np.full(int(nodes.periods[nid]), gr.u[nodes.prim[nid]]))
            nid = nodes.parent[nid]
        stats["start_heading"] = theta0 + float(nodes.k[nid]) * 2 * math.pi / k_bins
        controls = np.concatenate(chain[::-1]) if chain else np.zeros(0)
        return controls, stats
