"""Anytime benchmark (``costaware bench anytime``): J / fast-marching lower bound per (planner, scenario,
budget), over seeds, for any registered planners; success counts; routes; a JSON summary, a Markdown table
and plots of J / lower bound against the budget.

Honest budgets. How a planner is run follows its declared ``budget_use`` (:data:`planner.planners.base.
BUDGET_USES`), never a guess from its name:

- "schedules" (the default: the planner plans its work with the budget, e.g. refinement with the rest of
  it): one deadline-protocol trial (:func:`planner.protocol.run_until`) per budget;
- "stops" (the budget only stops a run): one trial at the longest budget; the result at budget t is the
  best run that ended by t (``ProtocolResult.best_at``), which is what a trial with deadline t returns,
  because run k is the same in both;
- "anytime" (one run improves its plan and reports its best-so-far curve): one run with the longest
  budget; the result at t is the curve's value at t (``stats["anytime"]``).

The test suite checks both shortcuts against separate runs where they are claimed. Every task is one
(scenario, planner, seed) run or trial -- one per budget for "schedules" -- and is timed at normal
priority in its own worker process (BLAS and numba threads pinned to 1), a local one or one of a Dask
cluster (``scheduler``: the tasks and the lower bounds run there, the results are written here; its
workers should run one thread each, with those variables set to 1, so that no two tasks share a process).
The lower bound (:func:`planner.bounds.lower_bound_estimate`) is computed once per scenario, before any
task, cached in the output folder, and counted in no planner's budget; so are warm-ups that are not part
of planning (the cost map and distance caches of the scenario, the OMPL peers' forkserver).

Output folder: ``config.json`` (each invocation's settings), ``bounds.json`` (lower bounds),
``results.jsonl`` (one line per finished task, written as it finishes, so an interrupted campaign resumes
with ``--resume``), and, made from them, ``summary.json``, ``table.md`` and ``plots/`` (one PNG per
scenario and an overview). Every row records the load average at its start. One campaign at a time writes
a folder (:func:`planner.util.files.folder_lock`); the rows of a task are appended whole or not at all and
a line torn by a killed campaign is cut before the next append (:func:`planner.util.files.append_lines`);
the other files are replaced whole (:func:`planner.util.files.atomic_output`). A failed write (a full disk)
raises its OSError, and the campaign resumes from the rows written.

Broken planners: one marked broken (:func:`planner.planners.base.broken_reason`, e.g. a peer that crashes
in most runs) is left out of :data:`DEFAULT_PLANNERS`; named with ``--planners`` it runs, and the table
lists it as broken instead of ranking it (never the row's best).

Route statistics: each row holds the route signature (which side of each obstacle,
:func:`planner.model.routes.route_signature`) of the plan it reports; the summary counts, per planner
and budget, how often a plan follows the best route known for its scenario (the route of the cheapest
plan of the whole campaign) and how many distinct routes the seeds found.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Iterable
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from planner import DEFAULT_PLANNER
from planner.bounds import lower_bound_estimate
from planner.model.routes import route_signature
from planner.model.scenario import load_scenario
from planner.planners import Budget, make_planner
from planner.planners.base import broken_reason, budget_use
from planner.protocol import run_generator, run_until
from planner.util import progress
from planner.util.files import append_lines, atomic_output, folder_lock, read_lines
from sim.app.bench.common import as_finished, process_pool
from sim.execution.pool import dask_as_finished, scheduler_client

__all__ = [
    "BUDGETS",
    "DEFAULT_PLANNERS",
    "Task",
    "bench_anytime",
    "estimate_wall_s",
    "make_report",
    "plan_tasks",
    "run_task",
    "summarize",
]

BUDGETS = (0.5, 1.0, 2.0, 5.0, 10.0)
SEEDS = 5
# our anytime planners and refined planners against every OMPL peer (when installed) that is not marked
# broken (planner.planners.base.broken_reason: it crashes in most runs)
DEFAULT_PLANNERS = tuple(
    name
    for name in (
        "geodesic-refined",
        "ce-rrt-informed",
        "ce-rrt-refined",
        "lattice-astar-refined",
        "ompl-rrtstar",
        "ompl-informedrrtstar",
        "ompl-sorrtstar",
        "ompl-bitstar",
        "ompl-aorrtc",
        "ompl-fmt",
        "ompl-bfmt",
    )
    if not broken_reason(name)
)
RESULTS = "results.jsonl"
BOUNDS = "bounds.json"
CONFIG = "config.json"  # every invocation's scenarios, planners, budgets, seeds and workers
PINNED = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")
PLOT_FLOOR = 1e-5  # J / lower bound - 1 at or below this is drawn at it (the log axis has no 0)
TASK_OVERHEAD_S = 1.5  # measured per task: scenario and planner set-up, OMPL process start, scoring


@dataclass(frozen=True)
class Task:
    """One timed unit of work: ``planner`` on ``scenario`` with trial seed ``seed``, reported at ``budgets``
    (one budget when the planner schedules its work with the budget)."""

    scenario: str
    planner: str
    seed: int
    budgets: tuple[float, ...]
    budget_use: str

    @property
    def key(self) -> str:
        return f"{self.scenario}|{self.planner}|{self.seed}|{','.join(f'{b:g}' for b in self.budgets)}"


def plan_tasks(
    scenarios: Iterable[str], planners: Iterable[str], budgets: Iterable[float], seeds: Iterable[int]
) -> list[Task]:
    """The tasks of a campaign: per (scenario, planner, seed) one task, or one per budget when the planner's
    ``budget_use`` is "schedules". Raises ValueError naming an unknown planner."""

    budgets = tuple(sorted(float(b) for b in budgets))
    uses = {name: budget_use(make_planner(name)) for name in planners}
    tasks = []
    for sc in scenarios:
        for name, use in uses.items():
            for seed in seeds:
                if use == "schedules":
                    tasks.extend(Task(sc, name, int(seed), (b,), use) for b in budgets)
                else:
                    tasks.append(Task(sc, name, int(seed), budgets, use))
    return tasks


def estimate_wall_s(tasks: list[Task], workers: int = 1) -> float:
    """Expected wall time (s) of ``tasks`` on ``workers`` processes: the longest budget of each task plus
    a measured per-task overhead, shared out evenly (bounds excluded)."""
    return sum(max(t.budgets) + TASK_OVERHEAD_S for t in tasks) / max(1, workers)


# ------------------------------------------------------------------------------------------- one task
_SCENARIOS: dict[str, Any] = {}


def _scenario(name: str):
    """The scenario, loaded once per worker process with its map and distance caches warm."""
    sc = _SCENARIOS.get(name)
    if sc is None:
        sc = load_scenario(name).prepare()
        _SCENARIOS[name] = sc
    return sc


class _Recorder:
    """A planner that keeps each run's states (for route signatures, computed after the trial, untimed)."""

    def __init__(self, planner) -> None:
        self.planner = planner
        self.name = planner.name
        self.params = planner.params
        self.states: list[np.ndarray | None] = []

    def plan(self, scenario, rng, budget=None):
        result = self.planner.plan(scenario, rng, budget)
        self.states.append(result.states if result.success else None)
        return result


