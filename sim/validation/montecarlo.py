"""Monte Carlo validation of one plan: one closed-loop MuJoCo run per trial, each under its own drawn
conditions (:mod:`sim.validation.conditions`), on a local process pool (``sim/app/bench/common.py``'s
mechanism: spawned workers, a bounded number of tasks in flight) or a Dask cluster, as ``bench paper`` runs.

A trial is a pure function of its task (scenario TOML, controls, conditions, noise seed), so a pool, a
cluster or this process give the same rows bit for bit on one machine; rows are returned in trial order.

Per trial: ``success`` = reached the goal, no collision, no stall, no divergence (the physics blew up);
``collided``, ``stalled``, ``diverged``, ``max_error_m`` and ``rms_error_m`` (tracking), ``min_clearance_m``
(to obstacle geoms), ``J_sim``, ``J_plan``, ``J_ratio`` = J_sim / J_plan, ``energy_j`` (NaN until the executor
reports it).
"""

from __future__ import annotations

import math
import time
import tomllib
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from planner.model.scenario import Scenario, parse_scenario
from planner.util.cpus import usable_cpus
from sim.execution.pool import as_finished, dask_as_finished, process_pool, scheduler_client
from sim.execution.simulate import simulate
from sim.validation.conditions import VarySpec, build_conditions, trial_conditions, trial_noise_seed

__all__ = [
    "MEASURES",
    "ValidationResult",
    "make_tasks",
    "run_tasks",
    "trial_runner",
    "run_trial",
]

MEASURES = ("max_error_m", "rms_error_m", "min_clearance_m", "J_ratio", "energy_j", "J_sim")
PATH_POINTS = 400  # at most this many (x, y) per trial path kept for figures and the ensemble recording


@dataclass
class ValidationResult:
    """A validation: ``trials`` (one dict per trial, in trial order: ``trial``, ``seed``, ``params`` and the
    measures), ``summary`` (quantiles q05 / q50 / q95 / max of every measure), ``intervals`` (success,
    collision, stall: k, n, p and the Clopper-Pearson 95 % interval lo, hi), the ``sensing`` mode the
    trials ran with, and what else was asked:
    ``falsification``, ``margin``, ``paths`` written."""

    scenario: str
    planner: str
    seed: int
    vary: list[str]
    trials: list[dict[str, Any]]
    summary: dict[str, dict[str, float]]
    intervals: dict[str, dict[str, Any]]
    sensing: str = "ekf"
    wall_s: float = 0.0
    falsification: dict[str, Any] | None = None
    margin: dict[str, Any] | None = None
    paths: dict[str, str] = field(default_factory=dict)
    trajectories: list[np.ndarray] = field(default_factory=list, repr=False)

    @property
    def success_rate(self) -> float:
        return self.intervals["success"]["p"]

    @property
    def p_collision(self) -> float:
        return self.intervals["collision"]["p"]

    def table(self) -> list[dict[str, Any]]:
        """The trials table, one flat dict per trial (the varied values as columns)."""
        return [{k: v for k, v in r.items() if k != "params"} | dict(r["params"]) for r in self.trials]


def make_tasks(
    scenario: Scenario,
    controls: np.ndarray,
    plan_cost: float | None,
    specs: tuple[VarySpec, ...],
    seed: int,
    trials: Sequence[int],
    fixed: dict[str, float] | None = None,
    values: Sequence[dict[str, float]] | None = None,
    sensing: str = "ekf",
) -> list[dict[str, Any]]:
    """The picklable tasks of ``trials``: each one's conditions drawn for (seed, trial) (or given in
    ``values``), ``fixed`` values overriding the draws, driven with the ``sensing`` mode ("ekf", "ideal")."""
    toml = scenario.to_toml()
    u = np.asarray(controls, dtype=float).tolist()
    tasks = []
    for j, i in enumerate(trials):
        params = dict(values[j]) if values is not None else trial_conditions(specs, seed, i)
        params |= fixed or {}
        tasks.append(
            {
                "scenario_toml": toml,
                "source": scenario.source,
                "controls": u,
                "plan_cost": plan_cost,
                "trial": int(i),
                "seed": trial_noise_seed(seed, i),
                "params": params,
                "sensing": sensing,
            }
        )
    return tasks


_SCENARIOS: dict[str, Scenario] = {}


