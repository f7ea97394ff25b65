"""`costaware bench paper`: the paper's sweep (Suh & Oh Sec. IV-D) over scenarios x planners x deadlines x
trials, appended trial by trial to an SQLite results file that ``--resume`` continues.

One trial = one (scenario, planner, trial index) run of the deadline protocol (:func:`planner.protocol.
run_until`) with its own recorded seed. **One run per trial serves every deadline**: run k of a trial is
drawn from ``run_generator(trial_seed, k)`` whatever the budget, and a planner consults its budget only to
stop, so a run that finished by t under the longest deadline D is bit for bit the run a separate t-second
trial would have made; a run still going at t would have been stopped there (an unfinished run, never a
success). The best for deadline t is therefore the best successful run with ``end_s <= t``, and the
counts for t are the runs that started before t (unfinished if they ended after t). This equals running
every deadline separately up to timing noise (start times shift by the jitter of earlier runs), at the
cost of the longest deadline instead of their sum. With ``runs=N`` (no deadline) the trial is
deterministic: the same seeds give the same results on any machine, pool or Dask cluster.

The best plan of each trial (lowest J / T, the objective of the paper's tables) is executed in MuJoCo
closed loop; J_sim and the tracking errors are stored beside J_plan. The reference (lower bound by fast
marching and the lattice A* plan) is computed once per scenario, as a task of its own.

Results file ``<out>/results.sqlite`` (stdlib sqlite3, one commit per finished task). It uses SQLite's
rollback journal (``journal_mode=DELETE``, ``synchronous=FULL``), not WAL: after every commit the main file
is complete on its own, so ``results.sqlite`` alone is the result (copy it, mail it, open it read-only).
Only while a commit is being written does ``results.sqlite-journal`` exist; if the machine or the process
dies at that moment, keep the journal beside the file: SQLite rolls the unfinished commit back on the next
open. A file in WAL mode is converted, its ``-wal`` data included, when it is resumed.

- ``meta(key, value)``: ``config`` (JSON of :class:`SweepConfig`), ``versions``, ``machine``, ``created``.
- ``scenarios``: one row per scenario with its reference: lower bound (chosen value, rule), lattice J,
  J / T, length, duration, success, wall times, reference controls (JSON), J_sim, the scenario TOML.
- ``trials``: one row per (scenario, planner, trial): seed, horizon (s) or runs limit, totals, best run
  index and its J, J / T, length, duration, controls (JSON), MuJoCo columns (J_sim, reached goal,
  collided, tracking errors), an example failed run (index and controls) for Fig. 4, wall time, host.
- ``runs``: every run of every trial: k, start_s, end_s, success, J, J / T, unfinished.
- ``results``: one row per (scenario, planner, trial, budget): the derived best at each deadline
  (``deadline_s``; NULL with ``runs=N``): runs started, successes, unfinished, best J, J / T, length.

Query it with ``sqlite3`` or ``pandas.read_sql("select * from results", sqlite3.connect(path))``.
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import platform
import socket
import sqlite3
import time
import zlib
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from planner.bounds import reference_estimates, reference_report
from planner.methods.budget import Budget
from planner.model.scenario import load_scenario, scenario_sets
from planner.planners import make_planner, planner_problem
from planner.planners.sizes import planner_estimates
from planner.protocol import run_generator, run_until
from planner.util.cpus import usable_cpus
from planner.util.files import FolderBusyError, folder_lock
from planner.util.progress import task
from sim.app.bench.common import as_finished, process_pool
from sim.execution.pool import dask_as_finished, scheduler_client
from sim.execution.simulate import simulate

__all__ = [
    "ResultsFileError",
    "SweepConfig",
    "bench_paper",
    "check_results",
    "derive_results",
    "open_results",
    "run_task",
    "store_task",
    "sweep_tasks",
    "trial_seed",
    "write_meta",
    "RESULTS_NAME",
]

RESULTS_NAME = "results.sqlite"
PAPER_PLANNERS = ("b-rrt", "ca-rrt", "cepp", "ce-rrt")
# five deadlines (s), as the paper's 200..600 s, long enough for the best-cost curves to flatten
PAPER_DEADLINES = (1.0, 2.0, 5.0, 10.0, 20.0)


@dataclass(frozen=True)
class SweepConfig:
    """What a sweep runs. ``deadlines`` (s) or ``runs`` (runs per trial, deterministic), not both."""

    scenarios: tuple[str, ...]
    planners: tuple[str, ...] = PAPER_PLANNERS
    deadlines: tuple[float, ...] | None = PAPER_DEADLINES
    runs: int | None = None
    trials: int = 10
    base_seed: int = 0
    key: str = "mean_cost"
    simulate: bool = True
    reference: bool = True
    planner_params: dict[str, dict[str, Any]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if (self.deadlines is None) == (self.runs is None):
            raise ValueError("sweep: give deadlines or runs (exactly one)")
        if self.deadlines is not None and (not self.deadlines or not all(0 < d < math.inf for d in self.deadlines)):
            raise ValueError(f"sweep: deadlines must be positive, finite seconds, got {self.deadlines}")
        if self.runs is not None and self.runs < 1:
            raise ValueError(f"sweep: runs must be >= 1, got {self.runs}")
        if self.trials < 1:
            raise ValueError(f"sweep: trials must be >= 1, got {self.trials}")

    @property
    def horizon_s(self) -> float | None:
        return max(self.deadlines) if self.deadlines else None

    def identity(self) -> dict[str, Any]:
        """The fields a resumed sweep must share with the stored one (they define what a trial is)."""
        return {
            "deadlines": list(self.deadlines) if self.deadlines else None,
            "runs": self.runs,
            "base_seed": self.base_seed,
            "key": self.key,
            "simulate": self.simulate,
            "planner_params": self.planner_params,
        }


def trial_seed(base_seed: int, scenario: str, planner: str, trial: int) -> int:
    """The recorded seed of one trial: independent streams per (scenario, planner, trial)."""
    ss = np.random.SeedSequence(
        [int(base_seed), zlib.crc32(scenario.encode()), zlib.crc32(planner.encode()), int(trial)]
    )
    return int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1))


# ------------------------------------------------------------------------------------------ results file
SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT);
CREATE TABLE IF NOT EXISTS scenarios (
    scenario TEXT PRIMARY KEY, has_obstacles INTEGER, lower_bound REAL, lower_bound_rule TEXT,
    ref_planner TEXT, ref_success INTEGER, ref_cost REAL, ref_mean_cost REAL, ref_length REAL,
    ref_duration REAL, ref_gap_percent REAL, ref_wall_s REAL, bound_wall_s REAL, ref_controls TEXT,
    ref_J_sim REAL, ref_sim_reached_goal INTEGER, ref_sim_rms_error_m REAL, toml TEXT, report TEXT,
    finished_at TEXT);
CREATE TABLE IF NOT EXISTS trials (
    scenario TEXT, planner TEXT, trial INTEGER, seed INTEGER, horizon_s REAL, runs_limit INTEGER,
    has_obstacles INTEGER, n_runs INTEGER, n_success INTEGER, n_unfinished INTEGER, best_index INTEGER,
    best_cost REAL, best_mean_cost REAL, best_length REAL, best_duration REAL, best_controls TEXT,
    J_plan REAL, J_sim REAL, sim_reached_goal INTEGER, sim_collided INTEGER, sim_max_error_m REAL,
    sim_rms_error_m REAL, sim_max_cross_track_m REAL, sim_max_heading_error_rad REAL, sim_wall_s REAL,
    failure_index INTEGER, failure_controls TEXT, error TEXT, wall_s REAL, host TEXT, finished_at TEXT,
    PRIMARY KEY (scenario, planner, trial));
CREATE TABLE IF NOT EXISTS runs (
    scenario TEXT, planner TEXT, trial INTEGER, k INTEGER, start_s REAL, end_s REAL, success INTEGER,
    cost REAL, mean_cost REAL, unfinished INTEGER, PRIMARY KEY (scenario, planner, trial, k));
CREATE TABLE IF NOT EXISTS results (
    scenario TEXT, planner TEXT, trial INTEGER, budget TEXT, deadline_s REAL, has_obstacles INTEGER,
    n_runs INTEGER, n_success INTEGER, n_unfinished INTEGER, best_index INTEGER, best_cost REAL,
    best_mean_cost REAL, best_length REAL, PRIMARY KEY (scenario, planner, trial, budget));
"""


