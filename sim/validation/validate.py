"""``validate``: a plan's Monte Carlo validation on a scenario, with the falsifier and the margin to failure
when asked, and its files (validation.sqlite, report.md with figures, ensemble.rrd) when given a folder."""

from __future__ import annotations

import contextlib
import math
import os
import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from planner.api import resolve_scenario
from planner.model.result import PlanResult
from planner.model.scenario import Scenario
from planner.protocol import ProtocolResult
from planner.util.checks import (
    ArgumentTypeError,
    check_callable,
    check_choice,
    check_int,
    check_number,
    check_path,
    check_type,
)
from planner.util.files import folder_lock
from planner.util.progress import task
from sim.execution.execute import Perturbation, start_problem
from sim.execution.sensing import MODES
from sim.execution.simulate import check_plan
from sim.validation.conditions import ConditionError, VarySpec, known_keys, parse_vary
from sim.validation.falsify import FALSIFY_MEASURES, cross_entropy_search, margin_bisection, search_box
from sim.validation.montecarlo import MEASURES, ValidationResult, make_tasks, trial_runner
from sim.validation.stats import summarise

__all__ = ["check_request", "check_start", "plan_controls", "validate"]

FALSIFY_TRIAL_BASE = 1_000_000  # trial indices of the falsifier's samples (their own noise seeds)
CONFIRM_TRIAL_BASE = 2_000_000  # trial indices of the confirmation re-runs (noise seeds shared by both)
CONFIRM_RUNS = 20  # re-runs of each worst condition with fresh noise seeds
SMOOTHING_NEIGHBOURS = 10  # the falsifier's worst condition: the worst mean over this many nearest samples


def plan_controls(plan: PlanResult | ProtocolResult | np.ndarray) -> tuple[np.ndarray, float | None, str]:
    """(controls, J_plan or None, planner name) of what ``validate`` accepts as a plan."""
    if isinstance(plan, ProtocolResult):
        if plan.best is None:
            raise ValueError(f"plan: {plan.planner} found no successful run: nothing to validate")
        plan = plan.best
    if isinstance(plan, PlanResult):
        return np.asarray(plan.controls, dtype=float), float(plan.cost), plan.planner
    u = np.asarray(plan, dtype=float)
    if u.ndim != 1 or u.size == 0:
        raise ValueError(f"plan: expected a non-empty control sequence (K,) in rad/s, got shape {u.shape}")
    return u, None, "controls"


def check_request(
    specs: tuple[VarySpec, ...],
    trials: int,
    falsify: str | None,
    margin: str | None,
    level: float,
    sensing: str = "ekf",
    confirm_runs: int = CONFIRM_RUNS,
) -> None:
    """Raise ConditionError (one line naming the flag) for a request that cannot run."""
    if sensing not in MODES:
        raise ConditionError(f"--sensing: expected one of {', '.join(MODES)}, got {sensing!r}")
    if sensing == "ideal":
        sensed = [s.key for s in specs if known_keys()[s.key][0] == "sensing"]
        if sensed:
            raise ConditionError(f"--vary {sensed[0]}: a sensing key has no effect with --sensing ideal")
    if trials < 1:
        raise ConditionError(f"--trials: expected an integer >= 1, got {trials}")
    if falsify is not None:
        if falsify not in FALSIFY_MEASURES:
            raise ConditionError(f"--falsify: unknown measure {falsify!r} (known: {', '.join(FALSIFY_MEASURES)})")
        if not search_box(specs)[0]:
            raise ConditionError("--falsify: nothing to search: give --vary KEY=LO:HI or KEY=N(MU,SIGMA)")
    if margin is not None:
        spec = next((s for s in specs if s.key == margin), None)
        if spec is None or spec.bounds[1] <= spec.bounds[0]:
            raise ConditionError(f"--margin {margin}: give its range with --vary {margin}=LO:HI (or N(MU,SIGMA))")
    if not (0.0 < level < 1.0):
        raise ConditionError(f"--level: expected a probability in (0, 1), got {level}")
    if confirm_runs < 0:
        raise ConditionError(f"--confirm: expected an integer >= 0, got {confirm_runs}")


