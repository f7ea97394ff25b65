"""Refined planners: a planner's plan polished by whole-plan refinement (:mod:`planner.refine`).

``ce-rrt-refined`` is the paper's CE-RRT (unchanged, stopping at its first tree path to the goal) whose
plan is then refined with the rest of the budget; ``lattice-astar-refined`` does the same to the lattice
A* plan. Refinement is local: it cannot change the route around obstacles, only polish it. Routes come
from the inner planner (and, for CE-RRT, from restarts under :func:`planner.protocol.run_until`).

Parameters are the inner planner's (same names and defaults) plus the refinement's, prefixed ``refine_``
(see :class:`planner.refine.RefineParams`), so ``make_planner("ce-rrt-refined", tau=3.0,
refine_iterations=100)`` works. The paper's ``ce-rrt`` stays unrefined.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import numpy as np

from planner import kernel
from planner.planners.base import Budget, PlanResult, register
from planner.planners.cerrt import CERRT, CERRTParams
from planner.planners.lattice import LatticeAStar, LatticeParams
from planner.refine import BudgetLess, RefineParams, refine_result

__all__ = ["RefinedCERRT", "RefinedCERRTParams", "RefinedLattice", "RefinedLatticeParams", "RefinedPlanner"]

_PREFIX = "refine_"
REFINE_SAFETY_S = 0.05  # s left at the end of the budget: refinement stops this early (one iteration ~ms)


def _with_refinement(inner: type, name: str, **defaults: Any) -> type:
    """A frozen parameter dataclass: the fields of ``inner`` (with ``defaults`` replacing some of its
    defaults) plus RefineParams' fields prefixed refine_."""
    types = {f.name: f.type for f in dataclasses.fields(inner)}
    extra = [(key, types[key], dataclasses.field(default=value)) for key, value in defaults.items()]
    extra += [(_PREFIX + f.name, f.type, dataclasses.field(default=f.default))
              for f in dataclasses.fields(RefineParams)]
    cls = dataclasses.make_dataclass(name, extra, bases=(inner,), frozen=True)
    cls.__module__ = __name__
    cls.__doc__ = (f"{inner.__name__}'s parameters plus refinement parameters (RefineParams' fields, "
                   f"prefixed {_PREFIX!r}).")
    return cls


RefinedCERRTParams = _with_refinement(CERRTParams, "RefinedCERRTParams")
# A coarser, faster lattice than lattice-astar's (it only has to find the route; refinement polishes it):
# 32 heading bins, 0.3 m cells, a 0.2 m heuristic field. On smooth-1 (under load) the search took 1.6 s
# instead of 3.7 s for 30.227 instead of 30.219, before refinement.
_RefinedLatticeBase = _with_refinement(LatticeParams, "RefinedLatticeParams", heading_bins=32, cell_size=0.3,
                                       heuristic_resolution=0.2)


@dataclasses.dataclass(frozen=True)
class RefinedLatticeParams(_RefinedLatticeBase):
    """lattice-astar's parameters (coarser defaults), refine_* parameters, and the fine pass:
    fine_pass: after the coarse pass, run and refine the fine lattice if time is left (keep the cheaper);
    fine_reserve_s: the fine search stops this long (s) before the budget ends, leaving time to refine."""

    fine_pass: bool = True
    fine_reserve_s: float = 1.0


class RefinedPlanner:
    """Run the inner planner, then refine its plan with what is left of the budget."""

    name: ClassVar[str]
    budget_use: ClassVar[str] = "schedules"  # refinement takes the rest of the budget (planner.planners.base)
    inner_cls: ClassVar[type]
    inner_params_cls: ClassVar[type]
    inner_overrides: ClassVar[dict[str, Any]] = {}

    def __init__(self, params=None) -> None:
        self.params = params if params is not None else self._params_cls()()
        # the inner planner is built inside the budget: compile or load its kernel functions now. The
        # refinement's gradients ("gradients", ~0.4 s to compile, once per machine) are left to their first
        # use, which keeps the first run of the default planner within ~3 s of a run without compilation
        kernel.warm_up(*getattr(self.inner_cls, "kernel_parts", ()), "rollout")

    @classmethod
    def _params_cls(cls) -> type:
        from planner.planners.base import _REGISTRY

        return _REGISTRY[cls.name][1]

    def inner_params(self):
        """The inner planner's parameters (the fields it knows, with ``inner_overrides`` applied)."""
        values = {f.name: getattr(self.params, f.name) for f in dataclasses.fields(self.inner_params_cls)}
        values.update(self.inner_overrides)
        return self.inner_params_cls(**values)

    def refine_params(self) -> RefineParams:
        """The refinement's parameters."""
        return RefineParams(**{f.name: getattr(self.params, _PREFIX + f.name)
                               for f in dataclasses.fields(RefineParams)})

    def plan(self, scenario, rng: np.random.Generator, budget: Budget | None = None) -> PlanResult:
        budget = budget if budget is not None else Budget(None)
        t0 = budget.elapsed()
        result = self._refined(scenario, rng, budget, self.inner_params())
        result.stats["wall_time_s"] = budget.elapsed() - t0
        return result

    def _refined(self, scenario, rng: np.random.Generator, budget: Budget, inner_params,
                 inner_budget=None) -> PlanResult:
        """One inner plan (within ``inner_budget``, default the budget), refined within the budget."""
        inner = self.inner_cls(inner_params).plan(scenario, rng, inner_budget or budget)
        params = dataclasses.asdict(self.params)
        until = BudgetLess(budget, REFINE_SAFETY_S)
        if inner.success and not until.expired():
            result = refine_result(scenario, inner, until, self.refine_params(), name=self.name,
                                   planner_params=params)
        else:
            result = dataclasses.replace(inner, planner=self.name, params=params,
                                         stats={**inner.stats, "refined": False})
        result.stats["inner_wall_time_s"] = inner.stats.get("wall_time_s")
        return result


@register("ce-rrt-refined", RefinedCERRTParams)
class RefinedCERRT(RefinedPlanner):
    """The paper's CE-RRT, its first plan refined (see the module docstring)."""

    inner_cls = CERRT
    inner_params_cls = CERRTParams


@register("lattice-astar-refined", RefinedLatticeParams)
class RefinedLattice(RefinedPlanner):
    """Lattice A*, its plan refined (see the module docstring). The inner search's own ``refine`` flag is
    ignored: this planner always refines, with the ``refine_`` parameters."""

    inner_cls = LatticeAStar
    inner_params_cls = LatticeParams
    inner_overrides = {"refine": False}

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
            fine_params = dataclasses.replace(self.inner_params(), heading_bins=fine.heading_bins,
                                              cell_size=fine.cell_size,
                                              heuristic_resolution=fine.heuristic_resolution)
            other = self._refined(scenario, rng, budget, fine_params, BudgetLess(budget, p.fine_reserve_s))
            other.stats["pass"] = "fine"
            other.stats["coarse_cost"] = best.cost if best.success else None
            if other.success and (not best.success or other.cost < best.cost):
                best = other
        best.stats["wall_time_s"] = budget.elapsed() - t0
        return best