def _route(scenario, states) -> str | None:

    return None if states is None else str(route_signature(scenario, states))


def run_task(task: Task, bound: float, source: str | None = None) -> list[dict[str, Any]]:
    """Run one task and return its rows, one per budget: J (cost x s), J / ``bound``, success, runs and
    successes by then, wall time (s), the route of the reported plan and the load average at the start.
    ``source``: where the worker loads the scenario from (default: ``task.scenario``; a cluster's worker,
    in a folder of its own, needs the absolute path of a TOML file named relative to this process's)."""

    sc = _scenario(source or task.scenario)
    planner = make_planner(task.planner)
    warm_up = getattr(planner, "warm_up", None)
    if warm_up is not None:
        warm_up(sc)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    base = {
        "scenario": task.scenario,
        "planner": task.planner,
        "seed": task.seed,
        "budget_use": task.budget_use,
        "lower_bound": bound,
        "load_avg_1min": load,
        "task": task.key,
    }
    rows: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    try:
        if task.budget_use == "anytime":
            result = planner.plan(sc, run_generator(task.seed, 0), Budget(max(task.budgets)))
            wall = time.perf_counter() - t0
            curve = result.stats.get("anytime", [])
            controls = result.extras.get("anytime_controls")
            for b in task.budgets:
                # a run with budget b takes only plans stamped below b (planner.methods.anytime)
                upto = [i for i, (t, _) in enumerate(curve) if t < b]
                cost = float(curve[upto[-1]][1]) if upto else None
                states = None
                if upto and controls is not None:
                    states = sc.car.rollout(np.array(sc.start), np.asarray(controls[upto[-1]]))[0]
                elif upto and upto[-1] == len(curve) - 1 and result.success:
                    states = result.states
                rows.append(
                    {
                        **base,
                        "budget_s": b,
                        "cost": cost,
                        "success": cost is not None,
                        "runs": 1,
                        "successes": int(cost is not None),
                        "wall_time_s": wall,
                        "route": _route(sc, states),
                        "note": result.stats.get("error"),
                    }
                )
        else:
            rec = _Recorder(planner)
            res = run_until(rec, sc, task.seed, deadline_s=max(task.budgets))
            wall = time.perf_counter() - t0
            for b in task.budgets:
                done = [r for r in res.runs if r.end_s <= b]
                good = [r for r in done if r.success]
                best = min(good, key=lambda r: r.cost) if good else None
                rows.append(
                    {
                        **base,
                        "budget_s": b,
                        "cost": None if best is None else float(best.cost),
                        "success": best is not None,
                        "runs": len(done),
                        "successes": len(good),
                        "wall_time_s": wall,
                        "route": None if best is None else _route(sc, rec.states[best.index]),
                        "note": None,
                    }
                )
    except Exception as exc:  # a planner failing must not stop the campaign
        rows = [
            {
                **base,
                "budget_s": b,
                "cost": None,
                "success": False,
                "runs": 0,
                "successes": 0,
                "wall_time_s": time.perf_counter() - t0,
                "route": None,
                "note": f"{type(exc).__name__}: {exc}",
            }
            for b in task.budgets
        ]
    for row in rows:
        row["ratio"] = None if row["cost"] is None else row["cost"] / bound
    return rows