def check_start(scenario: Scenario, specs: tuple[VarySpec, ...]) -> None:
    """Raise ConditionError unless every corner of the varied start offsets' box starts the robot inside the
    scenario's workspace (:func:`sim.execution.execute.start_problem`)."""
    box = {s.key: s.bounds for s in specs if s.key in ("offset_x_m", "offset_y_m")}
    for ox in box.get("offset_x_m", (0.0,)):
        for oy in box.get("offset_y_m", (0.0,)):
            problem = start_problem(scenario.world, scenario.start, Perturbation(offset_x_m=ox, offset_y_m=oy))
            if problem:
                raise ConditionError(f"--vary {problem}")


def validate(
    scenario: Scenario | str | os.PathLike,
    plan: PlanResult | ProtocolResult | np.ndarray,
    *,
    trials: int = 200,
    vary: Mapping[str, Any] | list[str] | None = None,
    seed: int = 0,
    workers: int | None = None,
    scheduler: Any = None,
    falsify: str | None = None,
    margin: str | None = None,
    level: float = 0.01,
    margin_steps: int = 6,
    confirm_runs: int = CONFIRM_RUNS,
    sensing: str = "ekf",
    out: str | os.PathLike | None = None,
    on_row: Callable[[dict[str, Any]], None] | None = None,
) -> ValidationResult:
    """Run ``trials`` closed-loop MuJoCo executions of ``plan`` on ``scenario``, each under conditions drawn
    from ``vary`` (``{"actuator_noise_rad_s": "0:0.5", "offset_x_m": "N(0,0.05)", "payload_kg": 1.0}`` or
    ``--vary`` strings; see :mod:`sim.validation.conditions`) for trial i from ``SeedSequence([seed, i])``,
    on ``workers`` processes or the Dask cluster ``scheduler``, and return the :class:`ValidationResult`.
    ``falsify`` (a measure) adds the cross-entropy worst-case search with the same number of simulations,
    ``margin`` (a varied key) the margin to failure at ``level`` (see :mod:`sim.validation.falsify`);
    ``confirm_runs`` re-runs of the falsifier's and the Monte Carlo's worst conditions compare them (0: none).
    ``sensing`` "ekf" (the default sensing, its fields varied by ``vary``) or "ideal" (the true pose: the
    sensing keys then have no effect and are refused). With
    ``out`` a folder, writes validation.sqlite, report.md (+ figures/) and ensemble.rrd there. ``scenario``
    may be a built-in name or a TOML path. Every argument is checked before any trial (:func:`_check_args`).
    Each stage (the Monte Carlo, the falsifier, the confirmation, the margin search) counts its finished
    simulations as progress (:mod:`planner.util.progress`), in this process whatever runs them."""
    t0 = time.perf_counter()
    _check_args(plan, trials, vary, seed, workers, scheduler, falsify, margin, level, margin_steps, confirm_runs)
    check_choice(sensing, "validate: sensing", MODES)
    check_path(out, "validate: out", none=True)
    check_callable(on_row, "validate: on_row")
    scenario = resolve_scenario(scenario, "validate: scenario")
    if out is not None:
        from sim.validation.outputs import check_out

        check_out(out, "validate: out")
    specs = parse_vary(vary)
    check_request(specs, trials, falsify, margin, level, sensing, confirm_runs)
    check_start(scenario, specs)
    controls, plan_cost, planner = plan_controls(plan)
    tasks = make_tasks(scenario, controls, plan_cost, specs, seed, range(trials), sensing=sensing)
    with contextlib.ExitStack() as held:
        runner = held.enter_context(trial_runner(workers, scheduler, scenario))  # the cluster answers first
        if out is not None:  # then no other validation may write the folder until this one has
            held.enter_context(folder_lock(out, "validation"))
        result = _montecarlo(scenario, specs, planner, seed, tasks, runner, on_row)
        result.sensing = sensing
        run = {"runner": runner, "scenario": scenario, "sensing": sensing, "confirm": confirm_runs}
        if falsify is not None:
            result.falsification = _falsify(result, specs, controls, plan_cost, falsify, trials, run)
        if margin is not None:
            result.margin = _margin(
                scenario, specs, controls, plan_cost, seed, trials, margin, level, margin_steps, run
            )
        result.wall_s = time.perf_counter() - t0
        if out is not None:
            from sim.validation.outputs import write_outputs

            result.paths = write_outputs(out, scenario, plan, controls, plan_cost, result, tasks)
    return result