class ResultsFileError(ValueError):
    """A results file that cannot be used (corrupt, not SQLite, no sweep in it); the message is one line."""


_TABLES = ("meta", "scenarios", "trials", "runs", "results")


# SQLite's primary result codes of a file system that fails the write: full, I/O error, read-only, ...
_DISK_ERRORS = {
    3: errno.EACCES,
    5: errno.EBUSY,
    6: errno.EBUSY,
    8: errno.EROFS,
    10: errno.EIO,
    13: errno.ENOSPC,
    14: errno.EIO,
}


def _disk_error(exc: sqlite3.Error, path: Path) -> OSError | None:
    """The OSError (one line, naming ``path``) of a results-file write that the file system failed, else None
    (a damaged or foreign file). Every committed task stays in the file: the sweep resumes."""
    code = _DISK_ERRORS.get(getattr(exc, "sqlite_errorcode", 0) & 0xFF)
    if code is None:
        return None
    return OSError(
        code, f"cannot write the results ({exc}); the finished tasks are kept: --resume continues", str(path)
    )


@contextmanager
def _writing(path: Path) -> Iterator[None]:
    """Turn a failed write of the results file (a full disk, an I/O error) into :func:`_disk_error`'s OSError."""
    try:
        yield
    except sqlite3.Error as exc:
        err = _disk_error(exc, path)
        if err is None:
            raise
        raise err from None