def _bound(name: str, source: str | None = None) -> dict[str, Any]:
    """The lower bound of scenario ``name`` (loaded from ``source``, default ``name``) and its wall time (s)."""
    sc = _scenario(source or name)
    t0 = time.perf_counter()
    est = lower_bound_estimate(sc, check=False)[0]
    return {
        "scenario": name,
        "lower_bound": float(est.chosen),
        "kind": "estimate",  # heading-free, extrapolated: not a strict bound (docs/design/lower-bound.md)
        "rule": est.rule,
        "resolutions_m": list(est.resolutions),
        "values": [float(v) for v in est.values],
        "correction": float(est.chosen - est.values[1]),
        "band": est.band,  # None: full-grid solves; else the band's slack, coarse value and share (1 km fields)
        "wall_time_s": time.perf_counter() - t0,
    }


def _init_worker() -> None:
    for var in PINNED:
        os.environ[var] = "1"


# ------------------------------------------------------------------------------------------- campaign
def _read_jsonl(path: Path) -> list[dict[str, Any]]:
    """The rows of a results file: its whole lines (a line torn by an interruption is not one), the last row
    of each (task, budget) where a task was run again after it had been cut short."""
    rows: dict[tuple[str, float], dict[str, Any]] = {}
    for line in read_lines(path):
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue
        key = (row["task"], float(row["budget_s"]))
        rows.pop(key, None)  # the newer row, in the place of the newer run
        rows[key] = row
    return list(rows.values())


def _write_json(path: Path, data: Any) -> None:
    """Replace ``path`` with ``data`` as JSON, whole or not at all."""
    with atomic_output(path) as out:
        out.tmp.write_text(json.dumps(data, indent=1))


def _run_job(job: tuple[Task, float, str]) -> list[dict[str, Any]]:
    """:func:`run_task` of a (task, lower bound, scenario source) job: what a cluster's worker is sent.
    The process's first job compiles (or loads) the compiled kernels first, outside the task's budget."""
    _warm_up()
    return run_task(*job)


_WARMED: list[bool] = []


def _warm_up() -> None:
    """Compile or load every compiled kernel a planner may use at its first use inside a deadline (the
    refinement's gradients, the CE extension, the tracker, the distance screen), once per process: with a
    cold numba cache (a fresh install) the first task would otherwise time compilation, not planning."""
    if _WARMED:
        return
    from planner.methods import ce
    from planner.methods.geodesic import warm_up as warm_up_tracker
    from planner.model import kernel
    from planner.model.screen import warm_up as warm_up_screen

    kernel.warm_up()
    ce.warm_up()
    warm_up_tracker()
    warm_up_screen()
    _WARMED.append(True)


def _bound_job(job: tuple[str, str]) -> dict[str, Any]:
    """:func:`_bound` of a (scenario, source) job: what a cluster's worker is sent."""
    return _bound(*job)