def _check_args(
    plan, trials, vary, seed, workers, scheduler, falsify, margin, level, margin_steps, confirm_runs
) -> None:
    """The types and ranges of :func:`validate`'s arguments, each error one line naming it."""
    check_plan(plan, "validate: plan")
    check_int(trials, "validate: trials", low=1)
    if vary is not None and not isinstance(vary, Mapping):
        check_type(vary, "validate: vary", list | tuple, "a mapping {key: spec} or a list of 'KEY=SPEC' strings")
        bad = next((v for v in vary if not isinstance(v, str)), None)
        if bad is not None:
            raise ArgumentTypeError(f"validate: vary: expected 'KEY=SPEC' strings, got {bad!r}")
    check_int(seed, "validate: seed", low=0)
    check_int(workers, "validate: workers", low=1, none=True)
    if scheduler is not None and not isinstance(scheduler, str) and not hasattr(scheduler, "submit"):
        raise ArgumentTypeError(
            f"validate: scheduler: expected an address tcp://HOST:PORT or a distributed.Client, got {scheduler!r}"
        )
    check_choice(falsify, "validate: falsify", tuple(FALSIFY_MEASURES), none=True)
    check_type(margin, "validate: margin", str, "the name of a varied key", none=True)
    check_number(level, "validate: level", low=0.0, high=1.0, low_open=True, high_open=True)
    check_int(margin_steps, "validate: margin_steps", low=1)
    check_int(confirm_runs, "validate: confirm_runs", low=0)


def _montecarlo(scenario, specs, planner, seed, tasks, runner, on_row) -> ValidationResult:
    with task("Monte Carlo", len(tasks), "trials") as bar:

        def counted(row: dict[str, Any]) -> None:
            if on_row is not None:
                on_row(row)
            bar.update()

        rows = runner(tasks, counted)
    intervals, summary = summarise(rows, MEASURES)
    return ValidationResult(
        scenario=scenario.name,
        planner=planner,
        seed=int(seed),
        vary=[s.describe() for s in specs],
        trials=[{k: v for k, v in r.items() if k != "path"} for r in rows],
        summary=summary,
        intervals=intervals,
        trajectories=[r["path"] for r in rows],
    )


def _worst(rows: list[dict[str, Any]], measure: str) -> dict[str, Any] | None:
    sign = FALSIFY_MEASURES.get(measure, 1)
    finite = [r for r in rows if math.isfinite(r[measure])]
    return max(finite, key=lambda r: sign * r[measure]) if finite else None


def _falsify(result, specs, controls, plan_cost, measure, budget, run) -> dict[str, Any]:
    searched, lo, hi, fixed = search_box(specs)
    sc = run["scenario"]
    seen: list[dict[str, Any]] = []
    sign = FALSIFY_MEASURES[measure]

    with task(f"falsify {measure}", budget, "simulations") as bar:

        def f(x: np.ndarray) -> np.ndarray:
            values = [fixed | {s.key: s.cast(v) for s, v in zip(searched, row, strict=True)} for row in x]
            first = FALSIFY_TRIAL_BASE + len(seen)
            trials = range(first, first + len(x))
            tasks = make_tasks(
                sc, controls, plan_cost, specs, result.seed, trials, values=values, sensing=run["sensing"]
            )
            rows = run["runner"](tasks, lambda _row: bar.update())
            seen.extend({k: v for k, v in r.items() if k != "path"} for r in rows)
            finite = [r[measure] for r in seen if math.isfinite(r[measure])]
            if finite:
                bar.describe(f"worst {measure} {max(finite, key=lambda v: sign * v):.4g}")
            return np.array([r[measure] for r in rows])

        found = cross_entropy_search(f, lo, hi, budget, seed=result.seed, maximize=sign > 0)
    mc = _worst(result.trials, measure)
    ce = seen[found["index"]]
    out = {
        "measure": measure,
        "direction": "max" if FALSIFY_MEASURES[measure] > 0 else "min",
        "simulations": len(seen),
        "falsifier_worst": {"value": ce[measure], "params": ce["params"], "trial": ce["trial"], "seed": ce["seed"]},
        "montecarlo_worst": None
        if mc is None
        else {"value": mc[measure], "params": mc["params"], "trial": mc["trial"], "seed": mc["seed"]},
        "falsifier_failures": sum(not r["success"] for r in seen),
        "samples": seen,
    }
    cand = _smoothed_worst(seen, searched, lo, hi, measure)
    out["falsifier_condition"] = cand
    if mc is not None and run["confirm"] > 0:
        out["confirmation"] = _confirm(
            cand["params"], mc["params"], measure, controls, plan_cost, specs, result.seed, run
        )
    return out


