"""OMPL peers (the ``peers`` extra, ompl==2.0.1): the asymptotically optimal geometric planners the wheel
exposes, on our problem, scored by our objective. The setup, the wheel's limits and the bugs worked around,
with their numbers: docs/design/ompl-peers.md.

Registered: ``ompl-rrtstar`` (RRT*), ``ompl-informedrrtstar`` (Informed RRT*), ``ompl-sorrtstar`` (SORRT*),
``ompl-bitstar`` (BIT*), ``ompl-aorrtc`` (AORRTC), ``ompl-fmt`` (FMT*) and ``ompl-bfmt`` (BFMT*), each with
OMPL's default settings except where stated here and the tuned range, batch size or sample count
(:data:`~planner.planners.ompl.convert.TUNED`), and each with a refined twin ``ompl-<planner>-refined``
(:class:`OmplRefinedPeer`: OMPL's path simplified by OMPL's PathSimplifier in the child, converted, then
refined like ``ce-rrt-refined``'s plan). A peer that crashes in most runs carries ``broken`` (its
measured crash rate, :data:`~planner.planners.ompl.convert.BROKEN`): runnable, but left out of the
default benchmark and not ranked. They are registered whether or not ``ompl`` is
installed, so their names are always known; without it (or when it does not import) building one fails
with one line saying so and how to install it (:func:`ompl_problem`). This module imports cleanly without
ompl: ompl is imported by the child and the forkserver, and once by the parent when a peer is built, to
report a broken install before any run.

Problem: geometric planning on OMPL's ``DubinsStateSpace`` with turning radius v / u_max; validity =
``World.is_free_xy``'s rule (an edge checked every ``check_resolution_m`` in one compiled call,
:mod:`planner.planners.ompl.edges`, in the world grown by half that spacing with ``certify_edges``, which
makes the whole continuous edge free); the goal is the
goal disk shrunk to ``goal_shrink`` of its radius, any heading; the objective's ``motionCost`` integrates
our running cost (alpha + C_map) dt along the Dubins edge. The wheel cannot take a Python cost-to-go, so
the planners' heuristics come through ``motionCostHeuristic(a, b)``, the fast-marching bound
(:mod:`planner.methods.fields`, no turning limit, zones masked):

    h(a, b) = max(c_min |a - b| / v,  k |T_goal(a) - T_goal(b)|,  k |T_start(a) - T_start(b)|)

T_goal the cost-to-go field from the goal disk, T_start the cost-to-come field from the start, c_min the
least running cost, k = 1 - ``heuristic_margin``. Each term is admissible between arbitrary states (the
cost-weighted geodesic distance is a metric); the margin absorbs the fields' discretisation error and the
edge integration. ``heuristic="goal"`` drops T_start, ``"euclidean"`` both fields. The fields are computed
in the child, inside the budget, like lattice A*'s.

Processes and timing: each run is a child process with a watchdog (the budget plus ``margin_s``), so a
hang or a crash is a failed run, not a stopped sweep. Children fork from a forkserver that has imported
ompl and our modules (:meth:`OmplPeer.warm_up` starts it ahead of a timed run) and receive the scenario
pickled with its caches warm. The child (:mod:`planner.planners.ompl.worker`) solves until
``budget - reserve_s`` and converts and scores every improved solution as it is found; the answer is the
best by our J, and ``stats["anytime"]`` its best-so-far curve (``[t_s, J]`` pairs, t_s the time the
solution was read since ``plan`` was called, plus ``reserve_s``; it does not depend on the total budget,
so ``budget_use = "anytime"``). Without a budget a run is timed by a work clock and is reproducible.

Conversion (:mod:`planner.planners.ompl.convert`): the path is interpolated along its Dubins segments, the
heading resampled at the arc spacing v t_s, giving turn rates u_k = delta theta / t_s (clipped to the
bound), rolled out with our model, cut at the first state inside the goal disk and kept to its feasible
prefix; the plan is re-scored by :func:`~planner.model.result.result_from_controls`.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.util
import math
import multiprocessing as mp
import pickle
import time
from dataclasses import dataclass
from multiprocessing import forkserver
from typing import Any, ClassVar

import numpy as np

from planner.methods.budget import Budget, BudgetLess
from planner.methods.refine import RefineFields
from planner.model.result import PlanResult, result_from_controls
from planner.planners.base import NON_NEGATIVE, Range, register
from planner.planners.ompl.convert import BROKEN, PLANNERS, TUNED
from planner.planners.ompl.worker import child_main
from planner.planners.refined import RefinedPlanner

__all__ = [
    "OMPL_AVAILABLE",
    "OMPL_HINT",
    "OMPL_PLANNERS",
    "OMPL_REFINED_PLANNERS",
    "OmplParams",
    "OmplPeer",
    "OmplRefinedParams",
    "OmplRefinedPeer",
    "conversion_losses",
    "ompl_problem",
]


def _ompl_installed() -> bool:
    try:
        return importlib.util.find_spec("ompl") is not None
    except (ImportError, ValueError):  # a broken or blocked install counts as absent
        return False


OMPL_AVAILABLE = _ompl_installed()
OMPL_HINT = 'pip install "costaware[peers]"'
OMPL_PLANNERS = tuple(PLANNERS)
OMPL_REFINED_PLANNERS = tuple(f"{name}-refined" for name in PLANNERS)
HEURISTICS = ("fmm", "goal", "euclidean")
MIN_SOLVE_S = 0.05  # s: a budget with less than this left after reserve_s is not worth a process
# imported once by the forkserver, so that a child starts with them loaded
_PRELOAD = [
    "numpy",
    "planner.model.scenario",
    "planner.methods.fields",
    "planner.planners.ompl.peer",
    "planner.planners.ompl.worker",
    "planner.planners.ompl.preload",
    "ompl.base",
    "ompl.geometric",
    "ompl.util",
]


@dataclass(frozen=True)
class OmplParams:
    """time_s: the wall-time cap of the solve when no budget is given (s; then the first solution ends the
    run); margin_s: watchdog grace after the budget (s); reserve_s: time kept back from the budget for the
    answer to reach the parent (s); goal_shrink: the child's goal disk radius as a fraction of the
    scenario's (its path then enters the real disk, where it is cut); check_resolution_m: spacing (m) of
    the states at which an edge is checked; certify_edges: check them in the world grown by half that
    spacing, so that the whole continuous edge is free (:mod:`planner.planners.ompl.edges`);
    compiled_checks: state and edge validity and edge cost by the compiled functions of
    :mod:`~planner.planners.ompl.edges` (else numpy on OMPL's interpolated states); cost_step_m: spacing
    (m) of the edge-cost trapezoid (at 1 m within 0.07 % of the exact integral in the median, 0.6 % at
    worst, on 300 random edges of paper-2);
    heuristic: "fmm" (goal and start fields), "goal" (goal field only) or "euclidean" (c_min x distance / v);
    heuristic_resolution_m: the fields' node spacing (m); heuristic_margin: the fields are scaled by
    1 - margin (admissibility despite their discretisation error);
    range_m: RRT*, Informed RRT*, SORRT*, AORRTC: the longest edge a tree grows (m; 0: OMPL's default, 20 %
    of the space's extent); batch_samples: BIT*'s samples per batch;
    fmt_samples: FMT*/BFMT*: samples of the first run, doubled each run until the budget;
    simplify: simplify the best path by OMPL's PathSimplifier at the end of the solve (the refined peers);
    simplify_s: time (s) kept for it at the end of a budgeted solve (at most a quarter of it);
    goal_samples: goal states the goal region hands out (BIT* and FMT* make each a vertex);
    work_slice: without a budget, slice length in callbacks (the work clock: state and edge checks, edge
    costs, heuristics);
    work_limit: without a budget, stop after this many callbacks instead of at the first solution
    (0: first solution) -- a reproducible anytime run."""

    time_s: float = 5.0
    margin_s: float = 2.0
    reserve_s: float = 0.1
    goal_shrink: float = 0.9
    check_resolution_m: float = 0.05
    certify_edges: bool = True
    compiled_checks: bool = True
    cost_step_m: float = 1.0
    heuristic: str = "fmm"
    heuristic_resolution_m: float = 0.2
    heuristic_margin: float = 0.02
    range_m: float = 0.0
    batch_samples: int = 50
    fmt_samples: int = 100
    simplify: bool = False
    simplify_s: float = 0.3
    goal_samples: int = 16
    work_slice: int = 2000
    work_limit: int = 0
    RANGES: ClassVar[dict] = {
        "heuristic": HEURISTICS,
        "work_limit": NON_NEGATIVE,
        "range_m": NON_NEGATIVE,
        "simplify_s": NON_NEGATIVE,
        "heuristic_margin": Range(0.0, 1.0, hi_open=True),
    }

    def __post_init__(self) -> None:
        for key in ("time_s", "check_resolution_m", "cost_step_m", "heuristic_resolution_m"):
            if not getattr(self, key) > 0:
                raise ValueError(f"{key}: expected > 0, got {getattr(self, key)}")
        if not self.range_m >= 0:
            raise ValueError(f"range_m: expected >= 0 m, got {self.range_m}")
        for key in ("margin_s", "reserve_s", "simplify_s"):
            if not getattr(self, key) >= 0:
                raise ValueError(f"{key}: expected >= 0 s, got {getattr(self, key)}")
        if not 0 < self.goal_shrink <= 1:
            raise ValueError(f"goal_shrink: expected in (0, 1], got {self.goal_shrink}")
        if self.heuristic not in HEURISTICS:
            raise ValueError(f"heuristic: expected one of {', '.join(HEURISTICS)}, got {self.heuristic!r}")
        if not 0 <= self.heuristic_margin < 1:
            raise ValueError(f"heuristic_margin: expected in [0, 1), got {self.heuristic_margin}")
        if self.goal_samples < 1:
            raise ValueError(f"goal_samples: expected >= 1, got {self.goal_samples}")
        if self.batch_samples < 1:
            raise ValueError(f"batch_samples: expected >= 1, got {self.batch_samples}")
        if self.fmt_samples < 10:
            raise ValueError(f"fmt_samples: expected >= 10, got {self.fmt_samples}")
        if self.work_slice < 1:
            raise ValueError(f"work_slice: expected >= 1 callback, got {self.work_slice}")
        if self.work_limit < 0:
            raise ValueError(f"work_limit: expected >= 0 callbacks, got {self.work_limit}")


@functools.cache
def _import_problem() -> str | None:
    """None if the modules the child uses import in this process, else the import error's first line."""
    try:
        import ompl.base  # noqa: F401
        import ompl.geometric  # noqa: F401
        import ompl.util  # noqa: F401
    except Exception as exc:  # noqa: BLE001 - ImportError, a shared library's OSError, whatever its init raises
        return (str(exc).strip().splitlines() or [type(exc).__name__])[0]
    return None


def ompl_problem(name: str, quick: bool = False) -> str | None:
    """Why the peer ``name`` cannot run here, one line with the install hint, or None: the ompl package is
    not installed, or (unless ``quick``) it does not import (the error's own message)."""
    if not OMPL_AVAILABLE:
        return f"{name} needs the ompl package, which is not installed ({OMPL_HINT}, ompl==2.0.1)"
    problem = None if quick else _import_problem()
    return f"{name} needs the ompl package, which cannot be imported: {problem} ({OMPL_HINT})" if problem else None


_PAYLOAD: list = [None, None]  # (scenario, payload) of the last scenario sent, pickled once


def _payload(scenario) -> tuple[str, Any]:
    """The scenario as the child receives it: pickled with its caches warm, else as TOML text."""
    if _PAYLOAD[0] is scenario:
        return _PAYLOAD[1]
    scenario.prepare()
    try:
        data = ("pickle", pickle.dumps(scenario, protocol=pickle.HIGHEST_PROTOCOL))
    except Exception:  # a scenario holding something unpicklable: the child rebuilds it (slower)
        data = ("toml", scenario.to_toml())
    _PAYLOAD[:] = [scenario, data]
    return data


def conversion_losses(improvements: list[dict[str, Any]], best: int | None) -> dict[str, Any]:
    """What converting OMPL's paths to our controls lost: of the solutions read, how many became
    infeasible (their feasible prefix misses the goal), the rate, and for the answer (index ``best``) and
    the median over the feasible ones, our J of the converted plan against OMPL's cost of its path (both
    cost x s; OMPL integrates the running cost along the Dubins path to the shrunk goal disk, our J the
    rolled-out plan to the real one plus the terminal cost)."""
    n = len(improvements)
    lost = sum(bool(imp["clipped"]) for imp in improvements)
    ratios = [imp["cost"] / imp["ompl_cost"] for imp in improvements if imp["success"] and imp["ompl_cost"] > 0]
    out: dict[str, Any] = {
        "solutions": n,
        "infeasible": lost,
        "infeasible_rate": lost / n if n else None,
        "median_j_over_ompl_cost": float(np.median(ratios)) if ratios else None,
        "ompl_cost": None,
        "converted_j": None,
        "j_over_ompl_cost": None,
    }
    if best is not None:
        imp = improvements[best]
        out.update(
            ompl_cost=imp["ompl_cost"],
            converted_j=imp["cost"],
            j_over_ompl_cost=imp["cost"] / imp["ompl_cost"] if imp["ompl_cost"] > 0 else None,
        )
    return out


_SERVING: list[bool] = []  # [True] once this process's forkserver has served a child


def _no_op() -> None:
    """The probe child of :meth:`OmplPeer.warm_up`."""


def _context():
    if "forkserver" in mp.get_all_start_methods():
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(_PRELOAD)  # effective when the forkserver starts (once per process)
        return ctx
    return mp.get_context("spawn")


class OmplPeer:
    """One OMPL planner in a watched child process (see the module docstring)."""

    name = "ompl-peer"  # each registered subclass gets its own name
    # Without a budget a run is timed by the work clock (callbacks), so it is reproducible per seed;
    # under a budget it is wall-clock driven, like every planner stopped by its budget.
    bit_for_bit: ClassVar[bool] = True
    budget_use: ClassVar[str] = "anytime"
    budget_clock: ClassVar[str] = "wall"  # OMPL times the solve itself: a budget's own clock does not reach it
    # why the peer is broken (its measured crash rate) or None: it stays runnable, the default campaign
    # leaves it out and its tables do not rank it
    broken: ClassVar[str | None] = None
    _child_target = staticmethod(child_main)  # the child's entry point (tests substitute a misbehaving one)
    params: OmplParams

    def __init__(self, params: OmplParams | None = None) -> None:
        self.params = params or OmplParams()

    @classmethod
    def unavailable(cls, quick: bool = False) -> str | None:
        """See :func:`ompl_problem` (the registry asks before building a peer)."""
        return ompl_problem(cls.name, quick)

    @staticmethod
    def compile_kernels() -> None:
        """Nothing to compile in the planning process: the child's compiled edge tests are loaded by the
        forkserver (:mod:`planner.planners.ompl.preload`)."""

    @staticmethod
    def warm_up(scenario=None) -> None:
        """Start the forkserver (importing ompl and loading the compiled edge tests there) and wait until it
        serves, then prepare ``scenario``'s payload, so that a timed run pays neither. Not needed for
        correctness."""
        ctx = _context()
        if ctx.get_start_method() == "forkserver" and not _SERVING:
            forkserver.ensure_running()
            # the server accepts its first request once its preload is done: one empty child waits for it
            probe = ctx.Process(target=_no_op, daemon=True)
            probe.start()
            probe.join()
            _SERVING.append(True)
        if scenario is not None:
            _payload(scenario)

    def _fail(self, scenario, stats: dict) -> PlanResult:
        return result_from_controls(self.name, self.params, scenario, np.zeros(0), stats=stats)

    def plan(self, scenario, rng: np.random.Generator, budget: Budget | None = None) -> PlanResult:
        problem = ompl_problem(self.name)
        if problem:
            raise RuntimeError(problem)
        p = self.params
        t0, t0_wall = time.perf_counter(), time.time()
        timed = budget is not None and budget.seconds is not None
        total = max(0.0, budget.seconds - budget.elapsed()) if timed else p.time_s
        deadline_wall = t0_wall + total - p.reserve_s if timed else None
        seed = int(rng.integers(0, 2**31 - 1))
        if timed and total - p.reserve_s < MIN_SOLVE_S:  # e.g. the protocol's last sliver of a deadline
            return self._fail(
                scenario,
                {
                    "seed": seed,
                    "unfinished": True,
                    "anytime": [],
                    "improvements": 0,
                    "error": f"budget {total:.3f} s too short to start a run",
                    "wall_time_s": time.perf_counter() - t0,
                },
            )
        payload = _payload(scenario)
        ctx = _context()
        recv, send = ctx.Pipe(duplex=False)
        proc = ctx.Process(
            target=self._child_target, args=(send, payload, self.name, deadline_wall, seed, p), daemon=True
        )
        proc.start()
        send.close()
        # without a budget the child's cap is time_s of solving after its setup (fields, OMPL)
        wait_until = t0 + (total + p.margin_s if timed else total + p.margin_s + 5.0)
        improvements: list[dict[str, Any]] = []
        final, crashed = None, False
        try:
            while final is None:
                left = wait_until - time.perf_counter()
                if left <= 0 or not recv.poll(left):
                    break  # the watchdog's time is up
                msg = recv.recv()
                if msg.get("type") == "improvement":
                    improvements.append(msg)
                else:
                    final = msg
        except (EOFError, OSError):
            crashed = True  # the child died without a final answer (OMPL crashed)
        finally:
            if proc.is_alive():
                proc.join(0.5)
            hung = proc.is_alive()
            if hung:
                proc.kill()
            proc.join(2.0)
            recv.close()
        stats: dict[str, Any] = {"seed": seed, "exitcode": proc.exitcode, "child_pid": proc.pid, "unfinished": False}
        if final is None:
            stats["error"] = (
                "watchdog: killed after budget + margin (hang)"
                if hung and not crashed
                else f"child process died (exit code {proc.exitcode})"
            )
            if deadline_wall is not None:  # what it found within its time still counts
                improvements = [imp for imp in improvements if imp["t_wall"] <= deadline_wall]
        else:
            final.pop("type", None)
            stats.update(final)
        shift = p.reserve_s if timed else 0.0
        curve, curve_controls, best, best_j = [], [], None, math.inf
        for i, imp in enumerate(improvements):
            if imp["success"] and imp["cost"] < best_j:
                best, best_j = i, imp["cost"]
                curve.append([imp["t_wall"] - t0_wall + shift, best_j])
                curve_controls.append(np.asarray(imp["controls"]))
        stats["anytime"] = curve
        stats["improvements"] = len(improvements)
        stats["infeasible_after_conversion"] = sum(imp["clipped"] for imp in improvements)
        stats["conversion"] = conversion_losses(improvements, best)
        # every solution read: [t_s, work (callbacks), J, success] (tests compare runs on the work clock)
        stats["improvement_log"] = [
            [imp["t_wall"] - t0_wall + shift, int(imp["work"]), imp["cost"], imp["success"]] for imp in improvements
        ]
        stats["wall_time_s"] = time.perf_counter() - t0
        if best is None:
            return self._fail(scenario, stats)
        stats["ompl_cost"] = improvements[best]["ompl_cost"]
        stats["simplified"] = bool(improvements[best].get("simplified", False))
        return result_from_controls(
            self.name,
            p,
            scenario,
            np.asarray(improvements[best]["controls"]),
            stats=stats,
            extras={"anytime_controls": curve_controls},
        )


@dataclass(frozen=True)
class OmplRefinedParams(RefineFields, OmplParams):
    """An OMPL peer's parameters (simplification on), then the refinement's
    (:class:`~planner.methods.refine.RefineFields`), and solve_fraction: the share of the budget (left
    when ``plan`` is called) given to OMPL's solve and simplification; refinement gets the rest."""

    simplify: bool = True
    solve_fraction: float = 0.7
    RANGES: ClassVar[dict] = {**OmplParams.RANGES, "solve_fraction": Range(0.0, 1.0, lo_open=True)}

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0 < self.solve_fraction <= 1:
            raise ValueError(f"solve_fraction: expected in (0, 1], got {self.solve_fraction}")


class OmplRefinedPeer(RefinedPlanner):
    """An OMPL peer whose best path, simplified by OMPL's PathSimplifier in the child, is converted and then
    refined by :func:`planner.methods.refine.refine_result` like our refined planners' plans
    (:class:`~planner.planners.refined.RefinedPlanner`), with the budget split by ``solve_fraction``.
    Refinement takes the rest of the budget, so a run's answer depends on it: ``budget_use`` "schedules"."""

    budget_clock: ClassVar[str] = "wall"
    broken: ClassVar[str | None] = None

    @classmethod
    def unavailable(cls, quick: bool = False) -> str | None:
        """See :func:`ompl_problem`."""
        return ompl_problem(cls.name, quick)

    def warm_up(self, scenario=None) -> None:
        """See :meth:`OmplPeer.warm_up`."""
        OmplPeer.warm_up(scenario)

    def plan(self, scenario, rng: np.random.Generator, budget: Budget | None = None) -> PlanResult:
        problem = ompl_problem(self.name)
        if problem:
            raise RuntimeError(problem)
        budget = budget if budget is not None else Budget(None)
        t0 = budget.elapsed()
        inner_budget, inner_params = None, self.inner_params()
        if budget.seconds is not None:  # OMPL gets solve_fraction of what is left, refinement the rest
            rest = (1.0 - self.params.solve_fraction) * max(0.0, budget.seconds - t0)
            inner_budget = BudgetLess(budget, rest)
            # a child that overruns (FMT* and BFMT* check their termination condition rarely) is killed
            # by the end of the whole budget at the latest; what it streamed before still counts
            inner_params = dataclasses.replace(inner_params, margin_s=min(inner_params.margin_s, rest))
        result = self._refined(scenario, rng, budget, inner_params, inner_budget)
        result.stats["wall_time_s"] = budget.elapsed() - t0
        result.stats["solve_fraction"] = self.params.solve_fraction
        result.stats["converted_cost"] = result.stats.get("unrefined_cost", result.cost if result.success else None)
        return result


# AORRTC (OMPL 2.0.1) segfaults or loops without checking its termination condition in a share of runs,
# on some seeds and not others: its runs are not reliably reproducible
_NOT_REPRODUCIBLE = ("ompl-aorrtc",)


def _tuned(base: type, name: str) -> type:
    """``base`` with the planner ``name``'s tuned defaults (:data:`~planner.planners.ompl.convert.TUNED`),
    or ``base`` itself when it has none; a module attribute, so that its values pickle."""
    over = TUNED.get(name)
    if not over:
        return base
    cls = dataclasses.make_dataclass(
        f"{base.__name__}_{name.replace('-', '_')}",
        [(k, type(v), dataclasses.field(default=v)) for k, v in over.items()],
        bases=(base,),
        frozen=True,
    )
    cls.__module__ = __name__
    cls.__doc__ = f"{base.__name__} with {name}'s tuned defaults {over} (docs/design/ompl-peers.md)."
    globals()[cls.__name__] = cls
    return cls


for _name in OMPL_PLANNERS:  # known names with or without ompl (building one says what is missing)
    _attrs: dict[str, Any] = {"broken": BROKEN.get(_name)}
    if _name in _NOT_REPRODUCIBLE:
        _attrs["bit_for_bit"] = False
    _cls = type(f"Ompl_{_name.replace('-', '_')}", (OmplPeer,), _attrs)
    globals()[_cls.__name__] = _cls  # a module attribute, so that a planner pickles (a process pool sends it)
    register(_name, _tuned(OmplParams, _name))(_cls)
    _refined = type(f"{_cls.__name__}_refined", (OmplRefinedPeer,), {**_attrs, "inner_cls": _cls})
    globals()[_refined.__name__] = _refined
    register(f"{_name}-refined", _tuned(OmplRefinedParams, _name))(_refined)
