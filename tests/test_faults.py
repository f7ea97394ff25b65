"""Faults: overlapping runs, killed and interrupted commands, oversize problems, the cache policy, file modes.

Nothing lost (two runs into one logs/ folder give two recordings; a sweep killed with SIGKILL leaves a
results.sqlite that is whole on its own), nothing unbounded (sizes are refused before any work, Ctrl-C acts
during the long numerical calls), and the cost-map cache keeps to its size policy.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from scenario_helpers import scenario_dict

from planner.bounds import reference_estimates
from planner.maps.cache import cache_entries, cache_key
from planner.maps.sizes import costmap_estimates
from planner.maps.source import build_costmap
from planner.maps.spec import MapSourceError
from planner.methods.fields import fmm_estimate
from planner.model.scenario import _dump_toml, load_scenario, parse_scenario
from planner.model.sizes import map_estimates, rollout_estimates, screen_estimates
from planner.planners import make_planner
from planner.planners.base import REGISTRY, ParamError
from planner.planners.sizes import planner_estimates
from planner.util import sizes as limits
from planner.util.interruptible import call_interruptibly
from sim.app.bench.sweep import check_results
from sim.app.cli import main
from sim.recording import logs
from sim.recording.record import write_recording

CLI = [sys.executable, "-m", "sim.app.cli"]


@pytest.fixture(autouse=True)
def _ctrl_c_acts():
    """Ctrl-C must act in this process and in the commands it starts: a shell starts a background job
    (``pytest &``) with SIGINT ignored, which the commands would inherit (and keep ignoring, as they should)."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


def _env(**extra) -> dict[str, str]:
    return {**os.environ, **extra}


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("plan") / "smooth-1.json"
    assert main(["plan", "smooth-1", "--planner", "ce-rrt", "--runs", "1", "--seed", "0", "--out", str(path)]) == 0
    return path


# ------------------------------------------------------------------------------------------- recordings
def test_two_sim_runs_started_together_give_two_recordings(plan_file, tmp_path):
    logs_dir = tmp_path / "logs"
    argv = [*CLI, "sim", "smooth-1", "--plan", str(plan_file), "--logs-dir", str(logs_dir), "--json"]
    procs = [
        subprocess.Popen(argv + extra, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for extra in ([], ["--open-loop"])
    ]
    outs = [p.communicate(timeout=600) for p in procs]
    summaries = [json.loads(out) for out, _ in outs]
    files = sorted(logs_dir.glob("*.rrd"))
    assert len(files) == 2 and sorted(s["recording"] for s in summaries) == [str(f) for f in files]
    modes = {logs.show_recording(f)["summary"]["mode"] for f in files}
    assert modes == {"closed", "open"}  # each run's own recording survived
    assert not list(logs_dir.glob(".*"))  # no temporary files


def test_exclusive_write_never_replaces_a_file(tmp_path):
    sc = _small_scenario()
    taken = tmp_path / "run.rrd"
    taken.write_bytes(b"someone else's file")
    out = write_recording(taken, sc, exclusive=True)
    assert out == tmp_path / "run-1.rrd" and taken.read_bytes() == b"someone else's file"
    assert logs.show_recording(out)["meta"]["scenario"] == sc.name
    assert write_recording(taken, sc) == taken and taken.read_bytes() != b"someone else's file"  # an asked-for name


def test_logs_list_reports_a_file_damaged_mid_way(tmp_path, capsys):
    sc = _small_scenario()
    good = write_recording(tmp_path / "good.rrd", sc)
    data = bytearray(good.read_bytes())
    for frac in (0.3, 0.5, 0.7):  # blocks of zeros, as a failed disk or an interrupted copy leaves them
        at = int(frac * len(data))
        data[at : at + 2000] = bytes(2000)
    (tmp_path / "damaged.rrd").write_bytes(bytes(data))
    assert main(["logs", "list", str(tmp_path), "--json"]) == 0
    rows = {r["file"]: r for r in json.loads(capsys.readouterr().out)}
    assert rows["good.rrd"]["error"] is None
    assert rows["damaged.rrd"]["error"] and "damaged.rrd" in rows["damaged.rrd"]["error"]


def _small_scenario(**overrides):
    return parse_scenario(scenario_dict(**overrides), "small")


# ------------------------------------------------------------------------------------------- SQLite
def _trial_count(path: Path) -> int:
    try:
        conn = sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=5)
        try:
            return conn.execute("SELECT count(*) FROM trials").fetchone()[0]
        finally:
            conn.close()
    except sqlite3.Error:
        return 0