def open_results(path: str | Path) -> sqlite3.Connection:
    """Open (creating if needed) a results file with the sweep schema, in rollback-journal mode (the main file
    is whole after every commit; see the module docstring). Raises :class:`ResultsFileError`."""
    try:
        conn = sqlite3.connect(str(path), timeout=30.0)
        mode = conn.execute("PRAGMA journal_mode=DELETE").fetchone()[0]
        if mode.lower() != "delete":
            raise sqlite3.OperationalError(f"journal mode stays {mode!r} (another process has it open?)")
        conn.execute("PRAGMA synchronous=FULL")
        conn.executescript(SCHEMA)
    except sqlite3.DatabaseError as exc:
        if _disk_error(exc, Path(path)) is not None:
            raise  # the disk, not the file
        raise ResultsFileError(f"{path}: not a usable results file: {exc}") from None
    return conn


def check_results(path: str | Path) -> None:
    """Raise :class:`ResultsFileError` (one line) unless ``path`` is an intact results file holding a sweep."""
    path = Path(path)
    try:
        conn = sqlite3.connect(str(path), timeout=30.0)
        try:
            problems = [r[0] for r in conn.execute("PRAGMA quick_check").fetchall()]
            if problems != ["ok"]:
                raise ResultsFileError(f"{path}: the file is damaged ({problems[0]})")
            tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
            missing = [t for t in _TABLES if t not in tables]
            config = None if missing else conn.execute("SELECT value FROM meta WHERE key='config'").fetchone()
        finally:
            conn.close()
    except sqlite3.DatabaseError as exc:
        raise ResultsFileError(f"{path}: not a results file ({exc})") from None
    if missing or config is None:
        wal = path.with_name(path.name + "-wal")
        hint = (
            "" if wal.exists() else f"; a copy of a sweep killed under an older costaware needs its {wal.name} file too"
        )
        raise ResultsFileError(
            f"{path}: holds no sweep (no {missing[0] if missing else 'config'} {'table' if missing else 'entry'}){hint}"
        )


