"""Progress: the library counts into the reporter the caller installs and shows nothing without one; a
forked map build's counts reach the parent; validation counts each stage's simulations; and the command's
bars (tqdm, with rate, elapsed time and ETA) are drawn on a terminal's stderr only, never with --json,
--quiet, or when stderr is a pipe."""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

from planner.model.result import result_from_controls
from planner.model.scenario import load_scenario
from planner.planfile import plan_to_json
from planner.util import progress
from planner.util.interruptible import call_interruptibly
from sim.app.progress import TerminalReporter, wanted

ROOT = Path(__file__).resolve().parents[1]
SHORT = ROOT / "examples" / "short.toml"
ETA = re.compile(r"\[\d\d:\d\d<\d\d:\d\d")  # tqdm's "[elapsed<remaining"
RATE = re.compile(r"\d+\.\d\d (?:\w+/s|s/\w+)")  # "2.41 trials/s" or "1.10 s/stages"


class Recorder:
    """A reporter that keeps, per task opened, its description, total, unit and count."""

    def __init__(self) -> None:
        self.tasks: list[dict] = []
        self.notes: list[str] = []

    @contextlib.contextmanager
    def __call__(self, description, total, unit):
        entry = {"description": description, "total": total, "unit": unit, "count": 0, "status": None}
        self.tasks.append(entry)

        class T:
            def update(self, n=1):
                entry["count"] += n

            def describe(self, text):
                entry["status"] = text

        yield T()
        entry["closed"] = True

    def note(self, text):
        self.notes.append(text)


def test_work_reports_to_the_installed_reporter_and_to_nobody_without_one():
    with progress.task("x", 3) as t:  # no reporter: counts nothing, fails nothing
        t.update()
        t.describe("ignored")
    progress.note("ignored")
    rec = Recorder()
    with progress.reporting(rec):
        with progress.task("outer", 2, "tasks") as t:
            t.update(2)
            progress.note("done")
        with progress.reporting(None):  # a block that reports to nobody
            with progress.task("hidden", 1) as t:
                t.update()
    assert progress.current_reporter() is None
    assert rec.tasks == [
        {"description": "outer", "total": 2, "unit": "tasks", "count": 2, "status": None, "closed": True}
    ]
    assert rec.notes == ["done"]


def _counting_work(n: int) -> int:
    with progress.task("child work", n, "steps") as t:
        for i in range(n):
            t.update()
            t.describe(f"step {i}")
    progress.note("child done")
    return 7 * n


def test_a_forked_computation_reports_its_counts_to_the_parent():
    rec = Recorder()
    with progress.reporting(rec):
        assert call_interruptibly(_counting_work, 5) == 35
    assert rec.tasks == [
        {"description": "child work", "total": 5, "unit": "steps", "count": 5, "status": "step 4", "closed": True}
    ]
    assert rec.notes == ["child done"]
    assert call_interruptibly(_counting_work, 2) == 14  # without a reporter the child sends none


def _pty_file():
    master, slave = os.openpty()
    return master, os.fdopen(slave, "w")


def _drain(fd: int) -> str:
    os.set_blocking(fd, False)
    chunks = []
    with contextlib.suppress(BlockingIOError, OSError):
        while chunk := os.read(fd, 65536):
            chunks.append(chunk)
    return b"".join(chunks).decode(errors="replace")


def test_bars_on_a_terminal_show_count_rate_elapsed_and_eta(monkeypatch):
    monkeypatch.setenv("TQDM_DELAY", "0")  # draw from the start and at every count, whatever the machine's speed
    monkeypatch.setenv("TQDM_MININTERVAL", "0")
    master, term = _pty_file()
    try:
        with progress.reporting(TerminalReporter(term)):
            with progress.task("campaign", 3, "trials") as t:
                for _ in range(3):
                    with progress.task("cost map: SKI solve", None, "iterations") as inner:
                        inner.update(4)
                    t.update()
                    progress.note("a result line")
        term.flush()
        text = _drain(master)
    finally:
        term.close()
        os.close(master)
    assert "campaign: 100%" in text and "3/3" in text and ETA.search(text) and RATE.search(text), text
    assert "cost map: SKI solve: 4 iterations" in text and "a result line" in text