def _cluster_slots(client: Any) -> int:
    """The number of worker threads of the cluster (at least 1: tasks wait for a worker to join); a worker
    with more than one thread is said, because its tasks share one process and time each other."""
    threads = client.nthreads()
    shared = sorted(addr for addr, n in threads.items() if n > 1)
    if shared:
        progress.note(
            f"warning: {len(shared)} Dask worker(s) run more than one thread ({shared[0]}, ...): tasks in one "
            "process share it and their budgets; start the workers with --nthreads 1"
        )
    return max(1, sum(threads.values()))


def bench_anytime(
    out: str | Path,
    scenarios: list[str],
    planners: list[str],
    budgets: Iterable[float] = BUDGETS,
    seeds: Iterable[int] = range(SEEDS),
    workers: int = 1,
    resume: bool = False,
    scheduler: Any = None,
) -> dict[str, Any]:
    """Run the campaign into the folder ``out`` (see the module docstring) and write its report.

    Progress (:mod:`planner.util.progress`): the lower bounds and the tasks are counted in this process as
    each comes back from its worker or the cluster, with a note of the estimated time and of each result.

    The tasks and lower bounds run on ``workers`` local processes, or on the Dask cluster ``scheduler`` (an
    address ``tcp://HOST:PORT`` or a ``distributed.Client``, as ``bench paper --scheduler``), which must
    answer before anything is written (:func:`sim.execution.pool.scheduler_client`).

    Raises FileExistsError when ``out`` already holds results and ``resume`` is False, ValueError for an
    unknown planner, :class:`~planner.util.files.FolderBusyError` while another campaign writes ``out``,
    :class:`~sim.execution.pool.SchedulerError` when the cluster does not answer, and OSError for a failed
    write (a full disk; the rows written stay, ``resume`` continues).
    """
    out = Path(out)
    results = out / RESULTS
    seeds = [int(x) for x in seeds]
    budgets = sorted(float(b) for b in budgets)
    tasks = plan_tasks(scenarios, planners, budgets, seeds)
    with ExitStack() as held:
        # the cluster answers, and no other campaign writes the folder, before anything is read or written
        client = held.enter_context(scheduler_client(scheduler, "bench anytime")) if scheduler is not None else None
        held.enter_context(folder_lock(out, "campaign"))
        if results.exists() and not resume:
            raise FileExistsError(f"{out}: already holds {RESULTS} (use --resume to continue, or another --out)")
        slots = workers if client is None else _cluster_slots(client)
        config: dict[str, Any] = {
            "scenarios": list(scenarios),
            "planners": list(planners),
            "budgets_s": budgets,
            "seeds": seeds,
            "workers": slots,
        }
        if client is not None:
            config["scheduler"] = scheduler if isinstance(scheduler, str) else client.scheduler.address
        runs = json.loads((out / CONFIG).read_text()) if (out / CONFIG).is_file() else []
        _write_json(out / CONFIG, [*runs, {**config, "started": time.strftime("%Y-%m-%d %H:%M:%S")}])
        have = {(row["task"], float(row["budget_s"])) for row in _read_jsonl(results)}
        todo = [t for t in tasks if not all((t.key, b) in have for b in t.budgets)]  # a torn task runs again
        for var in PINNED:  # inherited by the worker processes (and theirs)
            os.environ.setdefault(var, "1")
        bounds_path = out / BOUNDS
        bounds = json.loads(bounds_path.read_text()) if bounds_path.is_file() else {}
        missing = [s for s in dict.fromkeys(scenarios) if s not in bounds]
        # a TOML file by its absolute path: a cluster's workers do not share this process's folder
        sources = {s: str(Path(s).resolve()) if Path(s).is_file() else s for s in scenarios}
        where = f"{slots} worker(s)"
        if client is not None:
            where = f"{slots} thread(s) of the Dask cluster {config['scheduler']}"
        progress.note(
            f"{len(tasks)} tasks, {len(tasks) - len(todo)} already done; estimated "
            f"{estimate_wall_s(todo, slots) / 60:.1f} min on {where}"
            + (f" after {len(missing)} lower bounds" if missing else "")
        )
        t0 = time.perf_counter()
        errors: list[str] = []

        def got_bound(info: dict[str, Any], bar: Any) -> None:
            bounds[info["scenario"]] = info
            _write_json(bounds_path, bounds)
            bar.update()
            progress.note(
                f"lower bound {info['scenario']}: {info['lower_bound']:.4f} ({info['rule']}, "
                f"{info['wall_time_s']:.1f} s)"
            )

        def job(task: Task) -> tuple[Task, float, str]:
            return task, bounds[task.scenario]["lower_bound"], sources[task.scenario]

        def got_rows(task: Task, rows: list[dict[str, Any]]) -> None:
            append_lines(results, [json.dumps(row) for row in rows])  # the task's rows whole, or none
            best = [r["ratio"] for r in rows if r["ratio"] is not None]
            progress.note(
                f"{task.key}: "
                + (f"J/LB {min(best):.4f} at {task.budgets[-1]:g} s" if best else "no plan")
                + f" ({rows[0]['wall_time_s']:.1f} s)"
            )

        def lost(task: Task, exc: BaseException) -> None:  # its worker died: the task is lost, the campaign goes on
            errors.append(f"{task.key}: {type(exc).__name__}: {exc}")
            progress.note(f"{task.key}: error: {type(exc).__name__}: {exc}")

        bound_jobs = [(s, sources[s]) for s in missing]
        if client is None:
            pool = held.enter_context(process_pool(workers, initializer=_init_worker))
            with progress.task("lower bounds", len(missing), "scenarios") as bar:
                for info in pool.map(_bound_job, bound_jobs):
                    got_bound(info, bar)
            with progress.task("bench anytime", len(todo), "tasks") as bar:
                for task, fut in as_finished(lambda t: pool.submit(_run_job, job(t)), todo, workers):
                    bar.update()
                    try:
                        rows = fut.result()
                    except Exception as exc:
                        lost(task, exc)
                        continue
                    got_rows(task, rows)
        else:
            with progress.task("lower bounds", len(missing), "scenarios") as bar:
                for _, info in dask_as_finished(_bound_job, bound_jobs, client, "bench anytime"):
                    got_bound(info, bar)
            with progress.task("bench anytime", len(todo), "tasks") as bar:

                def lost_on_cluster(i: int, exc: BaseException) -> None:
                    bar.update()
                    lost(todo[i], exc)

                jobs = [job(t) for t in todo]
                for i, rows in dask_as_finished(_run_job, jobs, client, "bench anytime", lost=lost_on_cluster):
                    bar.update()
                    got_rows(todo[i], rows)
        report = make_report(out)
    return {
        "tasks": len(tasks),
        "ran": len(todo) - len(errors),
        "skipped": len(tasks) - len(todo),
        "errors": errors,
        "wall_s": time.perf_counter() - t0,
        **report,
    }


