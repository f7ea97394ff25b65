"""The planner contract, as checks any registered planner (built-in or plug-in) can be put through.

What every planner promises (:mod:`planner.planners.base`): it is a registered class with a frozen
parameter dataclass whose values the registry validates; ``plan(scenario, rng, budget)`` returns a
:class:`~planner.model.result.PlanResult` whose numbers are the scenario objective's for its controls,
whose plan is feasible and within the turn-rate bound; the same scenario, parameters and generator state
give the same result bit for bit (unless the class declares ``bit_for_bit = False``); the budget is used as
``budget_use`` declares; the planner pickles, and builds by name in a spawned worker process (a process
pool or a Dask worker, which loads plug-ins by name).

The checks run on two small scenarios (a 20 m square with and without one obstacle). Budgets run on a
step clock (every reading advances 1 ms), so that the budget checks depend only on what the planner does
and hold on any machine. ``costaware check-planner NAME`` prints them one line each; the test suite and a
plug-in's own tests call :func:`assert_planner` (or :func:`check_planner`)::

    from planner.planners.contract import assert_planner

    def test_my_planner_keeps_the_contract():
        assert_planner("my-planner")
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing as mp
import pickle
import typing
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from planner.methods.budget import Budget
from planner.model.result import PlanResult

__all__ = ["Check", "StepClock", "assert_planner", "check_planner", "contract_scenarios", "result_checks"]

SEED = 3  # the generator seed of the checked runs
STEP_S = 1e-3  # how far the step clock advances at every reading (s)


@dataclass(frozen=True)
class Check:
    """One check's outcome: its name (with the scenario, where it has one), passed or not, and a phrase
    saying what was found when it failed (or why it did not apply)."""

    name: str
    passed: bool
    detail: str = ""

    def line(self) -> str:
        """``pass  NAME`` or ``FAIL  NAME: DETAIL``, as ``costaware check-planner`` prints it."""
        return f"{'pass' if self.passed else 'FAIL'}  {self.name}{': ' + self.detail if self.detail else ''}"


class StepClock:
    """A clock that advances ``step`` seconds at every reading: timing that depends only on what the
    planner does (how often it consults its budget)."""

    def __init__(self, step: float = STEP_S) -> None:
        self.step = step
        self.t = 0.0

    def __call__(self) -> float:
        self.t += self.step
        return self.t


def _scenario_data(name: str, obstacles: list[dict[str, Any]]) -> dict[str, Any]:
    return {
        "name": name,
        "workspace": {"xmin": -10.0, "xmax": 10.0, "ymin": -10.0, "ymax": 10.0},
        "start": {"x": -8.0, "y": -8.0, "theta": 0.0},
        "goal": {"x": 8.0, "y": 8.0, "radius": 1.0},
        "costmap": {"source": "gp-prior", "seed": 3, "length_scale2": 5.0},
        "obstacles": obstacles,
    }


CONTRACT_SCENARIOS = {
    "open": _scenario_data("contract-open", []),
    "obstacle": _scenario_data("contract-obstacle", [{"type": "circle", "x": 0.0, "y": 0.0, "radius": 2.0}]),
}


def contract_scenarios() -> dict[str, Any]:
    """The scenarios the checks run on, by name: "open" (no obstacle) and "obstacle" (a 2 m disk between
    start and goal), both a 20 m square on a GP-prior cost map, a 22.6 m trip."""
    from planner.model.scenario import parse_scenario

    return {key: parse_scenario(data, f"<contract {key}>") for key, data in CONTRACT_SCENARIOS.items()}


# ------------------------------------------------------------------------------------------ the checks
def _fails(*problems: str | None) -> str:
    return "; ".join(p for p in problems if p)


def result_checks(name: str, scenario: Any, result: Any, label: str = "") -> list[Check]:
    """The checks of one result of planner ``name`` on ``scenario``: its shape and fields, the objective's
    verdict on its controls, its feasibility, and its search tree if it has one."""
    at = f" [{label}]" if label else ""
    if not isinstance(result, PlanResult):
        return [Check(f"returns a PlanResult{at}", False, f"got {type(result).__name__}")]
    car, obj, r = scenario.car, scenario.objective, result
    u = np.asarray(r.controls)
    shape = _fails(
        f"controls dtype {u.dtype}, not float64" if u.dtype != np.float64 else None,
        f"controls shape {u.shape}, not (K,)" if u.ndim != 1 else None,
    )
    if shape:
        return [Check(f"result shape{at}", False, shape)]
    k = len(u)
    states = np.asarray(r.states)
    rolled = car.rollout(np.array(scenario.start), u)[0]
    shape = _fails(
        f"states shape {states.shape}, not ({k + 1}, 3)" if states.shape != (k + 1, 3) else None,
        "states are not the rollout of the controls"
        if states.shape == rolled.shape and not np.allclose(states, rolled, rtol=0, atol=1e-9)
        else None,
        f"|u| = {np.max(np.abs(u)):.6g} rad/s above the bound {car.max_turn_rate:.6g}"
        if k and np.max(np.abs(u)) > car.max_turn_rate + 1e-12
        else None,
        f"planner field {r.planner!r}, not {name!r}" if r.planner != name else None,
        "stats has no wall_time_s" if not isinstance(r.stats, dict) or "wall_time_s" not in r.stats else None,
        f"duration {r.duration!r}, not {k} x t_s" if not math.isclose(r.duration, k * car.ts, abs_tol=1e-9) else None,
        "length is not duration x speed" if not math.isclose(r.length, r.duration * car.speed, abs_tol=1e-9) else None,
        "mean_cost is not J / T" if k and not math.isclose(r.mean_cost, r.cost / r.duration, rel_tol=1e-9) else None,
    )
    m = obj.plan_metrics(np.array(scenario.start), u)
    verdict = _fails(
        f"J {r.cost!r}, the objective gives {m.cost!r}"
        if not math.isclose(r.cost, m.cost, rel_tol=1e-12, abs_tol=1e-12)
        else None,
        f"feasible {r.feasible}, the objective says {m.feasible}" if r.feasible != m.feasible else None,
        f"success {r.success}, the objective says {m.feasible and m.reached_goal and k > 0}"
        if r.success != (m.feasible and m.reached_goal and k > 0)
        else None,
    )
    checks = [
        Check(f"result shape{at}", not shape, shape),
        Check(f"objective verifies the result{at}", not verdict, verdict),
        Check(f"feasible plan{at}", bool(m.feasible), "" if m.feasible else "the plan crosses an obstacle or a border"),
    ]
    if r.tree is not None:
        checks.append(_tree_check(scenario, r.tree, at))
    return checks


def _tree_check(scenario: Any, tree: Any, at: str) -> Check:
    """Every edge of the search tree joins its parent to its node, within the turn bound, and is feasible."""
    car = scenario.car
    n = len(tree.parents)
    if tree.nodes.shape != (n, 3) or len(tree.edges) != n:
        return Check(f"search tree{at}", False, f"{tree.nodes.shape} nodes, {n} parents, {len(tree.edges)} edges")
    if n and (tree.parents[0] != -1 or np.any(tree.parents[1:] >= np.arange(1, n))):
        return Check(f"search tree{at}", False, "parents do not come before their children")
    for i in range(1, n):
        edge = tree.edges[i]
        if not (np.allclose(edge[0], tree.nodes[tree.parents[i]]) and np.allclose(edge[-1], tree.nodes[i])):
            return Check(f"search tree{at}", False, f"edge {i} does not join its parent to its node")
        u = np.diff(edge[:, 2]) / car.ts
        if np.any(np.abs(u) > car.max_turn_rate + 1e-9):
            return Check(f"search tree{at}", False, f"edge {i} turns faster than the bound")
        ev = scenario.objective.evaluate(edge[0], np.clip(u, -car.max_turn_rate, car.max_turn_rate)[None, :])
        if not ev.feasible[0]:
            return Check(f"search tree{at}", False, f"edge {i} is infeasible")
    return Check(f"search tree{at}", True)


def _same(a: Any, b: Any) -> str:
    """Why two results differ, or ""."""
    if not (isinstance(a, PlanResult) and isinstance(b, PlanResult)):
        return "not two PlanResults"
    if not np.array_equal(a.controls, b.controls):
        return "other controls"
    if a.cost != b.cost or a.success != b.success:
        return f"J {a.cost!r} vs {b.cost!r}, success {a.success} vs {b.success}"
    return ""


def _registry_checks(name: str, params: dict[str, Any]) -> Iterator[Check]:
    """Registered (what the registry checks without running it), builds with ``params``, validates them."""
    from planner.planners.base import REGISTRY, ParamError, budget_use, build_planner, planner_problem
    from planner.planners.plugins import static_problem

    problem = planner_problem(name)
    yield Check("registered", problem is None, problem or "")
    if problem is not None:
        return
    problem = static_problem(name, REGISTRY[name][0])
    yield Check("class and parameter dataclass", problem is None, problem or "")
    try:
        planner = build_planner(name, **params)
        use = budget_use(planner)
    except ValueError as exc:
        yield Check("builds with its parameters", False, str(exc))
        return
    yield Check("builds with its parameters", True, f"budget_use {use}")
    bad = {"__not_a_parameter__": 1}
    hints = typing.get_type_hints(REGISTRY[name][1])
    numeric = [f.name for f in dataclasses.fields(REGISTRY[name][1]) if hints.get(f.name) in (int, float)]
    if numeric:
        bad[numeric[0]] = float("nan")
    refused = []
    for key, value in bad.items():
        try:
            build_planner(name, **{key: value})
        except ParamError as exc:
            refused.append(exc.param == key)
        else:
            refused.append(False)
    yield Check(
        "validates its parameters",
        all(refused),
        "" if all(refused) else f"accepted {', '.join(k for k, ok in zip(bad, refused, strict=True) if not ok)}",
    )


def _budget_checks(name: str, params: dict[str, Any], scenario: Any, free_run: Any, bit_for_bit: bool) -> list[Check]:
    """The budget as ``budget_use`` declares it, on the step clock: a zero budget gives no plan; "stops": a
    budget that does not stop the run changes nothing and one that stops it gives no success; "anytime": a
    best-so-far curve in stats["anytime"], and a shorter budget returns the curve's plan at that budget;
    every use: the run returns within its budget."""
    from planner.planners.base import budget_use, build_planner

    make: Callable[[], Any] = lambda: build_planner(name, **params)  # noqa: E731
    use = budget_use(make())
    rng = lambda: np.random.default_rng(SEED)  # noqa: E731
    zero = make().plan(scenario, rng(), Budget(0.0))
    checks = [
        Check(
            "zero budget gives no plan",
            not zero.success and bool(zero.stats.get("unfinished")),
            ""
            if not zero.success and zero.stats.get("unfinished")
            else f"success {zero.success}, stats['unfinished'] {zero.stats.get('unfinished')!r}",
        )
    ]
    if not bit_for_bit or getattr(make(), "budget_clock", "budget") == "wall":
        why = "is not bit for bit" if not bit_for_bit else "times itself with the wall clock (budget_clock)"
        checks.append(Check(f"budget use {use}", True, f"not checked on the step clock: the planner {why}"))
        return checks
    long_budget = Budget(1e6, clock=StepClock())
    long = make().plan(scenario, rng(), long_budget)
    spent = long_budget.elapsed()
    if use == "stops":
        differs = _same(long, free_run)
        short_budget = Budget(0.5 * spent, clock=StepClock())
        short = make().plan(scenario, rng(), short_budget)
        problem = _fails(
            f"a budget that does not stop the run changed it ({differs})" if differs else None,
            f"stopped at {0.5 * spent:.3g} s of {spent:.3g} s, it succeeded" if short.success else None,
            "a stopped run does not say stats['unfinished']" if not short.stats.get("unfinished") else None,
            f"returned at {short_budget.elapsed():.3g} s, after its budget {0.5 * spent:.3g} s"
            if short_budget.elapsed() > 0.5 * spent + 0.01
            else None,
        )
        checks.append(Check("budget use stops", not problem, problem))
    elif use == "anytime":
        curve = long.stats.get("anytime")
        pairs = np.array(curve if curve else [], dtype=float).reshape(-1, 2) if isinstance(curve, list) else None
        problem = _fails(
            "no stats['anytime'] list of [t_s, J]" if pairs is None else None,
            "J of stats['anytime'] does not decrease"
            if pairs is not None and np.any(np.diff(pairs[:, 1]) >= 0)
            else None,
            "stamps of stats['anytime'] are not in order"
            if pairs is not None and np.any(np.diff(pairs[:, 0]) < 0)
            else None,
            "the run's J is not its curve's last"
            if pairs is not None and len(pairs) and not math.isclose(long.cost, pairs[-1, 1], rel_tol=1e-12)
            else None,
        )
        if not problem and pairs is not None and len(pairs):
            b = float(pairs[0, 0]) + 1e-6  # just after the first stamp: the first plan
            short_budget = Budget(b, clock=StepClock())
            short = make().plan(scenario, rng(), short_budget)
            problem = _fails(
                f"with budget {b:.4g} s J {short.cost!r}, the curve says {pairs[0, 1]!r}"
                if not (short.success and math.isclose(short.cost, pairs[0, 1], rel_tol=1e-12))
                else None,
                f"returned at {short_budget.elapsed():.4g} s, after its budget {b:.4g} s"
                if short_budget.elapsed() >= b
                else None,
            )
        checks.append(Check("budget use anytime", not problem, problem))
    else:
        b = 0.5 * spent
        short_budget = Budget(b, clock=StepClock())
        make().plan(scenario, rng(), short_budget)
        late = short_budget.elapsed() > b + 0.01
        checks.append(
            Check(
                "budget use schedules",
                not late,
                f"returned at {short_budget.elapsed():.3g} s, after its budget {b:.3g} s" if late else "",
            )
        )
    return checks


def _plan_in_worker(name: str, params: dict[str, Any], data: dict[str, Any], seed: int) -> tuple[Any, float, bool]:
    """Run in a spawned process: build the planner by name (loading a plug-in there) and plan once."""
    from planner.model.scenario import parse_scenario
    from planner.planners import make_planner

    r = make_planner(name, **params).plan(parse_scenario(data, "<contract worker>"), np.random.default_rng(seed))
    return r.controls, r.cost, r.success


def _portability_checks(name: str, params: dict[str, Any], scenario: Any, run: Any, bit_for_bit: bool, worker: bool):
    """The planner and its result pickle (a process pool sends both); it builds by name and plans alike in a
    spawned worker process."""
    from planner.planners.base import build_planner

    try:
        planner = pickle.loads(pickle.dumps(build_planner(name, **params)))
        again = planner.plan(scenario, np.random.default_rng(SEED))
        pickle.loads(pickle.dumps(again))
        differs = _same(again, run) if bit_for_bit else ""
        yield Check("picklable", not differs, f"the unpickled planner gives {differs}" if differs else "")
    except Exception as exc:  # noqa: BLE001 - the check reports any failure
        yield Check("picklable", False, f"{type(exc).__name__}: {(str(exc).splitlines() or [''])[0]}")
    if not worker:
        return
    try:
        with ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("spawn")) as pool:
            controls, cost, success = pool.submit(
                _plan_in_worker, name, params, CONTRACT_SCENARIOS["obstacle"], SEED
            ).result()
        differs = ""
        if bit_for_bit and not (np.array_equal(controls, run.controls) and cost == run.cost):
            differs = f"J {cost!r} there, {run.cost!r} here"
        yield Check("runs in a spawned worker process", not differs, differs)
    except Exception as exc:  # noqa: BLE001
        yield Check(
            "runs in a spawned worker process", False, f"{type(exc).__name__}: {(str(exc).splitlines() or [''])[0]}"
        )


def check_planner(
    name: str,
    params: dict[str, Any] | None = None,
    *,
    worker: bool = True,
    progress: Callable[[Check], None] | None = None,
) -> list[Check]:
    """Put planner ``name`` (with parameter overrides ``params``) through the contract; every check, in
    order (``progress`` is called with each as it is made). ``worker``: also build and run it in a spawned
    process (a few seconds). A planner that cannot be built stops the checks there."""
    params = dict(params or {})
    out: list[Check] = []

    def add(check: Check) -> None:
        out.append(check)
        if progress is not None:
            progress(check)

    for check in _registry_checks(name, params):
        add(check)
        if not check.passed and check.name in ("registered", "builds with its parameters"):
            return out
    from planner.planners.base import build_planner

    bit_for_bit = bool(getattr(build_planner(name, **params), "bit_for_bit", True))
    scenarios = contract_scenarios()
    runs = {}
    for key, sc in scenarios.items():
        try:
            r1 = build_planner(name, **params).plan(sc, np.random.default_rng(SEED))
            r2 = build_planner(name, **params).plan(sc, np.random.default_rng(SEED))
        except Exception as exc:  # noqa: BLE001 - a crash is a failed check
            add(Check(f"plans [{key}]", False, f"{type(exc).__name__}: {(str(exc).splitlines() or [''])[0]}"))
            continue
        runs[key] = r1
        for check in result_checks(name, sc, r1, key):
            add(check)
        if not isinstance(r1, PlanResult):
            continue
        differs = _same(r1, r2)
        if bit_for_bit:
            add(
                Check(
                    f"deterministic for a seed [{key}]",
                    not differs,
                    f"two runs of seed {SEED}: {differs}" if differs else "",
                )
            )
        else:
            add(Check(f"deterministic for a seed [{key}]", True, "not checked: the class says bit_for_bit = False"))
    sc = scenarios["obstacle"]
    if isinstance(runs.get("obstacle"), PlanResult):
        try:
            for check in _budget_checks(name, params, sc, runs["obstacle"], bit_for_bit):
                add(check)
        except Exception as exc:  # noqa: BLE001
            add(Check("budget", False, f"{type(exc).__name__}: {(str(exc).splitlines() or [''])[0]}"))
        for check in _portability_checks(name, params, sc, runs["obstacle"], bit_for_bit, worker):
            add(check)
    return out


def assert_planner(name: str, params: dict[str, Any] | None = None, *, worker: bool = True) -> None:
    """The pytest helper: :func:`check_planner`, raising AssertionError listing every failed check."""
    failed = [c for c in check_planner(name, params, worker=worker) if not c.passed]
    assert not failed, f"planner {name} breaks the contract:\n" + "\n".join(c.line() for c in failed)
