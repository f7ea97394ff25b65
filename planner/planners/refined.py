"""Refined planners: a planner's plan polished by whole-plan refinement (:mod:`planner.methods.refine`).

``ce-rrt-refined`` is the paper's CE-RRT (unchanged, stopping at its first tree path to the goal) whose
plan is then refined with the rest of the budget; ``lattice-astar-refined`` does the same to the lattice
A* plan. Refinement is local: it cannot change the route around obstacles, only polish it. Routes come
from the inner planner (and, for CE-RRT, from restarts under :func:`planner.protocol.run_until`).

Parameters are the inner planner's (same names and defaults) plus the refinement's, prefixed ``refine_``
(:class:`planner.methods.refine.RefineFields`), so ``make_planner("ce-rrt-refined", tau=3.0,
refine_iterations=100)`` works. The paper's ``ce-rrt`` stays unrefined.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from planner.methods.budget import Budget, BudgetLess
from planner.methods.refine import RefineFields, RefineParams, refine_result
from planner.model import kernel
from planner.model.result import PlanResult
from planner.planners.base import register
from planner.planners.cerrt import CERRT, CERRTParams
from planner.planners.lattice import LatticeAStar, LatticeParams
from planner.util.sizes import SizeEstimate

__all__ = ["RefinedCERRT", "RefinedCERRTParams", "RefinedLattice", "RefinedLatticeParams", "RefinedPlanner"]

REFINE_SAFETY_S = 0.05  # s left at the end of the budget: refinement stops this early (one iteration ~ms)


@dataclass(frozen=True)
class RefinedCERRTParams(RefineFields, CERRTParams):
    """CE-RRT's parameters, then the refinement's (:class:`~planner.methods.refine.RefineFields`)."""


@dataclass(frozen=True)
class RefinedLatticeParams(RefineFields, LatticeParams):
    """lattice-astar's parameters with coarser defaults (it only has to find the route; refinement polishes
    it: docs/design/refined-planners.md), the refinement's, and the fine pass:
    fine_pass: after the coarse pass, run and refine the fine lattice if time is left (keep the cheaper);
    fine_reserve_s: the fine search stops this long (s) before the budget ends, leaving time to refine."""

    heading_bins: int = 32
    cell_size: float = 0.3
    heuristic_resolution: float = 0.2
    fine_pass: bool = True
    fine_reserve_s: float = 1.0

    def size_estimates(self, workspace: tuple[float, float, float, float], who: str) -> list[SizeEstimate]:
        """Both passes' tables and heuristic grids (the fine pass at lattice-astar's resolution)."""
        out = super().size_estimates(workspace, who)
        if self.fine_pass:
            out += LatticeParams().size_estimates(workspace, f"{who}'s fine pass", "--param fine_pass")
        return out


class RefinedPlanner:
    """Run the inner planner, then refine its plan with what is left of the budget."""

    name: ClassVar[str]
    budget_use: ClassVar[str] = "schedules"  # refinement takes the rest of the budget (planner.planners.base)
    inner_cls: ClassVar[type]
    params_cls: ClassVar[type]  # set by register

    def __init__(self, params=None) -> None:
        self.params = params if params is not None else self.params_cls()
        # the inner planner is built inside the budget: compile or load its kernel functions now. The
        # refinement's gradients are left to their first use, which keeps the default planner's first run
        # short (docs/design/compiled-kernel.md)
        self.inner_cls.compile_kernels()
        kernel.warm_up("rollout")

    def inner_params(self):
        """The inner planner's parameters (the fields it knows)."""
        inner = self.inner_cls.params_cls
        return inner(**{f.name: getattr(self.params, f.name) for f in dataclasses.fields(inner)})

    def refine_params(self) -> RefineParams:
        """The refinement's parameters."""
        return self.params.refinement()

    def plan(self, scenario, rng: np.random.Generator, budget: Budget | None = None) -> PlanResult:
        budget = budget if budget is not None else Budget(None)
        t0 = budget.elapsed()
        result = self._refined(scenario, rng, budget, self.inner_params())
        result.stats["wall_time_s"] = budget.elapsed() - t0
        return result

    def _refined(
        self, scenario, rng: np.random.Generator, budget: Budget, inner_params, inner_budget=None
    ) -> PlanResult:
        """One inner plan (within ``inner_budget``, default the budget), refined within the budget."""
        inner = self.inner_cls(inner_params).plan(scenario, rng, inner_budget or budget)
        params = dataclasses.asdict(self.params)
        until = BudgetLess(budget, REFINE_SAFETY_S)
        if inner.success and not until.expired():
            result = refine_result(scenario, inner, until, self.refine_params(), name=self.name, planner_params=params)
        else:
            result = dataclasses.replace(
                inner, planner=self.name, params=params, stats={**inner.stats, "refined": False}
            )
        result.stats["inner_wall_time_s"] = inner.stats.get("wall_time_s")
        return result


@register("ce-rrt-refined", RefinedCERRTParams)
class RefinedCERRT(RefinedPlanner):
    """The paper's CE-RRT, its first plan refined (see the module docstring)."""

    inner_cls = CERRT


@register("lattice-astar-refined", RefinedLatticeParams)
class RefinedLattice(RefinedPlanner):
    """Lattice A*, its plan refined (see the module docstring)."""

    inner_cls = LatticeAStar

    def plan(self, scenario, rng: np.random.Generator, budget: Budget | None = None) -> PlanResult:
        """The coarse lattice (this planner's inner parameters), refined; then, if ``fine_pass`` and time
        is left, the fine lattice (lattice-astar's resolution: 64 bins, 0.15 m cells, 0.1 m heuristic),
        refined; the cheaper wins. The fine search stops ``fine_reserve_s`` before the budget ends (it
        then returns no plan) so that its plan can still be refined."""
        budget = budget if budget is not None else Budget(None)
        t0 = budget.elapsed()
        p = self.params
        best = self._refined(scenario, rng, budget, self.inner_params())
        best.stats["pass"] = "coarse"
        if p.fine_pass and not BudgetLess(budget, p.fine_reserve_s).expired():
            fine = LatticeParams()
            fine_params = dataclasses.replace(
                self.inner_params(),
                heading_bins=fine.heading_bins,
                cell_size=fine.cell_size,
                heuristic_resolution=fine.heuristic_resolution,
            )
            other = self._refined(scenario, rng, budget, fine_params, BudgetLess(budget, p.fine_reserve_s))
            other.stats["pass"] = "fine"
            other.stats["coarse_cost"] = best.cost if best.success else None
            if other.success and (not best.success or other.cost < best.cost):
                best = other
        best.stats["wall_time_s"] = budget.elapsed() - t0
        return best