def _versions() -> dict[str, str]:
    from importlib import metadata

    out = {"python": platform.python_version()}
    for pkg in ("costaware", "numpy", "scipy", "mujoco", "scikit-fmm", "ompl", "dask", "distributed", "matplotlib"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return out


def _machine() -> dict[str, Any]:
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        load = list(os.getloadavg())
    except OSError:
        load = None
    return {
        "hostname": socket.gethostname(),
        "platform": platform.platform(),
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
        "loadavg_at_start": load,
    }


# ---------------------------------------------------------------------------------------------- tasks
def sweep_tasks(config: SweepConfig, sources: dict[str, str] | None = None) -> list[dict[str, Any]]:
    """Every task of a sweep: one reference per scenario, then trials (interleaved over planners).

    ``sources`` maps a scenario's name to what loads it in a worker (a TOML path; default: the name)."""
    sources = sources or {}
    tasks: list[dict[str, Any]] = []
    if config.reference:
        tasks += [
            {"kind": "reference", "scenario": s, "source": sources.get(s, s), "simulate": config.simulate}
            for s in config.scenarios
        ]
    for trial in range(config.trials):
        for s in config.scenarios:
            for p in config.planners:
                tasks.append(
                    {
                        "kind": "trial",
                        "scenario": s,
                        "source": sources.get(s, s),
                        "planner": p,
                        "trial": trial,
                        "seed": trial_seed(config.base_seed, s, p, trial),
                        "horizon_s": config.horizon_s,
                        "runs": config.runs,
                        "key": config.key,
                        "simulate": config.simulate,
                        "params": config.planner_params.get(p, {}),
                    }
                )
    return tasks


_SCENARIOS: dict[str, Any] = {}


def _scenario(name: str):
    """The scenario of a name or TOML path, loaded once per process (and then known by its name too)."""

    if name not in _SCENARIOS:
        sc = load_scenario(name)
        _SCENARIOS[name] = sc
        _SCENARIOS.setdefault(sc.name, sc)
    return _SCENARIOS[name]


def _sim_columns(scenario, controls: np.ndarray) -> dict[str, Any]:

    sim = simulate(scenario, controls)
    return {
        "J_sim": float(sim.cost),
        "sim_reached_goal": int(sim.reached_goal),
        "sim_collided": int(sim.collided),
        "sim_max_error_m": float(sim.max_position_error_m),
        "sim_rms_error_m": float(sim.rms_position_error_m),
        "sim_max_cross_track_m": float(sim.max_cross_track_error_m),
        "sim_max_heading_error_rad": float(sim.max_heading_error_rad),
        "sim_wall_s": float(sim.wall_time_s),
    }


def run_task(task: dict[str, Any]) -> dict[str, Any]:
    """Execute one task (a trial or a reference) and return its row(s). Pure function of the task, picklable
    in and out, so a process pool and a Dask cluster run exactly the same code."""
    t0 = time.perf_counter()
    sc = _scenario(task.get("source", task["scenario"]))
    if task["kind"] == "reference":
        return _run_reference(task, sc, t0)

    planner = make_planner(task["planner"], **task.get("params", {}))
    row: dict[str, Any] = {
        "kind": "trial",
        "scenario": sc.name,
        "planner": task["planner"],
        "trial": task["trial"],
        "seed": task["seed"],
        "horizon_s": task["horizon_s"],
        "runs_limit": task["runs"],
        "has_obstacles": int(sc.has_obstacles),
        "error": None,
        "host": socket.gethostname(),
    }
    try:
        proto = run_until(planner, sc, task["seed"], deadline_s=task["horizon_s"], runs=task["runs"], key=task["key"])
    except Exception as exc:  # a planner crash is a recorded failed trial, not a stopped sweep
        row.update(
            n_runs=0,
            n_success=0,
            n_unfinished=0,
            error=f"{type(exc).__name__}: {exc}",
            runs=[],
            wall_s=time.perf_counter() - t0,
        )
        return row
    tot = proto.totals
    row.update(
        n_runs=tot["runs"], n_success=tot["successes"], n_unfinished=tot["unfinished"], best_index=proto.best_index
    )
    row["runs"] = [
        (r.index, r.start_s, r.end_s, int(r.success), r.cost, r.mean_cost, int(r.unfinished)) for r in proto.runs
    ]
    best = proto.best
    if best is not None:
        row.update(
            best_cost=best.cost,
            best_mean_cost=best.mean_cost,
            best_length=best.length,
            best_duration=best.duration,
            best_controls=json.dumps([float(u) for u in best.controls]),
            J_plan=best.cost,
        )
        if task["simulate"]:
            try:
                row.update(_sim_columns(sc, best.controls))
            except Exception as exc:
                row["error"] = f"simulation: {type(exc).__name__}: {exc}"
    # An example failure (Fig. 4): the first finished, unsuccessful run, replayed from its seed (a finished
    # run did not consult its budget, so the replay is the same run).
    fails = [r for r in proto.runs if not r.success and not r.unfinished]
    if fails and task["trial"] == 0:
        k = fails[0].index
        res = planner.plan(sc, run_generator(task["seed"], k), Budget(None))
        row.update(failure_index=k, failure_controls=json.dumps([float(u) for u in res.controls]))
    row["wall_s"] = time.perf_counter() - t0
    return row


def _run_reference(task: dict[str, Any], sc, t0: float) -> dict[str, Any]:

    rep = reference_report(sc, quiet=False, diagnose_heading=False)
    ref, lb = rep["reference"], rep["lower_bound"]
    row = {
        "kind": "reference",
        "scenario": sc.name,
        "has_obstacles": int(sc.has_obstacles),
        "lower_bound": lb["chosen"],
        "lower_bound_rule": lb["rule"],
        "ref_planner": ref["planner"],
        "ref_success": int(bool(ref["success"])),
        "ref_cost": ref["cost"],
        "ref_mean_cost": ref["mean_cost"],
        "ref_length": ref["length_m"],
        "ref_duration": ref["duration_s"],
        "ref_gap_percent": rep["gap_percent"],
        "ref_wall_s": ref["wall_time_s"],
        "bound_wall_s": lb["wall_time_s"],
        "ref_controls": json.dumps(ref.get("controls", [])),
        "toml": sc.to_toml(),
        "report": json.dumps(
            {k: v for k, v in rep.items() if k != "reference"}
            | {"reference": {k: v for k, v in ref.items() if k != "controls"}}
        ),
    }
    if task.get("simulate") and ref["success"]:
        try:
            sim = _sim_columns(sc, np.array(ref["controls"]))
            row.update(
                ref_J_sim=sim["J_sim"],
                ref_sim_reached_goal=sim["sim_reached_goal"],
                ref_sim_rms_error_m=sim["sim_rms_error_m"],
            )
        except Exception:
            pass
    return row


# --------------------------------------------------------------------------------------- derived results
def derive_results(runs: Iterable[tuple], deadlines: Iterable[float] | None, speed: float) -> list[dict[str, Any]]:
    """The per-deadline results of one trial from its runs (k, start_s, end_s, success, J, J/T, unfinished).

    For deadline t: runs started before t; unfinished (cut off) are those still going at t or stopped by
    the budget; successes are successful runs that finished by t (so finished = runs - unfinished, and the
    successes are among them); the best is the lowest J / T among the successes. With ``deadlines=None``
    (a runs=N trial) one row for the whole trial.
    """
    runs = list(runs)
    out = []
    for t in list(deadlines) if deadlines is not None else [None]:
        started = [r for r in runs if t is None or r[1] < t]
        ok = [r for r in started if r[3] and not r[6] and (t is None or r[2] <= t)]
        unfinished = [r for r in started if r[6] or (t is not None and r[2] > t)]
        row: dict[str, Any] = {
            "budget": f"{t:g}s" if t is not None else "all",
            "deadline_s": t,
            "n_runs": len(started),
            "n_success": len(ok),
            "n_unfinished": len(unfinished),
            "best_index": None,
            "best_cost": None,
            "best_mean_cost": None,
            "best_length": None,
        }
        if ok:
            b = min(ok, key=lambda r: (r[5], r[0]))
            row.update(
                best_index=b[0], best_cost=b[4], best_mean_cost=b[5], best_length=speed * b[4] / b[5] if b[5] else None
            )
        out.append(row)
    return out


_TRIAL_COLS = (
    "scenario",
    "planner",
    "trial",
    "seed",
    "horizon_s",
    "runs_limit",
    "has_obstacles",
    "n_runs",
    "n_success",
    "n_unfinished",
    "best_index",
    "best_cost",
    "best_mean_cost",
    "best_length",
    "best_duration",
    "best_controls",
    "J_plan",
    "J_sim",
    "sim_reached_goal",
    "sim_collided",
    "sim_max_error_m",
    "sim_rms_error_m",
    "sim_max_cross_track_m",
    "sim_max_heading_error_rad",
    "sim_wall_s",
    "failure_index",
    "failure_controls",
    "error",
    "wall_s",
    "host",
    "finished_at",
)
_SCEN_COLS = (
    "scenario",
    "has_obstacles",
    "lower_bound",
    "lower_bound_rule",
    "ref_planner",
    "ref_success",
    "ref_cost",
    "ref_mean_cost",
    "ref_length",
    "ref_duration",
    "ref_gap_percent",
    "ref_wall_s",
    "bound_wall_s",
    "ref_controls",
    "ref_J_sim",
    "ref_sim_reached_goal",
    "ref_sim_rms_error_m",
    "toml",
    "report",
    "finished_at",
)


def store_task(conn: sqlite3.Connection, row: dict[str, Any], config: SweepConfig) -> None:
    """Write one finished task in a single transaction (all of a trial or none of it)."""
    row = dict(row)
    row["finished_at"] = time.strftime("%Y-%m-%dT%H:%M:%S")
    with conn:
        if row["kind"] == "reference":
            conn.execute(
                f"INSERT OR REPLACE INTO scenarios ({','.join(_SCEN_COLS)}) VALUES ({','.join('?' * len(_SCEN_COLS))})",
                [row.get(c) for c in _SCEN_COLS],
            )
            return
        key = (row["scenario"], row["planner"], row["trial"])
        conn.execute("DELETE FROM runs WHERE scenario=? AND planner=? AND trial=?", key)
        conn.execute("DELETE FROM results WHERE scenario=? AND planner=? AND trial=?", key)
        conn.executemany("INSERT INTO runs VALUES (?,?,?,?,?,?,?,?,?,?)", [key + tuple(r) for r in row["runs"]])
        speed = _scenario(row["scenario"]).car.speed
        for d in derive_results(row["runs"], config.deadlines, speed):
            conn.execute(
                "INSERT INTO results VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?)",
                key
                + (
                    d["budget"],
                    d["deadline_s"],
                    row["has_obstacles"],
                    d["n_runs"],
                    d["n_success"],
                    d["n_unfinished"],
                    d["best_index"],
                    d["best_cost"],
                    d["best_mean_cost"],
                    d["best_length"],
                ),
            )
        conn.execute(
            f"INSERT OR REPLACE INTO trials ({','.join(_TRIAL_COLS)}) VALUES ({','.join('?' * len(_TRIAL_COLS))})",
            [row.get(c) for c in _TRIAL_COLS],
        )


def _done(conn: sqlite3.Connection) -> tuple[set[tuple], set[str]]:
    trials = {tuple(r) for r in conn.execute("SELECT scenario, planner, trial FROM trials")}
    refs = {r[0] for r in conn.execute("SELECT scenario FROM scenarios")}
    return trials, refs


def write_meta(conn: sqlite3.Connection, config: SweepConfig, resume: bool) -> None:
    stored = dict(conn.execute("SELECT key, value FROM meta").fetchall())
    cfg = asdict(config)
    if "config" in stored:
        old = json.loads(stored["config"])
        old_id = SweepConfig(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in old.items()}).identity()
        if not resume:
            raise FileExistsError(
                "bench paper: the results file already holds a sweep; pass --resume to continue "
                "it or choose another --out"
            )
        if old_id != config.identity():
            raise ValueError(
                f"bench paper --resume: the stored sweep differs in what a trial is "
                f"(stored {old_id}, given {config.identity()})"
            )
        # a resumed sweep may add scenarios, planners or trials: the stored config becomes the union
        cfg["scenarios"] = list(dict.fromkeys(list(old["scenarios"]) + list(config.scenarios)))
        cfg["planners"] = list(dict.fromkeys(list(old["planners"]) + list(config.planners)))
        cfg["trials"] = max(old["trials"], config.trials)
    with conn:
        conn.execute("INSERT OR REPLACE INTO meta VALUES ('config', ?)", (json.dumps(cfg),))
        conn.execute("INSERT OR REPLACE INTO meta VALUES ('versions', ?)", (json.dumps(_versions()),))
        conn.execute("INSERT OR REPLACE INTO meta VALUES ('machine', ?)", (json.dumps(_machine()),))
        if "created" not in stored:
            conn.execute("INSERT INTO meta VALUES ('created', ?)", (time.strftime("%Y-%m-%dT%H:%M:%S"),))
        conn.execute(
            "INSERT OR REPLACE INTO meta VALUES ('resumed', ?)",
            (str(int(stored.get("resumed", "-1")) + 1) if "config" in stored else "0",),
        )