def test_progress_is_wanted_on_a_terminal_only_and_not_with_json_or_quiet():
    import argparse

    master, term = _pty_file()
    try:
        plain = argparse.Namespace()
        assert wanted(plain, term)
        assert not wanted(argparse.Namespace(json=True), term)
        assert not wanted(argparse.Namespace(quiet=True), term)
        assert not wanted(plain, io.StringIO())
    finally:
        term.close()
        os.close(master)


def test_validation_counts_every_stage(tmp_path):
    from sim.validation.validate import validate

    sc = load_scenario(str(SHORT))
    plan = result_from_controls("straight", {}, sc, np.zeros(20), stats={})  # 4 m straight: quick runs
    rec = Recorder()
    with progress.reporting(rec):
        v = validate(
            sc,
            plan,
            trials=2,
            vary={"payload_kg": "0:5"},
            seed=1,
            workers=1,
            falsify="max_error_m",
            confirm_runs=1,
            margin="payload_kg",
            margin_steps=1,
        )
    stages = {t["description"]: t for t in rec.tasks}
    assert list(stages) == ["Monte Carlo", "falsify max_error_m", "confirm worst conditions", "margin payload_kg"]
    assert stages["Monte Carlo"]["count"] == stages["Monte Carlo"]["total"] == 2
    assert stages["falsify max_error_m"]["count"] == v.falsification["simulations"] == 2
    assert stages["confirm worst conditions"]["count"] == stages["confirm worst conditions"]["total"] == 2
    margin = stages["margin payload_kg"]
    assert margin["count"] == 2 * len(v.margin["points"]) <= margin["total"] == 3 * 2
    assert all(t.get("closed") for t in rec.tasks)


# ------------------------------------------------------------------------------------------- the command
def _run(args: list[str], terminal: bool) -> tuple[int, str, str]:
    """``costaware ARGS`` in a subprocess, stderr a pseudo-terminal (or a pipe): (code, stdout, stderr)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), TQDM_DELAY="0", COLUMNS="100")
    cmd = [sys.executable, "-m", "sim.app.cli", *args]
    if not terminal:
        p = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
        return p.returncode, p.stdout, p.stderr
    master, slave = os.openpty()
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=slave, env=env)
    os.close(slave)
    chunks = []
    with contextlib.suppress(OSError):  # EIO once the child has closed the terminal
        while chunk := os.read(master, 65536):
            chunks.append(chunk)
    out = proc.stdout.read().decode()
    proc.wait(timeout=300)
    os.close(master)
    return proc.returncode, out, b"".join(chunks).decode(errors="replace")


def test_reference_shows_its_stages_on_a_terminal_only():
    code, out, err = _run(["reference", str(SHORT), "--heading", "0.4,0.2"], terminal=True)
    assert code == 0 and "lower bound" in out and "heading-aware" in out
    assert "reference: 100%" in err and "4/4" in err and ETA.search(err) and RATE.search(err), err
    assert "reference:" not in out  # the bars go to stderr, the results to stdout
    for args, terminal in (
        (["reference", str(SHORT), "--json", "--no-heading"], True),
        (["reference", str(SHORT), "--no-heading"], False),
    ):
        code, out, err = _run(args, terminal)
        assert code == 0 and "%|" not in err and "stages" not in err, (args, terminal, err)
        assert out.strip()


def test_validate_shows_the_monte_carlo_trials_on_a_terminal(tmp_path):
    sc = load_scenario(str(SHORT))
    plan = result_from_controls("straight", {}, sc, np.zeros(20), stats={})
    plan_file = tmp_path / "plan.json"
    plan_file.write_text(json.dumps(plan_to_json(sc, plan, 0)))
    args = ["validate", str(SHORT), "--plan", str(plan_file), "--trials", "2", "--workers", "1"]
    code, out, err = _run([*args, "--out", str(tmp_path / "a")], terminal=True)
    assert code == 0 and "2 trials" in out
    assert "Monte Carlo: 100%" in err and "2/2" in err and ETA.search(err) and "trials/s" in err, err
    code, out, err = _run([*args, "--out", str(tmp_path / "b"), "--quiet"], terminal=True)
    assert code == 0 and "2 trials" in out and "Monte Carlo" not in err, err


def test_report_only_refuses_quiet(tmp_path, capsys):
    from sim.app.cli.main import main

    assert main(["bench", "anytime", "--report-only", "--out", str(tmp_path), "--quiet"]) == 2
    assert "--report-only and --quiet are exclusive" in capsys.readouterr().err