# ------------------------------------------------------------------------------------------- report
def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Aggregate rows per (planner, scenario, budget): seeds, successes, median / mean / worst J / lower
    bound over the successful seeds, best-route hits and distinct routes; plus, per planner and budget, the
    worst median over the scenarios where every seed succeeded."""
    best_route: dict[str, tuple[float, str]] = {}
    for r in rows:
        if r["cost"] is not None and r["route"] is not None:
            cur = best_route.get(r["scenario"])
            if cur is None or r["cost"] < cur[0]:
                best_route[r["scenario"]] = (r["cost"], r["route"])
    cells: dict[tuple[str, str, float], list[dict[str, Any]]] = {}
    for r in rows:
        cells.setdefault((r["planner"], r["scenario"], float(r["budget_s"])), []).append(r)
    out = []
    for (planner, scenario, budget), rs in sorted(cells.items()):
        ratios = sorted(r["ratio"] for r in rs if r["ratio"] is not None)
        routes = [r["route"] for r in rs if r["route"] is not None]
        best = best_route.get(scenario, (None, None))[1]
        out.append(
            {
                "planner": planner,
                "scenario": scenario,
                "budget_s": budget,
                "seeds": len(rs),
                "successes": len(ratios),
                "median_ratio": float(np.median(ratios)) if ratios else None,
                "mean_ratio": float(np.mean(ratios)) if ratios else None,
                "worst_ratio": ratios[-1] if ratios else None,
                "best_ratio": ratios[0] if ratios else None,
                "best_route": best,
                "best_route_hits": sum(rt == best for rt in routes) if best else None,
                "distinct_routes": len(set(routes)),
                "load_avg_1min": [
                    min(r["load_avg_1min"] for r in rs if r["load_avg_1min"] is not None),
                    max(r["load_avg_1min"] for r in rs if r["load_avg_1min"] is not None),
                ]
                if any(r["load_avg_1min"] is not None for r in rs)
                else None,
            }
        )
    overall: dict[str, dict[str, Any]] = {}
    for c in out:
        d = overall.setdefault(c["planner"], {}).setdefault(
            f"{c['budget_s']:g}", {"scenarios": 0, "all_seeds": 0, "worst_median": None}
        )
        d["scenarios"] += 1
        if c["successes"] == c["seeds"] and c["median_ratio"] is not None:
            d["all_seeds"] += 1
            d["worst_median"] = max(d["worst_median"] or 0.0, c["median_ratio"])
    return {"cells": out, "planners": overall}


def _fmt(x: float | None) -> str:
    if x is None:
        return "-"
    return f"{x:.4f}" if x < 1.1 else f"{x:.3f}"


def _table(
    summary: dict[str, Any], bounds: dict[str, Any], rows: list[dict[str, Any]], config: list[dict[str, Any]]
) -> str:
    cells = summary["cells"]
    planners = list(dict.fromkeys(c["planner"] for c in cells))
    scenarios = list(dict.fromkeys(c["scenario"] for c in cells))
    budgets = sorted({c["budget_s"] for c in cells})
    get = {(c["planner"], c["scenario"], c["budget_s"]): c for c in cells}
    loads = [r["load_avg_1min"] for r in rows if r.get("load_avg_1min") is not None]
    lines = [
        "# Anytime benchmark: J / fast-marching lower bound",
        "",
        "Median J / lower bound over the seeds that found a plan, with successes / seeds; **bold**: the best "
        "median of the row. Produced by `costaware bench anytime` (sim/app/bench/anytime.py), which also "
        "writes `summary.json` (mean, worst, routes) and the plots.",
        "",
    ]
    for cfg in config:
        lines += [
            f"Campaign started {cfg.get('started', '?')}: {len(cfg['scenarios'])} scenarios x "
            f"{len(cfg['seeds'])} seeds x budgets {', '.join(f'{b:g}' for b in cfg['budgets_s'])} s, "
            f"{len(cfg['planners'])} planners, {cfg['workers']} worker(s)"
            + (f" of the Dask cluster {cfg['scheduler']}." if cfg.get("scheduler") else "."),
            "",
        ]
    if loads:
        lines += [f"Load average (1 min) at the start of the tasks: {min(loads):.2f}-{max(loads):.2f}.", ""]
    lines += ["| planner | " + " | ".join(f"{b:g} s" for b in budgets) + " |", "|---|" + "---|" * len(budgets)]
    broken = {p: broken_reason(p) for p in planners}
    for p in planners:
        d = summary["planners"][p]
        if broken[p]:  # listed, not ranked
            lines.append(f"| {p} | " + " | ".join("broken" for _ in budgets) + " |")
            continue
        lines.append(
            f"| {p} | "
            + " | ".join(
                f"{_fmt(d[f'{b:g}']['worst_median'])} ({d[f'{b:g}']['all_seeds']}/{d[f'{b:g}']['scenarios']})"
                for b in budgets
            )
            + " |"
        )
    lines += [
        "",
        "Above: per planner, the worst median over the scenarios where every seed succeeded (in "
        "parentheses: on how many of the scenarios every seed succeeded).",
        "",
    ]
    lines += [f"Broken, not ranked: {p}: {why}." for p, why in broken.items() if why]
    if any(broken.values()):
        lines.append("")
    for b in budgets:
        lines += [
            f"## Budget {b:g} s",
            "",
            "| scenario | lower bound | " + " | ".join(f"{p} (broken)" if broken[p] else p for p in planners) + " |",
            "|---|---|" + "---|" * len(planners),
        ]
        for s in scenarios:
            meds = [None if broken[p] else get.get((p, s, b), {}).get("median_ratio") for p in planners]
            top = min((m for m in meds if m is not None), default=None)
            cols = []
            for p, m in zip(planners, meds, strict=True):
                c = get.get((p, s, b))
                if c is None:
                    cols.append("")
                    continue
                txt = _fmt(c.get("median_ratio"))
                if m is not None and m == top:
                    txt = f"**{txt}**"
                cols.append(f"{txt} ({c['successes']}/{c['seeds']})")
            lb = bounds.get(s, {}).get("lower_bound")
            lines.append(f"| {s} | {lb:.3f} | " if lb is not None else f"| {s} | - | ")
            lines[-1] += " | ".join(cols) + " |"
        lines.append("")
    lines += _peers_against_default(get, planners, scenarios, budgets, broken)
    routes = [c for c in cells if c["best_route"] not in (None, "()")]
    if routes:
        lines += [
            "## Routes (scenarios with obstacles)",
            "",
            "Plans that follow the best route known for their scenario (that of the campaign's cheapest "
            "plan), of the plans found, summed over the scenarios with obstacles; `summary.json` has the "
            "counts per scenario and the number of distinct routes.",
            "",
            "| planner | " + " | ".join(f"{b:g} s" for b in budgets) + " |",
            "|---|" + "---|" * len(budgets),
        ]
        for p in planners:
            cols = []
            for b in budgets:
                cs = [c for c in routes if c["planner"] == p and c["budget_s"] == b]
                hits = sum(c["best_route_hits"] or 0 for c in cs)
                found = sum(c["successes"] for c in cs)
                cols.append(f"{hits}/{found}")
            lines.append(f"| {p} | " + " | ".join(cols) + " |")
        lines.append("")
    return "\n".join(lines)


def _peers_against_default(
    get: dict[tuple[str, str, float], dict[str, Any]],
    planners: list[str],
    scenarios: list[str],
    budgets: list[float],
    broken: dict[str, str | None],
) -> list[str]:
    """The table's section comparing the best OMPL peer, refined and plain, with the default planner: per
    scenario and budget, the peer's median J over the default planner's (below 1: the peer wins)."""
    if DEFAULT_PLANNER not in planners:
        return []
    kinds = {
        "refined": [p for p in planners if p.startswith("ompl-") and p.endswith("-refined") and not broken[p]],
        "plain": [p for p in planners if p.startswith("ompl-") and not p.endswith("-refined") and not broken[p]],
    }
    kinds = {k: v for k, v in kinds.items() if v}
    if not kinds:
        return []
    lines = [
        f"## The best OMPL peer against {DEFAULT_PLANNER}",
        "",
        f"Per scenario and budget: the lowest median J of the peers of each kind over {DEFAULT_PLANNER}'s "
        "median J (below 1: the peer's plan is cheaper), with the peer's name; `-`: no plan from one side.",
        "",
        "| scenario | " + " | ".join(f"{k} {b:g} s" for k in kinds for b in budgets) + " |",
        "|---|" + "---|" * (len(kinds) * len(budgets)),
    ]
    wins = {k: 0 for k in kinds}
    cells = {k: 0 for k in kinds}
    for sc in scenarios:
        cols = []
        for kind, peers in kinds.items():
            for b in budgets:
                ours = get.get((DEFAULT_PLANNER, sc, b), {}).get("median_ratio")
                theirs = [
                    (get[(p, sc, b)]["median_ratio"], p)
                    for p in peers
                    if get.get((p, sc, b), {}).get("median_ratio") is not None
                ]
                if ours is None or not theirs:
                    cols.append("-")
                    continue
                best, peer = min(theirs)
                cells[kind] += 1
                wins[kind] += best < ours
                cols.append(f"{best / ours:.4f} ({peer.removeprefix('ompl-').removesuffix('-refined')})")
        lines.append(f"| {sc} | " + " | ".join(cols) + " |")
    lines += [
        "",
        "Cells where a peer's median plan is cheaper than the default planner's: "
        + ", ".join(f"{k} {wins[k]} of {cells[k]}" for k in kinds)
        + ".",
        "",
    ]
    return lines


def _plots(summary: dict[str, Any], folder: Path, bounds: dict[str, Any] | None = None) -> list[str]:
    """One PNG per scenario and an overview: median (J / lower bound - 1) with its min-max band over the
    seeds against the budget, both axes log, one line per planner, so that near-optimal planners are told
    apart. Values at or below PLOT_FLOOR are drawn at it; the grey band is the bound's own resolution
    (its Richardson correction relative to it, from ``bounds``): gaps inside it are not resolved. Needs
    matplotlib (the bench extra)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cells = summary["cells"]
    planners = list(dict.fromkeys(c["planner"] for c in cells))
    scenarios = list(dict.fromkeys(c["scenario"] for c in cells))
    cmap = plt.get_cmap("tab10" if len(planners) <= 10 else "tab20")
    colours = {p: cmap(i % cmap.N) for i, p in enumerate(planners)}
    budgets = sorted({c["budget_s"] for c in cells})
    folder.mkdir(parents=True, exist_ok=True)
    made = []

    def draw(ax, scenario: str) -> None:
        for p in planners:
            cs = sorted(
                (c for c in cells if c["planner"] == p and c["scenario"] == scenario), key=lambda c: c["budget_s"]
            )
            xs = [c["budget_s"] for c in cs if c["median_ratio"] is not None]
            if not xs:
                continue

            def gap(key: str, cs: list[dict[str, Any]] = cs) -> list[float]:
                return [max(c[key] - 1.0, PLOT_FLOOR) for c in cs if c["median_ratio"] is not None]

            style = "--" if p.startswith("ompl-") else "-"  # OMPL peers dashed
            ax.plot(xs, gap("median_ratio"), style, marker="o", ms=3, lw=1.2, color=colours[p], label=p)
            ax.fill_between(xs, gap("best_ratio"), gap("worst_ratio"), color=colours[p], alpha=0.12, lw=0)
        resolution = _bound_resolution((bounds or {}).get(scenario, {}))
        if resolution:
            ax.axhspan(PLOT_FLOOR, max(resolution, PLOT_FLOOR), color="0.5", alpha=0.15, lw=0)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_ylim(bottom=PLOT_FLOOR / 1.5)
        ax.set_xlim(budgets[0] / 1.3, budgets[-1] * 1.3)
        ax.set_xticks(budgets, [f"{b:g}" for b in budgets])
        ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
        ax.set_title(scenario, fontsize=9)
        ax.tick_params(labelsize=7)
        ax.grid(True, which="both", lw=0.3, alpha=0.5)

    for s in scenarios:
        fig, ax = plt.subplots(figsize=(6.8, 3.4), dpi=90)
        draw(ax, s)
        ax.set_xlabel("budget (s)", fontsize=8)
        ax.set_ylabel("J / lower bound - 1", fontsize=8)
        ax.set_title(f"{s}: median, min-max over seeds; grey: the bound's resolution", fontsize=9)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.02, 1.0), frameon=False)  # beside the curves
        fig.tight_layout()
        path = folder / f"{s}.png"
        _save_png(fig, path)
        plt.close(fig)
        made.append(str(path))
    n = len(scenarios)
    cols = min(4, n)
    rows_ = math.ceil(n / cols)
    fig, axes = plt.subplots(rows_, cols, figsize=(3.2 * cols, 2.4 * rows_ + 1.0), dpi=80, squeeze=False)
    for ax, s in zip(axes.ravel(), scenarios, strict=False):
        draw(ax, s)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    handles, labels = {}, []
    for ax in axes.ravel():
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(lab, h)
    labels = list(handles)
    if labels:
        fig.legend(
            [handles[lab] for lab in labels],
            labels,
            loc="lower center",
            ncol=min(5, len(labels)),
            fontsize=7,
            frameon=False,
        )
    fig.suptitle(
        "J / lower bound - 1 against the budget (s), both log: median over seeds, band min-max; grey: the "
        f"bound's resolution; at or below {PLOT_FLOOR:g}: drawn at it",
        fontsize=9,
    )
    fig.tight_layout(rect=(0, 0.13 if rows_ == 1 else 0.07, 1, 1))
    path = folder / "overview.png"
    _save_png(fig, path)
    plt.close(fig)
    made.append(str(path))
    return made