def _check_sizes(config: SweepConfig, scenarios: Iterable[str]) -> None:
    """Refuse, before any task runs, a scenario too large for a planner or for the reference
    (:mod:`planner.util.sizes`); raises :class:`~planner.model.scenario.ScenarioError`."""

    for s in scenarios:  # as given (names or TOML paths)
        sc = _scenario(s)
        ws = sc.workspace.extent
        for p in config.planners:
            sc.check_sizes(planner_estimates(make_planner(p, **config.planner_params.get(p, {})), ws, sc.car))
        if config.reference:
            sc.check_sizes(reference_estimates(ws))


def _check_openable(path: Path) -> None:
    try:
        conn = sqlite3.connect(str(path), timeout=30.0)
        try:
            conn.execute("SELECT name FROM sqlite_master").fetchall()
        finally:
            conn.close()
    except sqlite3.DatabaseError as exc:
        raise ResultsFileError(f"{path}: not a results file ({exc}); choose another --out") from None


# ----------------------------------------------------------------------------------------------- entry
def _label(row: dict[str, Any]) -> str:
    if row["kind"] == "reference":
        return f"{row['scenario']} reference"
    return f"{row['scenario']} {row['planner']} #{row['trial']}"


def _execute_local(tasks: list[dict[str, Any]], workers: int, on_result: Callable[[dict], None]) -> None:
    """Run the tasks in this process (one worker) or on ``workers`` spawned processes, handing each row to
    ``on_result`` as it comes; a task's exception stops the sweep."""
    if workers <= 1:
        for t in tasks:
            on_result(run_task(t))
        return
    with process_pool(workers) as pool:
        for _task, fut in as_finished(lambda t: pool.submit(run_task, t), tasks, workers):
            on_result(fut.result())