def _table(path: Path) -> list[tuple]:
    conn = sqlite3.connect(path)
    try:
        return conn.execute(
            "SELECT scenario, planner, trial, seed, n_runs, n_success, best_cost, best_controls "
            "FROM trials ORDER BY trial"
        ).fetchall()
    finally:
        conn.close()


def test_sigkilled_sweep_leaves_a_whole_results_file(tmp_path, capsys):
    """Killed with SIGKILL between trials, the sweep's results.sqlite alone (copied without any other file)
    holds every committed trial, reports, and resumes to the table of an uninterrupted sweep."""
    sweep = [
        "bench",
        "paper",
        "--scenarios",
        "smooth-1",
        "--planners",
        "b-rrt",
        "--runs",
        "1",
        "--no-sim",
        "--no-reference",
        "--workers",
        "1",
        "--seed",
        "0",
    ]
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [*CLI, *sweep, "--trials", "200", "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    db = out / "results.sqlite"
    t0 = time.monotonic()
    seen = 0
    while time.monotonic() - t0 < 300:
        n = _trial_count(db) if db.exists() else 0
        if n >= 3 and n > seen and seen >= 2:
            break  # a commit has just ended: the next one is a whole trial away
        seen = max(seen, n)
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not Path(str(db) + "-wal").exists()
    committed = _trial_count(db)
    assert committed >= 3
    copy = tmp_path / "copy"
    copy.mkdir()
    shutil.copy(db, copy / "results.sqlite")  # the main file only
    check_results(copy / "results.sqlite")
    assert len(_table(copy / "results.sqlite")) == committed
    assert main(["bench", "report", str(copy)]) == 0
    assert (copy / "report.md").is_file() and not list(copy.glob(".report-*"))
    capsys.readouterr()
    trials = str(committed + 2)
    assert main([*sweep, "--trials", trials, "--out", str(copy), "--resume"]) == 0
    assert main([*sweep, "--trials", trials, "--out", str(tmp_path / "whole")]) == 0
    assert _table(copy / "results.sqlite") == _table(tmp_path / "whole" / "results.sqlite")


def test_report_is_never_half_written(tmp_path, monkeypatch, capsys):
    sweep = [
        "bench",
        "paper",
        "--scenarios",
        "smooth-1",
        "--planners",
        "b-rrt",
        "--runs",
        "1",
        "--trials",
        "1",
        "--no-sim",
        "--no-reference",
        "--workers",
        "1",
        "--out",
        str(tmp_path),
    ]
    assert main(sweep) == 0
    old = os.umask(0o027)
    try:
        assert main(["bench", "report", str(tmp_path)]) == 0
    finally:
        os.umask(old)
    report = (tmp_path / "report.md").read_text()
    assert (tmp_path / "report.md").stat().st_mode & 0o777 == 0o640
    import sim.app.bench.report as report_module

    def broken(folder, figures=True):
        Path(folder, "report.md").write_text("half")
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(report_module, "bench_report", broken)
    with pytest.raises(RuntimeError):
        main(["bench", "report", str(tmp_path)])
    assert (tmp_path / "report.md").read_text() == report and not list(tmp_path.glob(".report-*"))


# ------------------------------------------------------------------------------------------- Ctrl-C
def test_interruptible_call_stops_its_child_at_once(tmp_path):
    pid_file = tmp_path / "pid"

    def long_call():
        pid_file.write_text(str(os.getpid()))
        time.sleep(120)

    assert call_interruptibly(np.arange, 4).tolist() == [0, 1, 2, 3]
    with pytest.raises(MapSourceError) as err:  # exceptions come back with their type and attributes
        call_interruptibly(_raise_map_error)
    assert err.value.key == "costmap.file" and str(err.value) == "bad data"
    timer = threading.Timer(0.5, lambda: os.kill(os.getpid(), signal.SIGINT))
    timer.start()
    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        call_interruptibly(long_call)
    assert time.monotonic() - t0 < 60  # not the child's 120 s
    with pytest.raises(ProcessLookupError):
        os.kill(int(pid_file.read_text()), 0)


def _raise_map_error():
    raise MapSourceError("costmap.file", "bad data")


def test_sigterm_is_handled_like_ctrl_c(tmp_path):
    """``timeout`` and ``kill`` send SIGTERM: the command cleans up as for Ctrl-C and exits with 143."""
    out = tmp_path / "plan.json"
    proc = subprocess.Popen(
        [*CLI, "plan", "smooth-1", "--planner", "ce-rrt", "--deadline", "120", "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(4.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143 and err == "costaware: terminated\n"
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_ctrl_c_stops_a_long_map_build(tmp_path):
    """A GP lattice of 2001 sites per axis takes tens of seconds in LAPACK calls that hold the GIL; a SIGINT
    three seconds in ends the command (exit 130, one line) long before, and leaves no cache file."""
    data = scenario_dict(
        workspace={"xmin": -45.0, "xmax": 45.0, "ymin": -45.0, "ymax": 45.0},
        start={"x": -40.0, "y": -40.0, "theta": 0.0},
        goal={"x": 40.0, "y": 40.0, "radius": 1.0},
        costmap={"source": "gp-prior", "seed": 3, "length_scale2": 5.0, "site_spacing": 0.045},
    )
    path = tmp_path / "big.toml"
    path.write_text(_dump_toml({"description": "", **data}))
    cache = tmp_path / "cache"
    proc = subprocess.Popen(
        [*CLI, "scenario", "validate", str(path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(COSTAWARE_CACHE_DIR=str(cache)),
    )
    time.sleep(3.0)
    assert proc.poll() is None, "the build should take longer than this"
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    acted = time.monotonic() - t0
    assert proc.returncode == 130 and err == "costaware: interrupted\n"
    assert acted < 10, acted  # Ctrl-C acts within a fraction of a second, not after the whole build (tens of s)
    assert not cache.exists() or not any(cache.iterdir())


# ------------------------------------------------------------------------------------------- sizes
def test_size_estimates_match_what_is_built():
    """The estimator's counts are the sizes the code allocates (one formula per size, checked here)."""
    from planner.methods.fields import cost_to_go

    sc = load_scenario("smooth-1")
    est = {e.key: e for e in map_estimates(sc.costmap_spec, sc.workspace.extent) + screen_estimates(sc.world)}
    assert est["costmap.resolution"].count == sc.costmap.nx * sc.costmap.ny
    assert est["workspace"].count == sc.world.screen.nodes
    assert est["costmap.site_spacing"].count == len(sc.costmap.model.xs)
    (roll,) = rollout_estimates(sc.car.speed, sc.car.ts, sc.workspace.extent)
    diag = np.hypot(*sc.workspace.size)
    assert roll.count == np.ceil(diag / sc.car.step_length) * (sc.objective.substeps + 1)
    fmm = fmm_estimate("workspace", 0.2, sc.workspace.extent, "the grid")
    assert fmm.count == cost_to_go(sc, 0.2).values.size


def test_defaults_admit_the_builtins_and_a_million_measurements():
    for name in ("smooth-1", "paper-2-obstacles"):
        sc = load_scenario(name)
        ws = sc.workspace.extent
        sc.check_sizes(reference_estimates(ws))
        for planner in ("lattice-astar", "lattice-astar-refined", "ce-rrt"):
            sc.check_sizes(planner_estimates(make_planner(planner), ws, sc.car))
    spec = dataclasses.replace(load_scenario("smooth-1").costmap_spec, source="measurements", file="m.csv")
    limits.check(costmap_estimates(spec, (-45, 45, -45, 45), (1_000_000,)), None, "m.toml")
    with pytest.raises(limits.SizeLimitError, match="limits.measurements"):
        limits.check(costmap_estimates(spec, (-45, 45, -45, 45), (6_000_000,)), None, "m.toml")


def test_data_file_sizes_are_read_from_headers(tmp_path, capsys):
    """A raster's shape comes from its .npy header and a CSV's size from its line count, before any data is
    read: too large is refused naming costmap.file and the limit; raising the limit lets it through."""
    np.save(tmp_path / "r.npy", np.random.default_rng(0).uniform(size=(60, 60)))
    (tmp_path / "m.csv").write_text("x,y,value\n" + "".join(f"{i % 7},{i // 7},{i % 3}\n" for i in range(60)))
    cases = [
        ({"source": "raster", "file": "r.npy"}, {"gp_lattice_axis": 50.0}, "limits.gp_lattice_axis"),
        ({"source": "measurements", "file": "m.csv"}, {"measurements": 20.0}, "limits.measurements"),
    ]
    for costmap, tight, limit in cases:
        data = scenario_dict(costmap=costmap)
        data["limits"] = tight
        (tmp_path / "s.toml").write_text(_dump_toml({"description": "", **data}))
        assert main(["scenario", "validate", str(tmp_path / "s.toml")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "costmap.file" in err and limit in err
        data["limits"] = {k: v * 10 for k, v in tight.items()}
        (tmp_path / "s.toml").write_text(_dump_toml({"description": "", **data}))
        assert main(["scenario", "validate", str(tmp_path / "s.toml")]) == 0
        capsys.readouterr()


# ------------------------------------------------------------------------------------------- the cache
def _map(seed: int):
    spec, ws = _spec(seed)
    return build_costmap(spec, ws)


def _spec(seed: int):
    sc = _small_scenario(costmap={"source": "gp-prior", "seed": seed, "length_scale2": 5.0})
    return sc.costmap_spec, sc.workspace.extent


def _entry(seed: int) -> str:
    return f"costmap-{cache_key(*_spec(seed))}.npz"


def _cached() -> set[str]:
    return {Path(r["path"]).name for r in cache_entries()}


def test_cache_size_policy_and_commands(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("COSTAWARE_CACHE_DIR", str(tmp_path / "cache"))
    a = _map(1)
    (entry,) = cache_entries()
    size = entry["size_bytes"]
    assert "gp-prior" in entry["describes"]
    monkeypatch.setenv("COSTAWARE_CACHE_MAX_MB", str(2.5 * size / 1e6))  # room for two entries
    _map(2)
    time.sleep(0.02)
    np.testing.assert_array_equal(_map(1).grid, a.grid)  # a cache hit: entry 1 is now the most recent
    time.sleep(0.02)
    _map(3)  # the cache is full: the least recently used entry (2) goes
    assert _cached() == {_entry(1), _entry(3)}
    monkeypatch.setenv("COSTAWARE_CACHE_MAX_ENTRY_MB", str(size / 2 / 1e6))  # now too large to keep
    _map(4)
    assert _cached() == {_entry(1), _entry(3)}
    assert main(["cache", "list", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert len(listed["entries"]) == 2 and listed["max_entry_bytes"] == pytest.approx(size / 2)
    assert main(["cache", "clear"]) == 0
    assert "removed 2 files" in capsys.readouterr().out and cache_entries() == []


# ------------------------------------------------------------------------------------------- parameters
def _defaults(params_cls) -> dict:
    return {
        f.name: (f.default if f.default is not dataclasses.MISSING else f.default_factory())
        for f in dataclasses.fields(params_cls)
    }


def test_every_planner_parameter_is_validated():
    """Contract over every registered planner: each default, given back through JSON, is accepted unchanged;
    each number rejects a string, each integer 2.5 and -1, each flag 1."""
    for name, (_, params_cls) in REGISTRY.items():
        defaults = _defaults(params_cls)
        planner = make_planner(name, **json.loads(json.dumps(defaults)))
        assert dataclasses.asdict(planner.params) == dataclasses.asdict(params_cls()), name
        hints = __import__("typing").get_type_hints(params_cls)
        for field, hint in hints.items():
            bad = {bool: [1, "yes"], int: ["abc", 2.5, -1], float: ["abc", float("nan")], str: [3]}.get(hint, [])
            for value in bad:
                with pytest.raises(ParamError) as err:
                    make_planner(name, **{field: value})
                assert err.value.param == field and field in str(err.value), (name, field, value)


def test_perturbation_is_validated():
    from sim.execution.execute import Perturbation

    Perturbation(payload_kg=3.0, wheel_radius_mismatch=-0.5)
    for field, value in (
        ("payload_kg", -1.0),
        ("payload_kg", float("nan")),
        ("wheel_radius_mismatch", -1.0),
        ("actuator_noise_rad_s", -0.1),
        ("floor_friction_scale", -1.0),
        ("offset_x_m", np.inf),
    ):
        with pytest.raises(ValueError, match=field):
            Perturbation(**{field: value})


# ------------------------------------------------------------------------------------------- file modes
def test_written_files_get_the_umask(plan_file, tmp_path):
    old = os.umask(0o027)
    try:
        assert main(["plan", "smooth-1", "--planner", "ce-rrt", "--runs", "1", "--out", str(tmp_path / "p.json")]) == 0
        assert main(["scenario", "export", "smooth-1", "--out", str(tmp_path / "s.npz")]) == 0
        assert main(["sim", "model", "smooth-1", "--out", str(tmp_path / "a.xml")]) == 0
    finally:
        os.umask(old)
    for name in ("p.json", "s.npz", "a.xml"):
        assert (tmp_path / name).stat().st_mode & 0o777 == 0o640, name


# ------------------------------------------------------------------------------------------- processes, files
# Each test below provokes one fault as it happens on a user's machine (a full disk through a file-size limit,
# a killed parent, a second command on one folder, a torn or damaged file, a silent cluster, an early Ctrl-C)
# and checks the command's answer: one line, nothing half-written, nothing left running, and a resume that
# completes. Names introduced by these fixes are imported inside the tests.
REPO = Path(__file__).resolve().parents[1]


def _pythonpath(*first: str | Path, **extra: str) -> dict[str, str]:
    """The environment of a child Python that imports this tree (and ``first`` before it), plus ``extra``."""
    parts = [str(p) for p in first] + [str(REPO)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    return _env(PYTHONPATH=os.pathsep.join(parts), **extra)


def _tiny_toml(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(_small_scenario(name="tiny").to_toml())
    return path


def _one_line(err: str) -> str:
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


def _last_line(err: str) -> str:
    """The last line of a stderr that also shows progress (bench anytime): the failure's one line."""
    assert "Traceback" not in err and err.endswith("\n"), err
    return err.splitlines()[-1]


# A child that builds (and caches) what it needs, then runs under a file-size limit: a write past ``limit``
# bytes fails with EFBIG, as one on a full disk fails with ENOSPC (Python ignores SIGXFSZ).
_LIMITED = """
import resource, sys
from planner.api import setup
from planner.model.scenario import load_scenario
from planner.bounds import lower_bound_estimate
toml, limit, warm, *argv = sys.argv[1:]
sc = load_scenario(toml).prepare()
for name in warm.split(","):  # the compiled kernels are cached before the limit
    if name == "bound":
        lower_bound_estimate(sc, check=False)
    elif name == "threads":  # the campaign's tasks in threads of this process (no worker to start)
        import contextlib, concurrent.futures, sim.app.bench.anytime
        sim.app.bench.anytime.process_pool = contextlib.contextmanager(
            lambda n, initializer=None: (yield concurrent.futures.ThreadPoolExecutor(n, initializer=initializer))
        )
    elif name:
        setup(sc, name, runs=1, seed=0).run()
resource.setrlimit(resource.RLIMIT_FSIZE, (int(limit), resource.getrlimit(resource.RLIMIT_FSIZE)[1]))
if argv[0] == "record":
    from sim.recording.record import RecordingWriteError, write_recording
    try:
        write_recording(argv[1], sc)
    except RecordingWriteError as exc:
        print(exc, file=sys.stderr)
        sys.exit(2)
    sys.exit(0)
from sim.app.cli import main
sys.exit(main(argv))
"""


def _limited(tmp_path: Path, limit: int, warm: str, *argv: str, timeout: float = 300) -> subprocess.CompletedProcess:
    """Run ``argv`` (a command, or ``record PATH``) in the child above, after warming ``warm`` (planners,
    ``bound``, and ``threads`` for :func:`thread_pool`; comma-separated), with files limited to ``limit``
    bytes."""
    return subprocess.run(
        [sys.executable, "-c", _LIMITED, str(_tiny_toml(tmp_path)), str(limit), warm, *argv],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=_pythonpath(COSTAWARE_CACHE_DIR=str(tmp_path / "cache")),
    )


@contextlib.contextmanager
def thread_pool(workers: int, initializer=None):
    """``process_pool`` in threads of this process: a campaign's files are written as with worker processes,
    without the seconds that starting one takes."""
    with ThreadPoolExecutor(workers, initializer=initializer) as pool:
        yield pool


def test_a_recording_that_cannot_be_written_ends_at_once(tmp_path):
    """A recording that cannot be written (a file size limit, as a full disk) ends the call at once with one
    line, and no file (nor a temporary one) is left; the write must never wait for ever."""
    out = tmp_path / "logs"
    out.mkdir()
    try:
        done = _limited(tmp_path, 20_000, "", "record", str(out / "run.rrd"), timeout=120)
    except subprocess.TimeoutExpired:
        pytest.fail("writing the recording onto a full disk hung")
    assert done.returncode == 2, done.stderr
    assert "run.rrd" in _one_line(done.stderr) and "File too large" in done.stderr
    assert list(out.iterdir()) == []


def test_recordings_keep_their_content(tmp_path):
    """The recording written from rerun's in-memory stream holds what rerun's own file sink wrote."""
    import rerun as rr

    from sim.recording import record

    sc = _small_scenario()
    created = "2026-01-01T00:00:00Z"
    args = (sc, None, None, None, {"success": True}, None, {"planner": "p", "seed": 0}, None, created)
    new = write_recording(tmp_path / "new.rrd", sc, summary={"success": True}, params={"planner": "p", "seed": 0})
    rec = rr.RecordingStream(record.APPLICATION_ID, make_default=False, make_thread_default=False)
    rec.set_log_tick_enabled(False)
    rec.set_log_time_enabled(False)
    rec.save(tmp_path / "old.rrd")
    rec.send_recording_name("new")
    record._log_run(rec, *args)
    rec.flush()
    rec.disconnect()
    shown = [logs.show_recording(p) for p in (new, tmp_path / "old.rrd")]
    for info in shown:
        info.pop("path"), info.pop("size_bytes"), info["meta"].pop("created_utc")
    assert shown[0] == shown[1]
    assert abs((tmp_path / "old.rrd").stat().st_size - new.stat().st_size) < 1000  # the same encoder's bytes


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie left to a PID 1 that does not reap is not running)."""
    stat = Path(f"/proc/{pid}/stat")
    if stat.parent.parent.is_dir() and Path("/proc/self").exists():
        try:
            return stat.read_text().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
        except (OSError, IndexError):
            return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


_PARENT = """
import os, signal, sys, time
from planner.util.interruptible import call_interruptibly
from sim.execution.pool import process_pool

def compute():
    with open(sys.argv[1], "w") as fh:
        fh.write(str(os.getpid()))
    time.sleep(600)

with process_pool(1) as pool:
    quiet = pool.submit(signal.getsignal, signal.SIGINT).result() == signal.SIG_DFL
    print(pool.submit(os.getpid).result(), quiet, flush=True)
    pool.submit(time.sleep, 600)
    call_interruptibly(compute)
"""


def test_children_die_with_a_killed_parent(tmp_path):
    """A pool's worker and an interruptible computation's fork end when their parent is killed with SIGKILL
    (which runs no cleanup), rather than compute on under PID 1. A worker takes Ctrl-C's default action (it
    ends silently; its parent reports the interrupt in one line)."""
    pid_file = tmp_path / "fork.pid"
    parent = subprocess.Popen(
        [sys.executable, "-c", _PARENT, str(pid_file)], stdout=subprocess.PIPE, text=True, env=_pythonpath()
    )
    try:
        pid, quiet = parent.stdout.readline().split()
        worker = int(pid)
        assert quiet == "True"  # no KeyboardInterrupt traceback from a worker
        for _ in range(600):
            if pid_file.is_file() and pid_file.read_text():
                break
            time.sleep(0.1)
        forked = int(pid_file.read_text())
        assert _alive(worker) and _alive(forked)
    finally:
        parent.kill()
        parent.wait()
    for _ in range(600):
        if not (_alive(worker) or _alive(forked)):
            break
        time.sleep(0.1)
    left = [pid for pid in (worker, forked) if _alive(pid)]
    for pid in left:
        os.kill(pid, signal.SIGKILL)
    assert not left, "children outlived their parent"


def test_one_command_at_a_time_writes_a_folder(plan_file, tmp_path, capsys):
    """While a sweep, a campaign or a validation writes a folder, another one into it is refused at once with
    one line and writes nothing (no crash on the results' constraints, no files mixed with the first one's)."""
    from planner.util.files import folder_lock

    tiny = str(_tiny_toml(tmp_path))
    commands = {
        "sweep": ["bench", "paper", "--scenarios", tiny, "--planners", "b-rrt", "--runs", "1", "--trials", "1"]
        + ["--no-sim", "--no-reference", "--workers", "1"],
        "campaign": ["bench", "anytime", "--scenarios", tiny, "--planners", "ce-rrt", "--budgets", "0.1"]
        + ["--seeds", "1"],
        "validation": ["validate", "smooth-1", "--plan", str(plan_file), "--trials", "2", "--workers", "1"],
    }
    for what, argv in commands.items():
        out = tmp_path / what
        with folder_lock(out):  # as another costaware process holds it
            assert main([*argv, "--out", str(out)]) == 2
        assert f"another {what} is writing {out}" in _one_line(capsys.readouterr().err)
        assert list(out.iterdir()) == []


def test_appended_lines_are_whole(tmp_path, monkeypatch):
    """A JSON-lines file torn by a killed writer loses only its torn line: the next append cuts it (rather
    than append onto it and lose that row on every later resume), and a failed append leaves no part of its
    lines."""
    import planner.util.files as files

    path = tmp_path / "rows.jsonl"
    files.append_lines(path, ['{"a": 1}', '{"a": 2}'])
    path.write_bytes(path.read_bytes()[:-5])  # torn mid-line
    assert files.read_lines(path) == ['{"a": 1}']
    files.append_lines(path, ['{"a": 3}'])
    assert path.read_text() == '{"a": 1}\n{"a": 3}\n'
    real = os.write

    def half_then_full(fd, data):  # what a disk that fills mid-write does
        if len(data) > 4:
            return real(fd, bytes(data)[: len(data) // 2])
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(files.os, "write", half_then_full)
    with pytest.raises(OSError, match="No space"):
        files.append_lines(path, ['{"a": 4}', '{"a": 5}'])
    monkeypatch.undo()
    assert path.read_text() == '{"a": 1}\n{"a": 3}\n'


def test_full_disk_then_a_torn_line_in_a_campaign(tmp_path, monkeypatch, capsys):
    """A campaign whose results.jsonl cannot grow ends with one line naming it, exit 2, and whole lines only
    (no traceback, no row cut mid-line). A line torn later (the file's last 150 bytes lost, as a killed
    campaign leaves it) is cut by the resume; ``--resume`` then completes the campaign, every task in whole
    lines."""
    out = tmp_path / "any"
    argv = ["bench", "anytime", "--scenarios", str(_tiny_toml(tmp_path)), "--planners", "ce-rrt"]
    argv += ["--budgets", "0.1,0.2", "--seeds", "4", "--out", str(out)]
    done = _limited(tmp_path, 2500, "ce-rrt,bound,threads", *argv)
    assert done.returncode == 2, done.stderr
    assert _last_line(done.stderr).endswith("results.jsonl: File too large")
    results = out / "results.jsonl"
    kept = results.read_bytes()
    assert kept.endswith(b"\n") and all(json.loads(line) for line in kept.splitlines())
    results.write_bytes(kept[:-150])  # the second row of the last task torn, its first row whole
    monkeypatch.setattr("sim.app.bench.anytime.process_pool", thread_pool)
    capsys.readouterr()
    assert main([*argv, "--resume"]) == 0
    whole_tasks = kept.count(b"\n") // 2 - 1
    assert f"{4 - whole_tasks} tasks run, {whole_tasks} already done" in capsys.readouterr().out
    lines = results.read_text().splitlines()
    rows = {(r["seed"], r["budget_s"]): r for r in map(json.loads, lines)}  # the torn task's first row, again
    assert sorted(rows) == [(s, b) for s in range(4) for b in (0.1, 0.2)] and len(lines) == 9
    summary = json.loads((out / "summary.json").read_text())
    assert [c["seeds"] for c in summary["cells"]] == [4, 4]


def test_full_disk_during_a_sweep(tmp_path, capsys):
    """A sweep whose results.sqlite cannot grow ends with one line naming it, exit 2 (not a ``database or
    disk is full`` traceback); the file holds the finished trials and ``--resume`` completes."""
    out = tmp_path / "sweep"
    argv = ["bench", "paper", "--scenarios", str(_tiny_toml(tmp_path)), "--planners", "b-rrt", "--runs", "1"]
    argv += ["--trials", "30", "--no-sim", "--no-reference", "--workers", "1", "--out", str(out)]
    done = _limited(tmp_path, 100_000, "b-rrt", *argv)
    assert done.returncode == 2 and "results.sqlite" in _one_line(done.stderr), done.stderr
    check_results(out / "results.sqlite")
    assert 0 < _trial_count(out / "results.sqlite") < 30
    assert main([*argv, "--resume"]) == 0
    assert _trial_count(out / "results.sqlite") == 30
    capsys.readouterr()


def test_a_damaged_cache_entry_is_rebuilt(tmp_path, monkeypatch, capsys):
    """A cache entry cut short (a full disk, a broken copy) is listed as damaged, and the next use of its map
    warns once, removes it and rebuilds it (no BadZipFile traceback, no ``cache clear`` needed)."""
    monkeypatch.setenv("COSTAWARE_CACHE_DIR", str(tmp_path / "cache"))
    good = _map(1)
    (entry,) = cache_entries()
    path = Path(entry["path"])
    path.write_bytes(path.read_bytes()[: entry["size_bytes"] // 2])
    assert main(["cache", "list"]) == 0
    assert "damaged" in capsys.readouterr().out
    toml = tmp_path / "s.toml"
    toml.write_text(_small_scenario(costmap={"source": "gp-prior", "seed": 1, "length_scale2": 5.0}).to_toml())
    assert main(["scenario", "validate", str(toml)]) == 0
    err = capsys.readouterr().err
    assert "warning" in _one_line(err) and path.name in err and "damaged" in err
    np.testing.assert_array_equal(_map(1).grid, good.grid)  # rebuilt, cached again, and loads
    assert path.stat().st_size == entry["size_bytes"]


class _SilentListener:
    """A TCP port that accepts connections and never says a word (a wrong service, a hung scheduler)."""

    def __init__(self) -> None:
        import socket

        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.address = f"tcp://127.0.0.1:{self.sock.getsockname()[1]}"
        self.conns: list = []
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while True:
            try:
                self.conns.append(self.sock.accept()[0])
            except OSError:
                return

    def close(self) -> None:
        for c in self.conns:
            c.close()
        self.sock.close()


def _within(seconds: float, fn, *args):
    """``fn(*args)``, or a failure if it has not returned after ``seconds`` (it hangs: left in a daemon thread)."""
    out: list = []

    def call() -> None:
        try:
            out.append(("ok", fn(*args)))
        except BaseException as exc:  # noqa: BLE001 - handed to the test's thread
            out.append(("raise", exc))

    worker = threading.Thread(target=call, daemon=True)
    worker.start()
    worker.join(seconds)
    if worker.is_alive():
        pytest.fail(f"still waiting after {seconds} s")
    kind, value = out[0]
    if kind == "raise":
        raise value
    return value


def test_a_cluster_that_does_not_answer(plan_file, tmp_path, monkeypatch, capsys):
    """``--scheduler`` with nothing listening, a listener that never speaks or a wrong scheme: one line naming
    the flag within the stated time, and nothing written (so the corrected run is not refused); likewise
    without dask installed."""
    pytest.importorskip("distributed", reason="dask[distributed] not installed (the bench extra)")
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        closed = f"tcp://127.0.0.1:{s.getsockname()[1]}"  # nothing listens there once closed
    monkeypatch.setenv("COSTAWARE_SCHEDULER_TIMEOUT_S", "0.5")
    tiny = str(_tiny_toml(tmp_path))
    commands = {
        "bench paper": ["bench", "paper", "--scenarios", tiny, "--planners", "b-rrt", "--runs", "1", "--trials", "1"]
        + ["--no-sim", "--no-reference"],
        "validate": ["validate", "smooth-1", "--plan", str(plan_file), "--trials", "2"],
        "bench anytime": ["bench", "anytime", "--scenarios", tiny, "--planners", "b-rrt", "--budgets", "0.5"]
        + ["--seeds", "1"],
    }
    out = tmp_path / "out"
    silent = _SilentListener()
    try:
        for what, argv in commands.items():
            for address in (closed, silent.address, "http://x"):
                assert _within(120, main, [*argv, "--scheduler", address, "--out", str(out)]) == 2
                err = _one_line(capsys.readouterr().err)
                assert f"{what} --scheduler {address}" in err and not out.exists()
                assert address == "http://x" or "no Dask scheduler answered within 0.5 s" in err
    finally:
        silent.close()
    monkeypatch.setitem(sys.modules, "distributed", None)  # not installed
    assert main([*commands["bench paper"], "--scheduler", closed, "--out", str(out)]) == 2
    assert "dask[distributed]" in _one_line(capsys.readouterr().err) and not out.exists()


# Delivers SIGINT to the process while it imports numpy (the first heavy import of every command): a Ctrl-C
# in the first half second of a command, made deterministic.
_SIGINT_AT_NUMPY = """
import os, signal, sys

class _InterruptAtNumpy:
    def find_spec(self, name, path=None, target=None):
        if name == "numpy":
            sys.meta_path.remove(self)
            os.kill(os.getpid(), signal.SIGINT)
        return None

sys.meta_path.insert(0, _InterruptAtNumpy())
"""


def test_ctrl_c_while_the_command_starts(tmp_path):
    """Ctrl-C during the imports (before ``main`` runs) gives the command's one line and exit code 130, not a
    KeyboardInterrupt traceback, run as ``python -m sim.app.cli``, ``python -m costaware`` or as the ``costaware``
    script."""
    hook = tmp_path / "hook"
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(_SIGINT_AT_NUMPY)
    script = tmp_path / "bin" / "costaware"  # what pip writes for the console entry point
    script.parent.mkdir()
    script.write_text("import sys\nfrom sim.app.cli import main\nif __name__ == '__main__':\n    sys.exit(main())\n")
    python_m_costaware = [sys.executable, "-m", "costaware", "scenario", "list"]
    for argv in ([*CLI, "scenario", "list"], python_m_costaware, [sys.executable, str(script), "scenario", "list"]):
        done = subprocess.run(argv, capture_output=True, text=True, timeout=120, env=_pythonpath(hook))
        assert (done.returncode, done.stderr) == (130, "costaware: interrupted\n"), (argv, done.stderr[-2000:])