def _smoothed_worst(seen, searched, lo, hi, measure) -> dict[str, Any]:
    """The falsifier's worst condition: the sample whose SMOOTHING_NEIGHBOURS nearest samples (itself
    included, distances in the box scaled to [0, 1]) have the worst mean measure. Why not the single worst
    draw: for given conditions the measure is noisy, and the searched region holds many samples, so their
    local mean finds the worst condition where the extreme draw finds the luckiest noise."""
    sign = FALSIFY_MEASURES[measure]
    x = np.array([[r["params"][s.key] for s in searched] for r in seen], dtype=float)
    x = (x - lo) / np.where(hi > lo, hi - lo, 1.0)
    v = np.array([r[measure] for r in seen], dtype=float)
    v = np.where(np.isfinite(v), v, -sign * np.inf)
    k = min(SMOOTHING_NEIGHBOURS, len(seen))
    d = ((x[:, None, :] - x[None, :, :]) ** 2).sum(axis=2)
    near = np.argsort(d, axis=1, kind="stable")[:, :k]
    local = v[near].mean(axis=1)
    best = int(np.argmax(sign * local))
    return {"params": seen[best]["params"], "local_mean": float(local[best]), "neighbours": k, "sample": best}


def _confirm(ce_params, mc_params, measure, controls, plan_cost, specs, seed, run) -> dict[str, Any]:
    """Re-run the falsifier's and the Monte Carlo's worst conditions on the same ``CONFIRM_RUNS`` fresh noise
    seeds. Why: the measure is noisy for given conditions (actuator and sensing noise), so one extreme draw
    says little about its condition; the paired mean difference (worse = positive) and its 95 % interval
    compare the conditions themselves."""
    n = run["confirm"]
    trials = range(CONFIRM_TRIAL_BASE, CONFIRM_TRIAL_BASE + n)
    values = {}
    with task("confirm worst conditions", 2 * n, "simulations") as bar:
        for name, params in (("falsifier", ce_params), ("montecarlo", mc_params)):
            tasks = make_tasks(
                run["scenario"], controls, plan_cost, specs, seed, trials, values=[params] * n, sensing=run["sensing"]
            )
            rows = run["runner"](tasks, lambda _row: bar.update())
            values[name] = np.array([r[measure] for r in rows], dtype=float)
    sign = FALSIFY_MEASURES[measure]
    diff = sign * (values["falsifier"] - values["montecarlo"])
    half = 1.96 * float(diff.std(ddof=1)) / math.sqrt(n) if n > 1 else math.inf
    return {
        "runs": n,
        "falsifier_mean": float(values["falsifier"].mean()),
        "montecarlo_mean": float(values["montecarlo"].mean()),
        "worse_by": float(diff.mean()),
        "worse_by_ci95": [float(diff.mean()) - half, float(diff.mean()) + half],
    }


def _margin(sc, specs, controls, plan_cost, seed, n, key, level, steps, run) -> dict[str, Any]:
    spec = next(s for s in specs if s.key == key)
    lo, hi = spec.bounds

    # at most 2 + steps values of the key (both ends, then each bisection step), n trials each: the search
    # ends after the first two when the margin lies outside the range
    with task(f"margin {key}", (2 + steps) * n, "trials") as bar:

        def failures_at(x: float) -> tuple[int, int]:
            fixed = {key: spec.cast(x)}
            tasks = make_tasks(sc, controls, plan_cost, specs, seed, range(n), fixed=fixed, sensing=run["sensing"])
            rows = run["runner"](tasks, lambda _row: bar.update())
            k = sum(not r["success"] for r in rows)
            bar.describe(f"{key} = {x:.4g}: {k}/{n} failed")
            return k, n

        out = margin_bisection(failures_at, lo, hi, level, steps)
    return {"key": key, "level": level, "rule": "point estimate failures/N > level", "trials": n} | out