def bench_paper(
    out: str | Path,
    *,
    scenarios: Iterable[str] | None = None,
    scenario_set: str | None = "paper",
    planners: Iterable[str] = PAPER_PLANNERS,
    deadlines: Iterable[float] | None = PAPER_DEADLINES,
    runs: int | None = None,
    trials: int = 10,
    workers: int | None = None,
    scheduler: Any = None,
    resume: bool = False,
    base_seed: int = 0,
    simulate: bool = True,
    reference: bool = True,
    max_tasks: int | None = None,
) -> dict[str, Any]:
    """Run (or resume) the paper sweep into ``out/results.sqlite`` and return a summary dict.

    ``scenarios`` (names or TOML paths) overrides ``scenario_set``; ``runs`` replaces ``deadlines``;
    ``workers`` local processes (default: CPU count), or ``scheduler`` a Dask address ``tcp://HOST:PORT`` (or a
    ``distributed.Client``). ``max_tasks`` stops after that many tasks (for tests of ``resume``). The
    finished tasks are counted as progress (:mod:`planner.util.progress`), in this process whatever runs them.

    Before anything is written the cluster must answer (:func:`sim.execution.pool.scheduler_client`) and the
    folder must be free: a second sweep on ``out`` raises :class:`~planner.util.files.FolderBusyError`. A
    failed write of the results file (a full disk) raises OSError; the finished tasks stay in the file.
    """

    if scenarios is None:
        sets = scenario_sets()
        if scenario_set not in sets:
            raise ValueError(f"bench paper: unknown scenario set {scenario_set!r} (known: {', '.join(sets)})")
        scenarios = sets[scenario_set]
    scenarios = tuple(scenarios)
    for s in scenarios:
        _scenario(s)  # validate names early (raises ScenarioError)
    planners = tuple(planners)
    for p in planners:
        problem = planner_problem(p)
        if problem:
            raise ValueError(f"bench paper: {problem}")
    if runs is not None:
        deadlines = None
    if base_seed < 0:
        raise ValueError(f"bench paper: the base seed must be an integer >= 0, got {base_seed}")
    config = SweepConfig(
        scenarios=tuple(_scenario(s).name for s in scenarios),
        planners=planners,
        deadlines=tuple(float(d) for d in deadlines) if deadlines is not None else None,
        runs=runs,
        trials=trials,
        base_seed=base_seed,
        simulate=simulate,
        reference=reference,
    )
    _check_sizes(config, scenarios)
    out = Path(out)
    path = out / RESULTS_NAME
    with contextlib.ExitStack() as held:
        # the cluster answers, and no other sweep writes the folder, before anything is written
        client = held.enter_context(scheduler_client(scheduler, "bench paper")) if scheduler is not None else None
        try:
            held.enter_context(folder_lock(out, "sweep"))
        except FolderBusyError:
            raise
        except OSError as exc:
            raise ResultsFileError(f"{out}: cannot create the results folder: {exc.strerror}") from None
        if path.exists() and resume:
            check_results(path)
        elif path.exists():
            _check_openable(path)
        t0 = time.perf_counter()
        with _writing(path):
            conn = open_results(path)
            try:
                write_meta(conn, config, resume)
                done_trials, done_refs = _done(conn)
                sources = {_scenario(s).name: str(Path(s).resolve()) if Path(s).is_file() else s for s in scenarios}
                all_tasks = sweep_tasks(config, sources)
                todo = [
                    t
                    for t in all_tasks
                    if (t["kind"] == "reference" and t["scenario"] not in done_refs)
                    or (t["kind"] == "trial" and (t["scenario"], t["planner"], t["trial"]) not in done_trials)
                ]
                skipped = len(all_tasks) - len(todo)
                if max_tasks is not None:
                    todo = todo[:max_tasks]
                errors: list[str] = []
                with task("bench paper", len(todo), "tasks") as bar:

                    def on_result(row: dict[str, Any]) -> None:
                        store_task(conn, row, config)
                        if row.get("error"):
                            errors.append(f"{_label(row)}: {row['error']}")
                        bar.update()
                        bar.describe(_label(row))

                    if client is not None:
                        for _, row in dask_as_finished(run_task, todo, client, "bench paper"):
                            on_result(row)
                    else:
                        _execute_local(todo, workers or usable_cpus(), on_result)
                with conn:
                    conn.execute(
                        "INSERT OR REPLACE INTO meta VALUES ('wall_s_last', ?)", (str(time.perf_counter() - t0),)
                    )
            finally:
                conn.close()
    return {
        "results": str(path),
        "tasks": len(all_tasks),
        "ran": len(todo),
        "skipped": skipped,
        "errors": errors,
        "wall_s": time.perf_counter() - t0,
    }