def _scenario(task: dict[str, Any]) -> Scenario:
    key = task["scenario_toml"]
    if key not in _SCENARIOS:
        _SCENARIOS.clear()
        _SCENARIOS[key] = parse_scenario(tomllib.loads(key), task["source"])
    return _SCENARIOS[key]


def simulate_task(task: dict[str, Any], scenario: Scenario | None = None):
    """The SimResult of one task (the full run, for the worst trial's recording)."""
    sc = scenario if scenario is not None else _scenario(task)
    perturbation, sensing = build_conditions(task["params"], task["seed"], task["sensing"])
    return simulate(sc, np.asarray(task["controls"], dtype=float), perturbation=perturbation, sensing=sensing)


def run_trial(task: dict[str, Any], scenario: Scenario | None = None) -> dict[str, Any]:
    """One trial's row: its parameters, seed and measures, and its path (x, y) at most PATH_POINTS long."""
    t0 = time.perf_counter()
    sim = simulate_task(task, scenario)
    stalled = bool(getattr(sim, "stalled", False))
    diverged = bool(getattr(sim, "diverged", False))
    j_plan = task["plan_cost"]
    step = max(1, math.ceil(len(sim.pose) / PATH_POINTS))
    path = np.vstack([sim.pose[::step, :2], sim.pose[-1:, :2]])
    clearance = float(sim.min_clearance_m)
    return {
        "trial": task["trial"],
        "seed": task["seed"],
        "params": dict(task["params"]),
        "success": bool(sim.reached_goal and not sim.collided and not stalled and not diverged),
        "reached_goal": bool(sim.reached_goal),
        "collided": bool(sim.collided),
        "stalled": stalled,
        "diverged": diverged,
        "max_error_m": float(sim.max_position_error_m),
        "rms_error_m": float(sim.rms_position_error_m),
        "min_clearance_m": clearance if math.isfinite(clearance) else math.nan,
        "J_sim": float(sim.cost),
        "J_plan": float(j_plan) if j_plan is not None else math.nan,
        "J_ratio": float(sim.cost / j_plan) if j_plan else math.nan,
        "energy_j": float(getattr(sim, "energy_j", math.nan)),
        "sim_time_s": float(sim.sim_time_s),
        "wall_s": time.perf_counter() - t0,
        "path": path,
    }


@contextmanager
def trial_runner(
    workers: int | None = None, scheduler: Any = None, scenario: Scenario | None = None
) -> Iterator[Callable[..., list[dict[str, Any]]]]:
    """``run(tasks, on_row=None)`` -> rows in task order, on one pool (or Dask client) for the whole block:
    this process (``workers`` = 1), ``workers`` spawned processes (default: the CPUs this process may run
    on) or the Dask cluster ``scheduler`` (an address or a ``distributed.Client``). ``on_row`` sees each row
    as it ends."""

    def collect(pairs: Iterator[tuple[int, dict[str, Any]]], n: int, on_row) -> list[dict[str, Any]]:
        rows: dict[int, dict[str, Any]] = {}
        for j, row in pairs:
            rows[j] = row
            if on_row is not None:
                on_row(row)
        return [rows[j] for j in range(n)]

    if scheduler is not None:
        with scheduler_client(scheduler, "validate") as client:
            yield lambda tasks, on_row=None: collect(
                dask_as_finished(run_trial, tasks, client, "validate"), len(tasks), on_row
            )
        return
    workers = workers or usable_cpus()
    if workers <= 1:
        yield lambda tasks, on_row=None: collect(
            ((j, run_trial(t, scenario)) for j, t in enumerate(tasks)), len(tasks), on_row
        )
        return
    with process_pool(workers) as pool:

        def run(tasks, on_row=None):
            jobs = list(enumerate(tasks))
            futures = as_finished(lambda jt: pool.submit(run_trial, jt[1]), jobs, workers)
            return collect(((jt[0], fut.result()) for jt, fut in futures), len(tasks), on_row)

        yield run


def run_tasks(
    tasks: list[dict[str, Any]],
    *,
    workers: int | None = None,
    scheduler: Any = None,
    scenario: Scenario | None = None,
    on_row: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """Run ``tasks`` once (see :func:`trial_runner`); rows in task order."""
    with trial_runner(workers, scheduler, scenario) as run:
        return run(tasks, on_row)
