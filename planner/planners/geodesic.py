"""``geodesic-refined``: a first plan within a fraction of a second, improved until the budget ends.

An anytime planner (one call keeps improving its plan; ``budget_use = "anytime"``, its best-so-far curve in
``stats["anytime"]``, see :mod:`planner.methods.anytime`). Its phases, each started only while the budget allows
and each offering its plans to the incumbent (the cheapest feasible plan so far, by the objective's J):

1. **Geodesic** (:mod:`planner.methods.geodesic`): the fast-marching cost-to-go field at ``field_resolution`` =
   0.2 m, its steepest-descent geodesic from the start (heading-free, the lower bound's own curve), tracked
   by pure pursuit with each of ``lookaheads`` = 0.5, 1, 1.5, 2, 3 m; the cheapest feasible tracked plan is
   the first answer, a few percent above the lower bound in a fraction of a second. When none is feasible
   (the tracker cut a zone's corner) the field is marched again with the zones grown by each of
   ``clearances`` = 0.3, 0.6, 1.0 m in turn. When the start faces away from the geodesic (its heading more
   than ``away_angle_deg`` = 90 degrees from the geodesic's first 2 m) and the full-rate turn towards it
   leaves the free space, the coarse lattice pass of 4. runs before it: no tracker turns round in a tight
   start (a pocket), a heading-aware search does.
2. **Refinement** of the incumbent (:func:`planner.methods.refine.refine_controls` with the ``refine_`` parameters,
   the same defaults as every refined planner), to within about 1 % of the bound.
3. **Deep refinement**: the refinement once more from its own result, with ``deep_blocks`` = (2, 1) and
   ``deep_iterations`` = 300 per stage (0 skips it): the first pass stops at its iteration limits, well
   before L-BFGS has converged on plans of 400-600 periods.
4. **Lattices**: the route the geodesic follows is the heading-free optimum; the start heading can make
   another route cheaper, and the refinement cannot change routes. So the lattice A* of
   ``lattice-astar-refined`` runs next (``lattice_passes``: "coarse" then "fine": 32 heading bins and
   0.3 m cells on the geodesic's own field, then lattice-astar's 64 bins and 0.15 m cells on a 0.1 m
   field), each plan refined like the geodesic's. These take seconds; they are what a 10 s budget buys.
   When the refined geodesic plan still costs more than ``route_doubt`` = 0.5 % above the field's value at
   the start, the relaxation is not drivable (a slalom's U-turns are all wider than the geodesic's): the
   lattice passes, each plan refined, run right after the refinement, and the deep refinement comes last,
   the cheapest plan first.

Every phase checks the budget before each of its steps (an L-BFGS evaluation, a batch of lattice
expansions) with the time the step takes, and a long step that cannot end in time (the 0.1 m field) is not
started: the run returns within its budget, with its incumbent. The phases' order and work never depend on
the budget's length, which is what makes one long run's curve the result of every shorter budget
(:mod:`planner.methods.anytime`; tests/test_anytime_planners.py checks it). Without a budget every phase runs to
its end (iteration limits, the lattice's exhaustion): deterministic, bit for bit. Each phase's times and
gaps, and why this is the default planner: docs/design/default-planner.md.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from planner.methods.anytime import AnytimeBudget, Incumbent
from planner.methods.budget import Budget
from planner.methods.fields import cost_to_go
from planner.methods.geodesic import arc_lengths, descend, geodesic_plans
from planner.methods.geodesic import warm_up as warm_up_tracker
from planner.methods.refine import RefineFields, RefineParams, refine_controls
from planner.model import kernel
from planner.model.result import PlanResult, result_from_controls
from planner.planners.base import NON_NEGATIVE, Range, register
from planner.planners.lattice import LatticeAStar, LatticeParams
from planner.planners.refined import RefinedLatticeParams
from planner.util import sizes as size_limits

__all__ = ["AWAY_LOOK_M", "GeodesicRefined", "GeodesicRefinedParams", "start_heading_gap", "turn_is_blocked"]

AWAY_LOOK_M = 2.0  # m: the geodesic's first direction is that of its point this far from the start


def start_heading_gap(path: np.ndarray, start) -> float:
    """The signed angle (rad, in [-pi, pi], positive to the left) from the start heading to the direction
    from the start to the point ``AWAY_LOOK_M`` along the geodesic ``path`` (:func:`descend` from the start;
    its last point when shorter); 0 when there is no geodesic."""
    if len(path) < 2:
        return 0.0
    arc = arc_lengths(path)
    dx, dy = path[min(int(np.searchsorted(arc, AWAY_LOOK_M)), len(path) - 1)] - path[0]
    if dx == 0.0 and dy == 0.0:
        return 0.0
    gap = math.atan2(dy, dx) - float(start[2])
    return math.atan2(math.sin(gap), math.cos(gap))


def turn_is_blocked(scenario, gap: float) -> bool:
    """Whether the full-rate turn from the start through ``gap`` (rad, signed as :func:`start_heading_gap`)
    leaves the free space: a tracker has to make at least that turn to reach the geodesic."""
    car = scenario.car
    periods = max(1, int(math.ceil(abs(gap) / (car.max_turn_rate * car.ts))))
    u = np.full(periods, math.copysign(car.max_turn_rate, gap))
    return not scenario.objective.plan_metrics(np.array(scenario.start, dtype=float), u).feasible


@dataclass(frozen=True)
class GeodesicParams:
    """field_resolution (m): node spacing of the cost-to-go field the geodesic descends, coarsened on a
    workspace so large that the field would exceed field_nodes nodes (a 1 km field: 1 m);
    lookaheads (m): pure-pursuit look-ahead distances tried together;
    clearances (m): zone growths tried in turn when no tracked plan is feasible (0 first, always);
    deep_iterations: L-BFGS iterations per stage of the deep refinement (0: none); deep_blocks: its stages;
    lattice_passes: "coarse", "fine", both (in that order, "coarse,fine") or "none";
    away_angle_deg (degrees): when the start heading is further than this from the geodesic's first
    ``AWAY_LOOK_M`` (the start faces away from the route) and the full-rate turn towards it leaves the
    free space, the coarse lattice pass runs first;
    route_doubt: when the refined geodesic plan costs more than (1 + route_doubt) times the field's value at
    the start (the relaxation is not drivable: the turning limit binds along the route), the lattice passes
    run before the deep refinement, which then refines the cheapest plan found;
    reserve_s (s): kept at the end of the budget for returning the plan."""

    field_resolution: float = 0.2
    field_nodes: float = 1e6
    lookaheads: tuple[float, ...] = (0.5, 1.0, 1.5, 2.0, 3.0)
    clearances: tuple[float, ...] = (0.3, 0.6, 1.0)
    deep_iterations: int = 300
    deep_blocks: tuple[int, ...] = (2, 1)
    lattice_passes: str = "coarse,fine"
    away_angle_deg: float = 90.0
    route_doubt: float = 0.005
    reserve_s: float = 0.05

    RANGES: ClassVar[dict] = {
        "deep_iterations": NON_NEGATIVE,
        "field_nodes": Range(1e4, 1e9),
        "clearances": NON_NEGATIVE,
        "reserve_s": NON_NEGATIVE,
        "away_angle_deg": Range(0.0, 180.0),
        "route_doubt": NON_NEGATIVE,
        "lattice_passes": ("coarse,fine", "coarse", "fine", "none"),
    }


@dataclass(frozen=True)
class GeodesicRefinedParams(RefineFields, GeodesicParams):
    """The geodesic phase's parameters, then the refinement's (:class:`~planner.methods.refine.RefineFields`)."""


@register("geodesic-refined", GeodesicRefinedParams)
class GeodesicRefined:
    """Geodesic tracking, refinement, deep refinement, refined lattice passes (see the module docstring)."""

    budget_use: ClassVar[str] = "anytime"

    def __init__(self, params=None) -> None:
        self.params = params if params is not None else GeodesicRefinedParams()
        # compile or load the kernel now, not inside a deadline; the refinement's gradients (~0.4 s to compile
        # once per machine) are left to their first use, as the refined planners do
        kernel.warm_up("rollout")
        warm_up_tracker()

    def refine_params(self) -> RefineParams:
        """The first refinement's parameters (checked when the planner is made)."""
        return self.params.refinement()

    def plan(self, scenario, rng: np.random.Generator | None = None, budget: Budget | None = None) -> PlanResult:

        budget = budget if budget is not None else Budget(None)
        p = self.params
        t0 = budget.elapsed()
        clock = AnytimeBudget(budget, p.reserve_s)
        inc = Incumbent(clock)
        obj = scenario.objective
        start = np.array(scenario.start, dtype=float)
        stats: dict = {"phases": []}

        def phase(name: str, t_start: float) -> None:
            stats["phases"].append(
                {
                    "phase": name,
                    "start_s": t_start - t0,
                    "end_s": budget.elapsed() - t0,
                    "cost": inc.cost if inc.controls is not None else None,
                }
            )

        def offer(u: np.ndarray, cost: float, label: str) -> None:
            if inc.offer(u, cost, label):
                t = budget.elapsed()
                obj.plan_metrics(start, inc.controls)  # what returning it costs: keep twice that in reserve
                clock.reserve(2.0 * (budget.elapsed() - t))

        passes = [] if p.lattice_passes == "none" else p.lattice_passes.split(",")

        def lattice_pass(which: str, deep: bool = True) -> np.ndarray | None:
            """One lattice pass; its plan, when feasible, offered, refined and (``deep``) deep refined; the
            pass's last plan (None: none)."""
            ts = budget.elapsed()
            controls = self._lattice(scenario, which, field, field_s, clock, stats)
            phase(f"lattice {which}", ts)
            if controls is not None and not clock.expired():
                m = obj.plan_metrics(start, controls)
                if m.feasible and m.reached_goal:  # refined on its own: it may be on another route
                    offer(controls, m.cost, f"lattice {which}")
                    return self._improve(scenario, controls, offer, clock, f"lattice {which} ", False, phase, deep)
            return None

        # 1. the geodesic, tracked (repaired by the refinement when every tracked plan cut a zone); when the
        # start faces away from it, no tracker can follow it out of a tight start: the coarse lattice first
        field, field_s, refined, geodesic_u = None, 0.0, False, None
        spacing = self.field_spacing(scenario)
        stats["field_resolution_m"] = spacing
        if not clock.expired():  # a budget already over: nothing is started
            ts = budget.elapsed()
            field = cost_to_go(scenario, spacing)
            field_s = budget.elapsed() - ts
            stats["field_time_s"] = field_s
            descent = descend(field, (float(start[0]), float(start[1])))  # clearance 0's geodesic, tracked below
            gap = start_heading_gap(descent, start)
            stats["start_heading_gap_deg"] = math.degrees(gap)
            if "coarse" in passes and abs(gap) > math.radians(p.away_angle_deg) and turn_is_blocked(scenario, gap):
                passes.remove("coarse")
                lattice_pass("coarse")
            for clearance in (0.0, *p.clearances):
                f = field
                if clearance:
                    if clock.expired(ahead_s=field_s):
                        break
                    f = cost_to_go(scenario, spacing, clearance=clearance)
                tg = budget.elapsed()
                cands = geodesic_plans(scenario, f, p.lookaheads, path=None if clearance else descent)
                feasible = [c for c in cands if c.feasible]
                if feasible:
                    best = min(feasible, key=lambda c: c.cost)
                    offer(
                        best.controls,
                        best.cost,
                        f"geodesic (clearance {clearance:g} m, look-ahead {best.lookahead:g} m)",
                    )
                    stats["geodesic"] = {"clearance": clearance, "lookahead": best.lookahead, "repaired": False}
                    geodesic_u = best.controls
                    phase("geodesic", ts)
                    break
                if cands and not clock.expired(ahead_s=budget.elapsed() - tg):
                    # every tracked plan cut a corner: the refinement's penalties push the shortest look-ahead's out
                    worst = min(cands, key=lambda c: c.lookahead)
                    repaired: list[np.ndarray] = []  # its candidates, cheaper and cheaper

                    def keep(u: np.ndarray, cost: float, label: str, repaired=repaired) -> None:
                        repaired.append(u)
                        offer(u, cost, label)

                    self._refine(
                        scenario, worst.controls, keep, clock, self.refine_params(), "geodesic repaired", repair=True
                    )
                    if repaired:
                        stats["geodesic"] = {"clearance": clearance, "lookahead": worst.lookahead, "repaired": True}
                        refined, geodesic_u = True, repaired[-1]
                        phase("geodesic repaired", ts)
                        break
                if clock.expired():
                    break

        # 2. and 3. the geodesic plan's refinement (unless the repair was it), then deep refinement; when the
        # refined plan stays well above the field's start value, the turning limit binds along the route:
        # the lattices search other routes first, and the deep refinement takes the cheapest plan at the end
        if geodesic_u is not None and not clock.expired():
            geodesic_u = self._improve(scenario, geodesic_u, offer, clock, "", refined, phase, deep=False)
            v0 = field.at(float(start[0]), float(start[1]))
            stats["route_doubtful"] = bool(v0 > 0 and inc.cost > (1.0 + p.route_doubt) * v0)
            plans = [("", geodesic_u)]
            if stats["route_doubtful"]:
                while passes and not clock.expired():
                    which = passes.pop(0)
                    u = lattice_pass(which, deep=False)
                    if u is not None:
                        plans.append((f"lattice {which} ", u))
                plans.sort(key=lambda lu: obj.plan_metrics(start, lu[1]).cost)  # the cheapest deep refined first
            for label, u in plans:
                if clock.expired():
                    break
                self._improve(scenario, u, offer, clock, label, True, phase)

        # 4. lattice passes (those not run yet), each plan refined and deep refined
        for which in passes:
            if field is None or clock.expired():
                break
            lattice_pass(which)

        stats.update(
            anytime=[list(c) for c in inc.curve],
            anytime_labels=list(inc.labels),
            unfinished=clock.stopped and inc.controls is None,
            wall_time_s=budget.elapsed() - t0,
            stopped_by_budget=clock.stopped,
            reserve_s=clock.reserve_s,
        )
        controls = inc.controls if inc.controls is not None else np.zeros(0)
        return result_from_controls(
            self.name, p, scenario, controls, stats=stats, extras={"anytime_controls": list(inc.plans)}
        )

    def _improve(
        self,
        scenario,
        controls: np.ndarray,
        offer,
        clock: AnytimeBudget,
        label: str,
        refined: bool,
        phase,
        deep: bool = True,
    ) -> np.ndarray:
        """Refine ``controls`` (unless ``refined``), then (``deep``) deep refine the result; the last
        controls it offered (``controls`` when none)."""
        p = self.params
        budget = clock.budget
        best = {"u": controls}

        def take(u: np.ndarray, cost: float, what: str) -> None:
            best["u"] = u
            offer(u, cost, what)

        if not refined:
            ts = budget.elapsed()
            self._refine(scenario, controls, take, clock, self.refine_params(), label + "refined")
            phase(label + "refine", ts)
        if deep and p.deep_iterations:
            ts = budget.elapsed()
            deep_params = dataclasses.replace(
                self.refine_params(),
                blocks=tuple(p.deep_blocks),
                iterations=p.deep_iterations,
                polish_iterations=p.deep_iterations,
            )
            self._refine(scenario, best["u"], take, clock, deep_params, label + "deep refined")
            phase(label + "deep refine", ts)
        return best["u"]

    @staticmethod
    def _refine(
        scenario,
        controls: np.ndarray,
        offer,
        clock: AnytimeBudget,
        params: RefineParams,
        label: str,
        repair: bool = False,
    ) -> None:
        """Refine ``controls`` within ``clock``, offering every cheaper candidate it finds (partial stages
        dropped: the result must not depend on where the budget cut the work)."""

        if clock.expired():
            return
        refine_controls(
            scenario,
            controls,
            clock,
            params,
            partial=False,
            repair=repair,
            on_improve=lambda u, cost: offer(u, cost, label),
        )

    def field_spacing(self, scenario) -> float:
        """The geodesic field's node spacing (m): ``field_resolution``, or coarser where the workspace would
        need more than ``field_nodes`` nodes at it."""
        width, height = scenario.workspace.size
        return max(self.params.field_resolution, math.sqrt(width * height / self.params.field_nodes))

    def _lattice(
        self, scenario, which: str, field, field_s: float, clock: AnytimeBudget, stats: dict
    ) -> np.ndarray | None:
        """The coarse or fine lattice search's controls (None: none found, the budget ended, or the search
        would exceed the scenario's size limits, which ``stats["skipped_passes"]`` then names)."""

        spacing = self.field_spacing(scenario)  # the field's own (field.h is that, up to the grid's rounding)
        if which == "coarse":
            d = RefinedLatticeParams()
            params = LatticeParams(heading_bins=d.heading_bins, cell_size=d.cell_size, heuristic_resolution=spacing)
        else:
            params = LatticeParams()
        try:  # a pass too large for the scenario (a 1 km field's 0.1 m heuristic) is left out, not failed
            size_limits.check(
                params.size_estimates(scenario.workspace.extent, f"{self.name}'s {which} lattice pass"),
                getattr(scenario, "limits", {}),
                getattr(scenario, "source", "<memory>"),
            )
        except size_limits.SizeLimitError as exc:
            stats.setdefault("skipped_passes", {})[which] = str(exc)
            return None
        if which == "coarse":
            heuristic = field
        else:
            # a finer field: ~(0.2 / 0.1)^2 = 4 times the nodes, ~5 times the time; not started if it cannot end
            ratio = (spacing / params.heuristic_resolution) ** 2
            if clock.expired(ahead_s=1.25 * ratio * field_s):
                return None
            heuristic = cost_to_go(scenario, params.heuristic_resolution)
        controls, _ = LatticeAStar(params, heuristic=heuristic).search(scenario, heuristic, clock)
        return controls