def _bound_resolution(bound: dict[str, Any]) -> float | None:
    """The lower bound's resolution relative to it: |its Richardson correction| / the bound (None: unknown)."""
    lb, corr = bound.get("lower_bound"), bound.get("correction")
    if lb is None or corr is None or not lb > 0:
        return None
    return abs(float(corr)) / float(lb)


def _save_png(fig, path: Path) -> None:
    with atomic_output(path) as out:
        fig.savefig(out.tmp, format="png")


def make_report(out: str | Path) -> dict[str, Any]:
    """``summary.json``, ``table.md`` and ``plots/`` from the folder's results (plots need matplotlib)."""
    out = Path(out)
    rows = _read_jsonl(out / RESULTS)
    if not rows:
        return {"rows": 0}
    bounds = json.loads((out / BOUNDS).read_text()) if (out / BOUNDS).is_file() else {}
    summary = summarize(rows)
    _write_json(out / "summary.json", {"bounds": bounds, **summary})
    config = json.loads((out / CONFIG).read_text()) if (out / CONFIG).is_file() else []
    with atomic_output(out / "table.md") as table:
        table.tmp.write_text(_table(summary, bounds, rows, config))
    try:
        plots = _plots(summary, out / "plots", bounds)
    except ImportError:
        plots = []
    return {"rows": len(rows), "table": str(out / "table.md"), "plots": plots}
