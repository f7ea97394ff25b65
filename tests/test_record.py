"""Rerun recordings: write one run with sim.recording.record, read it back with rerun's reader (sim.recording.logs).

Every check reads the file through ``rerun.chunk.RrdReader`` (sim.recording.logs), never trusting the writer.
Run with:  cd /work/main && /work/venv/bin/python -m pytest tests/test_record.py -q
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import math
import os
import time
from pathlib import Path

import numpy as np
import pytest

from planner.planners.base import Tree, result_from_controls
from planner.scenario import load_scenario
from sim.execution.control import wrap_angle
from sim.execution.execute import execute, plan_cost, reference_rollout
from sim.recording import logs
from sim.recording.record import (
    MAX_CE_ELITES,
    MAX_CE_SAMPLES,
    MAX_CE_STEPS,
    RecordingWriteError,
    default_recording_path,
    write_recording,
)

N_NODES = 120
N_CE = 40


class _Protocol:
    """Duck-typed stand-in for planner.protocol.ProtocolResult."""

    def __init__(self) -> None:
        self.runs = [{"start_s": 0.0, "end_s": 1.0, "success": True, "J": 40.0},
                     {"start_s": 1.0, "end_s": 2.0, "success": False, "J": None},
                     {"start_s": 2.0, "end_s": 3.0, "success": True, "J": 35.0}]
        self.best_so_far = [(1.0, 40.0), (3.0, 35.0)]


def _pursuit_controls(sc, start, target, n_max: int) -> np.ndarray:
    car = sc.car
    s = np.array(start, dtype=float)
    u = []
    for _ in range(n_max):
        bearing = math.atan2(target[1] - s[1], target[0] - s[0])
        w = float(np.clip(2.0 * wrap_angle(bearing - s[2]), -car.max_turn_rate, car.max_turn_rate))
        u.append(w)
        s = car.rollout(s, np.array([w]))[0][-1]
    return np.array(u)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    base = load_scenario("smooth-1")
    start = base.start
    u = _pursuit_controls(base, start, base.goal, 150)  # 15 s towards the goal, with a turn first
    ts, speed = base.car.ts, base.car.speed
    x, y, _, _, _ = reference_rollout(start, u, ts, speed, np.array([len(u) * ts]))
    sc = dataclasses.replace(base, goal=(float(x[0]), float(y[0])), goal_radius=0.5)  # goal at the plan end
    sc.__dict__["costmap"] = base.costmap  # same map, skip a rebuild
    rc = sc.objective.running_cost
    plan = result_from_controls("test-planner", {"n": 1}, sc, u, stats={"extensions": N_NODES})
    rng = np.random.default_rng(1)
    nodes = np.column_stack([rng.uniform(-40, 40, N_NODES), rng.uniform(-40, 40, N_NODES),
                             rng.uniform(-3, 3, N_NODES)])
    parents = np.concatenate([[-1], [rng.integers(0, i) for i in range(1, N_NODES)]])
    edges = [np.zeros((0, 3))] + [np.linspace(nodes[parents[i]], nodes[i], 11) for i in range(1, N_NODES)]
    plan.tree = Tree(nodes, parents, edges)
    plan.extras = {"ce_samples": [{"step": 3 * i, "samples": rng.normal(size=(50, 80, 2)).cumsum(1),
                                   "elites": rng.normal(size=(12, 80, 2)).cumsum(1)} for i in range(N_CE)]}
    sim = execute(sc.world, rc, start, u, ts, speed, goal=sc.goal, goal_radius=sc.goal_radius)
    assert sim.reached_goal and not sim.collided
    summary = {"scenario": sc.name, "success": True, "J_sim": sim.cost, "J_plan": plan.cost,
               "max_position_error_m": sim.max_position_error_m, "rms_position_error_m": sim.rms_position_error_m,
               "tracking": {"final_position_error_m": sim.final_position_error_m}}
    path = tmp_path_factory.mktemp("rec") / "run.rrd"
    t0 = time.perf_counter()
    out = write_recording(path, sc, plan=plan, protocol=_Protocol(), sim=sim, summary=summary, running_cost=rc,
                          params={"planner": "test-planner", "seed": 7, "mode": "closed"}, reference=plan)
    write_s = time.perf_counter() - t0
    return {"path": out, "sc": sc, "plan": plan, "sim": sim, "summary": summary, "rc": rc, "write_s": write_s,
            "store": logs.open_store(out), "u": u}


EXPECTED = [
    "/info/meta", "/info/scenario", "/info/planner", "/info/params", "/info/robot", "/info/summary",
    "/info/costmap_legend", "/world", "/world/costmap", "/world/workspace", "/world/obstacles/circles",
    "/world/obstacles/zones", "/world/start", "/world/goal", "/world/plan/tree/edges", "/world/plan/tree/nodes",
    "/world/plan/ce/samples", "/world/plan/ce/elites", "/world/plan/path", "/world/reference/test-planner/path",
    "/world/robot", "/world/robot/geometry/boxes", "/world/robot/geometry/wheels",
    "/world/robot/geometry/casters", "/world/sim/trail", "/world/sim/reference", "/world/sim/path",
    "/plan/protocol/best_cost", "/plan/protocol/run_cost", "/plan/protocol/run_success",
    "/sim/tracking/position_error_m", "/sim/tracking/heading_error_rad", "/sim/tracking/cross_track_error_m",
    "/sim/wheels/cmd/left", "/sim/wheels/cmd/right", "/sim/wheels/meas/left", "/sim/wheels/meas/right",
    "/sim/wheels/saturated", "/sim/cost/running", "/sim/cost/J_sim", "/sim/cost/J_plan", "/summary/J_sim",
]


def test_expected_entities_and_timelines(run):
    info = logs.show_recording(run["path"])
    names = {e["entity"] for e in info["entities"]}
    assert not set(EXPECTED) - names
    assert set(info["timelines"]) == {"plan_step", "plan_time", "sim_time"}
    assert info["timelines"]["sim_time"][1] == pytest.approx(run["sim"].time_s[-1], abs=1e-9)
    assert info["meta"]["scenario"] == "smooth-1" and info["meta"]["seed"] == 7
    assert info["meta"]["result"] == "success" and info["summary"] == run["summary"]
    assert "[workspace]" in logs.read_text(run["store"], "/info/scenario")
    assert info["blueprint"] is True


def test_file_size_and_write_time(run):
    size = run["path"].stat().st_size
    print(f"\nrecording {size / 1e6:.2f} MB, written in {run['write_s'] * 1e3:.0f} ms, "
          f"sim wall {run['sim'].wall_time_s * 1e3:.0f} ms for {run['sim'].sim_time_s:.1f} s simulated")
    assert size < 20e6
    assert not [p for p in run["path"].parent.iterdir() if p.name.endswith(".part")]


def test_costmap_dimensions_and_value_range(run):
    cmap = run["sc"].costmap
    g = logs.read_grid_map(run["store"])
    assert (g["height"], g["width"]) == cmap.grid.shape == g["data"].shape
    assert g["cell_size"] == pytest.approx(cmap.hx, rel=1e-6)
    assert g["translation"][:2] == pytest.approx([cmap.extent[0] - cmap.hx / 2, cmap.extent[2] - cmap.hy / 2],
                                                 abs=1e-5)
    av = logs.read_any_values(run["store"], "/world/costmap")
    assert (av["value_min"], av["value_max"]) == cmap.value_range
    assert (av["nx"], av["ny"]) == (cmap.nx, cmap.ny)
    assert av["extent"] == pytest.approx(list(cmap.extent))
    lo, hi = cmap.value_range
    decoded = lo + g["data"].astype(float) / 255.0 * (hi - lo)
    assert np.max(np.abs(decoded - cmap.grid)) <= 0.5 / 255 * (hi - lo) + 1e-12


def test_pose_series_one_row_per_tick(run):
    sim = run["sim"]
    t, trans, yaw = logs.read_transforms(run["store"], "/world/robot")
    assert len(t) == len(sim.time_s)
    np.testing.assert_allclose(t, sim.time_s, atol=1e-9)
    np.testing.assert_allclose(trans[:, :2], sim.pose[:, :2], atol=1e-4)  # float32 in the file
    np.testing.assert_allclose(wrap_angle(yaw - sim.pose[:, 2]), 0.0, atol=1e-6)
    tp, pts = logs.read_points(run["store"], "/world/sim/trail")
    assert len(tp) == len(sim.time_s)


def test_tracking_error_recomputed_from_logged_poses(run):
    store, summary = run["store"], run["summary"]
    t, chassis, yaw = logs.read_transforms(store, "/world/robot")
    t_ref, ref, yaw_ref = logs.read_transforms(store, "/world/sim/reference")
    np.testing.assert_array_equal(t, t_ref)
    err = np.hypot(chassis[:, 0] - ref[:, 0], chassis[:, 1] - ref[:, 1])
    t_e, logged = logs.read_scalars(store, "/sim/tracking/position_error_m")
    np.testing.assert_array_equal(t_e, t)
    np.testing.assert_allclose(err, logged, atol=2e-5)
    assert err.max() == pytest.approx(summary["max_position_error_m"], abs=2e-5)
    assert np.sqrt(np.mean(err**2)) == pytest.approx(summary["rms_position_error_m"], abs=2e-5)
    assert logged.max() == pytest.approx(summary["max_position_error_m"], rel=1e-12)
    _, head = logs.read_scalars(store, "/sim/tracking/heading_error_rad")
    np.testing.assert_allclose(wrap_angle(yaw - yaw_ref), head, atol=1e-5)


def test_costs_in_file_equal_summary(run):
    store, sim = run["store"], run["sim"]
    t, j_sim = logs.read_scalars(store, "/sim/cost/J_sim")
    assert j_sim[-1] == pytest.approx(run["summary"]["J_sim"], rel=1e-9) == sim.cost
    assert np.all(np.diff(j_sim) >= 0) and j_sim[0] == 0.0
    _, s = logs.read_scalars(store, "/summary/J_sim")
    assert s[-1] == pytest.approx(sim.cost, rel=1e-9)
    _, running = logs.read_scalars(store, "/sim/cost/running")
    _, trail = logs.read_points(store, "/world/sim/trail")
    np.testing.assert_allclose(running, run["rc"](np.array([p[0, :2] for p in trail])), atol=1e-4)
    _, j_plan = logs.read_scalars(store, "/sim/cost/J_plan")
    sc = run["sc"]
    expect, _ = plan_cost(run["rc"], sc.start, run["u"], sc.car.ts, sc.car.speed, goal=sc.goal,
                          goal_radius=sc.goal_radius)
    assert j_plan[-1] == pytest.approx(expect, rel=2e-3)  # 10 ms ticks vs the 1 ms reference integral


def test_tree_ce_and_protocol(run):
    store = run["store"]
    t, strips = logs.read_line_strips(store, "/world/plan/tree/edges", "plan_step")
    np.testing.assert_array_equal(t, np.arange(1, N_NODES))
    assert strips[0][0].shape == (11, 3)
    np.testing.assert_allclose(strips[-1][0][-1, :2], run["plan"].tree.nodes[-1, :2], atol=1e-4)
    tn, _ = logs.read_points(store, "/world/plan/tree/nodes", "plan_step")
    assert len(tn) == N_NODES
    tc, ce = logs.read_line_strips(store, "/world/plan/ce/samples", "plan_step")
    assert len(tc) == min(N_CE, MAX_CE_STEPS) and set(tc) <= {3 * i for i in range(N_CE)}
    assert all(len(row) == MAX_CE_SAMPLES for row in ce) and len(ce[0][0]) <= 80
    _, el = logs.read_line_strips(store, "/world/plan/ce/elites", "plan_step")
    assert all(len(row) == MAX_CE_ELITES for row in el)
    tb, best = logs.read_scalars(store, "/plan/protocol/best_cost", "plan_time")
    np.testing.assert_allclose(tb, [1.0, 3.0])
    np.testing.assert_allclose(best, [40.0, 35.0])
    _, ok = logs.read_scalars(store, "/plan/protocol/run_success", "plan_time")
    np.testing.assert_array_equal(ok, [1.0, 0.0, 1.0])
    _, path = logs.read_line_strips(store, "/world/plan/path")
    np.testing.assert_allclose(path[-1][0][:, :2], run["plan"].states[:, :2], atol=1e-4)


def test_list_and_show_text(run, tmp_path):
    rows = logs.list_recordings(run["path"].parent)
    row = next(r for r in rows if r["file"] == run["path"].name)
    assert (row["scenario"], row["planner"], row["seed"], row["result"]) == ("smooth-1", "test-planner", 7,
                                                                             "success")
    assert row["error"] is None and row["size_bytes"] == run["path"].stat().st_size
    assert "smooth-1" in logs.format_list(rows)
    text = logs.format_show(logs.show_recording(run["path"]))
    assert "/sim/cost/J_sim" in text and "sim_time" in text


def test_truncated_or_foreign_file_is_a_one_line_error(run, tmp_path):
    data = run["path"].read_bytes()
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(data[: len(data) // 2])
    junk = tmp_path / "junk.rrd"
    junk.write_text("not a recording\n")
    empty = tmp_path / "empty.rrd"
    empty.write_bytes(b"")
    for bad in (cut, junk, empty, tmp_path / "missing.rrd"):
        with pytest.raises(logs.RecordingReadError) as exc:
            logs.show_recording(bad)
        assert isinstance(exc.value, ValueError)
        assert "\n" not in str(exc.value) and str(bad) in str(exc.value)
    rows = logs.list_recordings(tmp_path)
    assert {r["file"] for r in rows if r["error"]} == {"cut.rrd", "junk.rrd", "empty.rrd"}
    with pytest.raises(logs.RecordingReadError):
        logs.list_recordings(tmp_path / "nope")


def test_failed_write_leaves_no_file(run, tmp_path, monkeypatch):
    sc = run["sc"]
    with pytest.raises(RecordingWriteError, match="does not exist"):
        write_recording(tmp_path / "no" / "x.rrd", sc)
    target = tmp_path / "x.rrd"
    import sim.recording.record as record

    def boom(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(record, "_log_sim", boom)
    with pytest.raises(KeyboardInterrupt):
        write_recording(target, sc, sim=run["sim"], running_cost=run["rc"])
    assert list(tmp_path.iterdir()) == []
    if os.geteuid() != 0:  # root ignores permissions
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o500)
        with pytest.raises(RecordingWriteError):
            write_recording(ro / "x.rrd", sc)
        assert list(ro.iterdir()) == []


def test_plan_only_recording(run, tmp_path):
    out = write_recording(tmp_path / "plan.rrd", run["sc"], plan=run["plan"], params={"planner": "p", "seed": 0})
    info = logs.show_recording(out)
    names = {e["entity"] for e in info["entities"]}
    assert "/world/plan/tree/edges" in names and "/world/robot" not in names
    assert info["meta"]["has_sim"] is False


def test_default_recording_path():
    now = dt.datetime(2025, 1, 2, 3, 4, 5, 678901, tzinfo=dt.UTC)
    p = default_recording_path("paper-1", "ce-rrt", 3, "logs", now=now, suffix="a1b2c3")
    assert p == Path("logs/paper-1__ce-rrt__seed3__20250102T030405.678901Z-a1b2c3.rrd")
    assert logs._meta_from_name(p) == {"scenario": "paper-1", "planner": "ce-rrt", "seed": 3,
                                       "created_utc": "20250102T030405.678901Z"}
    assert default_recording_path("paper-1", "ce-rrt", 3, now=now) != default_recording_path("paper-1", "ce-rrt", 3,
                                                                                               now=now)
