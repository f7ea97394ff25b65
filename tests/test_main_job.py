"""The README's main job (`costaware sim` on the default scenario) and `sim --all`, read back from the
recordings with rerun's own reader."""

from __future__ import annotations

import json

import numpy as np
import pytest

from planner.model.scenario import DEFAULT_SCENARIO, scenario_sets
from sim.app.cli import main
from sim.recording import logs


@pytest.fixture(scope="module")
def main_job(tmp_path_factory):
    folder = tmp_path_factory.mktemp("logs")
    import contextlib
    import io

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["sim", "--logs-dir", str(folder), "--json"])  # exactly the README's job, as JSON
    assert code == 0
    summary = json.loads(out.getvalue())
    return folder, summary


def test_main_job_summary(main_job):
    _, s = main_job
    assert s["scenario"] == DEFAULT_SCENARIO and s["mode"] == "closed"
    assert s["reached_goal"] and not s["collided"]
    # default sensing (EKF, 20 ms latency), measured over 20 sensing seeds: max error <= 0.0371 m, RMS <= 0.0103 m,
    # |J_rel_diff| <= 2.4e-4 (ideal sensing: 0.0022 / 0.0013 m, 1.1e-4)
    assert s["sensing"] == "ekf" and s["max_estimation_error_m"] > 0
    assert s["max_position_error_m"] <= 0.05 and s["rms_position_error_m"] <= 0.02
    assert abs(s["J_rel_diff"]) <= 0.02


def test_main_job_recording_reads_back(main_job):
    folder, s = main_job
    files = list(folder.glob("*.rrd"))
    assert [str(f) for f in files] == [s["recording"]]
    assert files[0].name.startswith(f"{DEFAULT_SCENARIO}__{s['planner']}__seed{s['seed']}__")
    store = logs.open_store(files[0])
    info = logs.show_recording(files[0])
    names = {e["entity"] for e in info["entities"]}
    for entity in (
        "/world/costmap",
        "/world/obstacles/zones",
        "/world/plan/path",
        "/world/robot",
        "/world/sim/reference",
        "/sim/tracking/position_error_m",
        "/sim/cost/J_sim",
    ):
        assert entity in names, entity
    if s["planner"] not in ("lattice-astar", "lattice-astar-refined", "geodesic-refined"):  # no tree kept
        assert "/world/plan/tree/edges" in names
    recorded = info["summary"]
    for key, value in recorded.items():
        assert s[key] == value, key
    # the pose series has one row per 100 Hz control tick, until the goal was entered
    t, chassis, _ = logs.read_transforms(store, "/world/robot")
    assert (
        len(t) == int(np.floor(s["sim_time_s"] * s["control_rate_hz"] + 1e-6)) + 1
        or len(t) == int(np.ceil(s["sim_time_s"] * s["control_rate_hz"] - 1e-6)) + 1
    )
    _, ref, _ = logs.read_transforms(store, "/world/sim/reference")
    err = np.hypot(*(chassis[:, :2] - ref[:, :2]).T)
    assert err.max() == pytest.approx(s["max_position_error_m"], abs=2e-5)
    assert np.sqrt(np.mean(err**2)) == pytest.approx(s["rms_position_error_m"], abs=2e-5)
    _, j_sim = logs.read_scalars(store, "/sim/cost/J_sim")
    assert j_sim[-1] == pytest.approx(s["J_sim"], rel=1e-9)
    assert files[0].stat().st_size < 20e6


def test_sim_all_runs_a_set(tmp_path, capsys):
    capsys.readouterr()
    assert main(["sim", "--all", "--set", "smooth", "--runs", "1", "--seed", "0", "--logs-dir", str(tmp_path)]) == 0
    table = capsys.readouterr().out
    for name in scenario_sets()["smooth"]:
        assert name in table
    assert len(list(tmp_path.glob("*.rrd"))) == len(scenario_sets()["smooth"])
    assert main(["logs", "list", str(tmp_path), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert sorted(r["scenario"] for r in rows) == sorted(scenario_sets()["smooth"])
    assert all(r["result"] == "success" for r in rows)
