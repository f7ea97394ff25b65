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
from recording_helpers import three_run_protocol

from planner.model.result import Tree, result_from_controls
from planner.model.scenario import load_scenario
from sim.app.cli import main
from sim.execution.control import wrap_angle
from sim.execution.execute import execute, plan_cost, reference_rollout
from sim.recording import logs
from sim.recording.record import FORMAT_VERSION, RecordingWriteError, default_recording_path, write_recording
from sim.recording.scene import MAX_MAP_CELLS, nice_ticks
from sim.recording.summary import summary_markdown
from sim.recording.timelines import MAX_CE_ELITES, MAX_CE_SAMPLES, MAX_CE_STEPS

N_NODES = 120
N_CE = 40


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
    nodes = np.column_stack([rng.uniform(-40, 40, N_NODES), rng.uniform(-40, 40, N_NODES), rng.uniform(-3, 3, N_NODES)])
    parents = np.concatenate([[-1], [rng.integers(0, i) for i in range(1, N_NODES)]])
    edges = [np.zeros((0, 3))] + [np.linspace(nodes[parents[i]], nodes[i], 11) for i in range(1, N_NODES)]
    plan.tree = Tree(nodes, parents, edges)
    plan.extras = {
        "ce_samples": [
            {
                "step": 3 * i,
                "samples": rng.normal(size=(50, 80, 2)).cumsum(1),
                "elites": rng.normal(size=(12, 80, 2)).cumsum(1),
            }
            for i in range(N_CE)
        ]
    }
    sim = execute(sc.world, rc, start, u, ts, speed, goal=sc.goal, goal_radius=sc.goal_radius)
    assert sim.reached_goal and not sim.collided
    summary = {
        "scenario": sc.name,
        "success": True,
        "J_sim": sim.cost,
        "J_plan": plan.cost,
        "max_position_error_m": sim.max_position_error_m,
        "rms_position_error_m": sim.rms_position_error_m,
        "tracking": {"final_position_error_m": sim.final_position_error_m},
    }
    path = tmp_path_factory.mktemp("rec") / "run.rrd"
    t0 = time.perf_counter()
    out = write_recording(
        path,
        sc,
        plan=plan,
        protocol=three_run_protocol(plan),
        sim=sim,
        summary=summary,
        running_cost=rc,
        params={"planner": "test-planner", "seed": 7, "mode": "closed"},
        reference=plan,
    )
    write_s = time.perf_counter() - t0
    return {
        "path": out,
        "sc": sc,
        "plan": plan,
        "sim": sim,
        "summary": summary,
        "rc": rc,
        "write_s": write_s,
        "store": logs.open_store(out),
        "u": u,
    }


EXPECTED = [
    "/info/meta",
    "/info/scenario",
    "/info/planner",
    "/info/params",
    "/info/robot",
    "/info/summary",
    "/info/summary_text",
    "/info/legend",
    "/world",
    "/world/costmap",
    "/world/hover_plane",
    "/world/legend/colorbar",
    "/world/legend/colorbar_ticks",
    "/world/legend/axes",
    "/world/workspace",
    "/world/obstacles/circles",
    "/world/obstacles/zones",
    "/world/start",
    "/world/goal",
    "/world/labels",
    "/world/plan/tree/edges",
    "/world/plan/tree/nodes",
    "/world/plan/ce/samples",
    "/world/plan/ce/elites",
    "/world/plan/path",
    "/world/reference/test-planner/path",
    "/world/robot",
    "/world/robot/geometry/boxes",
    "/world/robot/geometry/wheels",
    "/world/robot/geometry/casters",
    "/world/robot/geometry/footprint",
    "/world/robot/marker",
    "/world/sim/trail",
    "/world/sim/reference",
    "/world/sim/path",
    "/plan/protocol/best_cost",
    "/plan/protocol/run_cost",
    "/plan/protocol/run_success",
    "/sim/tracking/position_error_m",
    "/sim/tracking/heading_error_rad",
    "/sim/tracking/cross_track_error_m",
    "/sim/wheels/cmd",
    "/sim/wheels/meas",
    "/sim/wheels/saturated",
    "/sim/cost/running",
    "/sim/cost/J_sim",
    "/sim/cost/J_plan",
    "/summary",
]


def test_expected_entities_and_timelines(run):
    info = logs.show_recording(run["path"])
    names = {e["entity"] for e in info["entities"]}
    assert not set(EXPECTED) - names
    assert set(info["timelines"]) == {"plan_step", "plan_time", "sim_time"}
    assert info["timelines"]["sim_time"][1] == pytest.approx(run["sim"].time_s[-1], abs=1e-9)
    assert info["meta"]["scenario"] == "smooth-1" and info["meta"]["seed"] == 7
    assert info["meta"]["format_version"] == FORMAT_VERSION == 2
    assert info["meta"]["result"] == "success" and info["summary"] == run["summary"]
    assert "[workspace]" in logs.read_text(run["store"], "/info/scenario")
    assert info["blueprint"] is True


def test_file_size_and_write_time(run):
    size = run["path"].stat().st_size
    print(
        f"\nrecording {size / 1e6:.2f} MB, written in {run['write_s'] * 1e3:.0f} ms, "
        f"sim wall {run['sim'].wall_time_s * 1e3:.0f} ms for {run['sim'].sim_time_s:.1f} s simulated"
    )
    assert size < 20e6
    assert not [p for p in run["path"].parent.iterdir() if p.name.endswith(".part")]


def test_costmap_dimensions_and_value_range(run):
    cmap = run["sc"].costmap  # 901 x 901 nodes at 0.1 m: shown as every 2nd node (at most MAX_MAP_CELLS a side)
    g = logs.read_grid_map(run["store"])
    assert cmap.grid.shape == (901, 901) and (g["height"], g["width"]) == g["data"].shape == (451, 451)
    assert max(g["data"].shape) <= MAX_MAP_CELLS and g["data"].dtype == np.float32
    assert g["cell_size"] == pytest.approx(2 * cmap.hx, rel=1e-6)
    h = g["cell_size"]
    assert g["translation"][:2] == pytest.approx([cmap.extent[0] - h / 2, cmap.extent[2] - h / 2], abs=1e-5)
    av = logs.read_any_values(run["store"], "/world/costmap")
    assert (av["value_min"], av["value_max"]) == cmap.value_range
    assert (av["nx"], av["ny"]) == (451, 451) and av["hx"] == pytest.approx(h)
    assert av["extent"] == pytest.approx(list(cmap.extent))
    # the viewer draws data row 0 at the top: the rows are stored top-down, as C_map itself (it lies in [0, 1])
    assert av["rows"] == "top_down" and av["display"] == "raw"
    np.testing.assert_allclose(g["data"][::-1], cmap.grid[::2, ::2], atol=1e-6)
    assert g["data"][0, 0] == pytest.approx(cmap.grid[-1, 0], abs=1e-6)  # top-left cell: x_min, y_max
    decoded = logs.read_costmap(run["store"])
    np.testing.assert_allclose(decoded["grid"], cmap.grid[::2, ::2], atol=1e-6)
    assert decoded["extent"] == pytest.approx(cmap.extent) and decoded["hx"] == pytest.approx(h)


def test_costmap_that_does_not_subsample_is_resampled(run, tmp_path):
    from planner.maps.costmap import CostMap

    sc = run["sc"]
    odd = dataclasses.replace(sc)  # 1000 x 700 nodes over 90 m x 63 m: no whole stride fits, cells not square
    xs, ys = np.linspace(-45, 45, 1000), np.linspace(-45, 18, 700)
    gx, gy = np.meshgrid(xs, ys)
    odd.__dict__["costmap"] = CostMap(0.5 + 0.5 * np.sin(gx / 7.0) * np.cos(gy / 5.0), (-45.0, 45.0, -45.0, 18.0))
    out = write_recording(tmp_path / "odd.rrd", odd)
    got = logs.read_costmap(out)
    assert max(got["grid"].shape) <= MAX_MAP_CELLS and got["hx"] == pytest.approx(got["hy"], rel=1e-2)
    ny, nx = got["grid"].shape
    px, py = np.meshgrid(np.linspace(-45, 45, nx), np.linspace(-45, 18, ny))
    np.testing.assert_allclose(got["grid"], odd.costmap.values_xy(px, py), atol=1e-6)  # C_map at the cells


def test_costmap_outside_unit_range_is_normalised_for_display(run, tmp_path):
    sc = run["sc"]
    scaled = dataclasses.replace(sc)
    scaled.__dict__["costmap"] = type(sc.costmap)(3.0 * sc.costmap.grid + 1.0, sc.costmap.extent)
    out = write_recording(tmp_path / "scaled.rrd", scaled)
    g = logs.read_grid_map(out)
    assert logs.read_any_values(out, "/world/costmap")["display"] == "normalised"
    assert 0.0 <= float(g["data"].min()) < 1e-3 and 0.999 < float(g["data"].max()) <= 1.0  # every 2nd node
    np.testing.assert_allclose(logs.read_costmap(out)["grid"], scaled.costmap.grid[::2, ::2], rtol=1e-6)


def test_pose_series_one_row_per_tick(run):
    sim = run["sim"]
    t, trans, yaw = logs.read_transforms(run["store"], "/world/robot")
    assert len(t) == len(sim.time_s)
    np.testing.assert_allclose(t, sim.time_s, atol=1e-9)
    np.testing.assert_allclose(trans[:, :2], sim.pose[:, :2], atol=1e-4)  # float32 in the file
    np.testing.assert_allclose(wrap_angle(yaw - sim.pose[:, 2]), 0.0, atol=1e-6)
    tp, pts = logs.read_points(run["store"], "/world/sim/trail")  # 20 Hz and the last tick
    np.testing.assert_allclose(
        tp, np.append(sim.time_s[::5], sim.time_s[-1]) if (len(sim.time_s) - 1) % 5 else sim.time_s[::5], atol=1e-9
    )
    np.testing.assert_allclose(pts[-1][0, :2], sim.pose[-1, :2], atol=1e-4)
    tw, cmd = logs.read_scalars(run["store"], "/sim/wheels/cmd")
    np.testing.assert_array_equal(tw, t)
    np.testing.assert_allclose(cmd[:-1], sim.wheel_cmd_rad_s[:-1], atol=1e-12)  # columns left, right
    assert np.all(np.isnan(cmd[-1]))  # no command after the last tick
    _, meas = logs.read_scalars(run["store"], "/sim/wheels/meas")
    np.testing.assert_allclose(meas, sim.wheel_meas_rad_s, atol=1e-12)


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
    numbers = logs.read_any_values(store, "/summary")
    assert numbers["J_sim"] == pytest.approx(sim.cost, rel=1e-9)
    assert numbers["tracking.final_position_error_m"] == pytest.approx(sim.final_position_error_m, rel=1e-9)
    assert numbers["success"] == 1.0
    t_run, running = logs.read_scalars(store, "/sim/cost/running")  # 20 Hz and the last tick
    np.testing.assert_allclose(t_run, t)
    assert t_run[-1] == pytest.approx(sim.time_s[-1]) and np.allclose(np.diff(t_run)[:-1], 0.05)
    t_pose, chassis, _ = logs.read_transforms(store, "/world/robot")
    at = np.searchsorted(t_pose, t_run - 1e-9)
    np.testing.assert_allclose(running, run["rc"](chassis[at, :2]), atol=1e-4)
    _, j_plan = logs.read_scalars(store, "/sim/cost/J_plan")
    sc = run["sc"]
    expect, _ = plan_cost(
        run["rc"], sc.start, run["u"], sc.car.ts, sc.car.speed, goal=sc.goal, goal_radius=sc.goal_radius
    )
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
    np.testing.assert_allclose(tb, [1.0, 3.0, 3.5])  # each improvement, then held to the protocol's end
    np.testing.assert_allclose(best, [40.0, 35.0, 35.0])
    t_ok, ok = logs.read_scalars(store, "/plan/protocol/run_success", "plan_time")
    np.testing.assert_allclose(t_ok, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(ok, [1.0, 0.0, 1.0])
    t_j, j = logs.read_scalars(store, "/plan/protocol/run_cost", "plan_time")  # successful runs only
    np.testing.assert_allclose(t_j, [1.0, 3.0])
    np.testing.assert_allclose(j, [40.0, 35.0])
    _, path = logs.read_line_strips(store, "/world/plan/path")
    np.testing.assert_allclose(path[-1][0][:, :2], run["plan"].states[:, :2], atol=1e-4)


def test_list_and_show_text(run, tmp_path):
    rows = logs.list_recordings(run["path"].parent)
    row = next(r for r in rows if r["file"] == run["path"].name)
    assert (row["scenario"], row["planner"], row["seed"], row["result"]) == ("smooth-1", "test-planner", 7, "success")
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

    monkeypatch.setattr(record, "log_sim", boom)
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
    assert "/world/plan/tree/edges" in names
    assert not [n for n in names if n.startswith(("/world/robot", "/world/sim", "/sim/"))]  # no robot without a sim
    assert info["meta"]["has_sim"] is False
    path = next(e for e in info["entities"] if e["entity"] == "/world/plan/path")
    assert set(path["timelines"]) == {"plan_step"} and path["timelines"]["plan_step"] == [N_NODES - 1] * 2


def test_robot_and_final_paths_exist_only_where_they_happened(run):
    """No robot on the planning timelines (it has no pose there), no final path before the planner found it."""
    ents = {e["entity"]: e for e in logs.show_recording(run["path"])["entities"]}
    robot = [n for n in ents if n.startswith("/world/robot") or n.startswith("/world/sim/")]
    assert len(robot) >= 8
    geometry = ("positions", "strips", "translation", "centers", "vectors", "half_sizes")
    for name in robot:
        assert set(ents[name]["timelines"]) == {"sim_time"}, name
        for comp in ents[name]["components"]:
            if comp.split(":")[-1] in geometry:  # static rows may only style it (colours, radii)
                every, on_sim = (logs.read_component(run["store"], name, comp, tl)[1] for tl in (None, "sim_time"))
                assert len(every) == len(on_sim) > 0, (name, comp)
    for name in ("/world/plan/path", "/world/reference/test-planner/path"):
        e = ents[name]
        assert not e["static"], name
        assert e["timelines"]["plan_step"] == [N_NODES - 1] * 2  # the tree's last step
        assert e["timelines"]["plan_time"] == [3.0, 3.0]  # the end of the best run
        assert e["timelines"]["sim_time"] == [0.0, 0.0]
    assert ents["/world/robot/marker"]["timelines"]["sim_time"] == [0.0, 0.0]


def _radii(store, entity: str, component: str) -> np.ndarray:
    _, rows = logs.read_component(store, entity, component)
    return np.concatenate([np.atleast_1d(np.asarray(r, dtype=float)) for r in rows if r is not None])


def test_lines_and_markers_keep_their_size_on_screen(run):
    """Radii in UI points (stored negative) for what must stay visible at any zoom, in m for true sizes."""
    store = run["store"]
    for entity, archetype in (
        ("/world/plan/tree/edges", "LineStrips3D"),
        ("/world/plan/tree/nodes", "Points3D"),
        ("/world/plan/ce/samples", "LineStrips3D"),
        ("/world/plan/path", "LineStrips3D"),
        ("/world/sim/trail", "Points3D"),
        ("/world/sim/path", "LineStrips3D"),
        ("/world/start", "Points3D"),
        ("/world/start", "Arrows3D"),
        ("/world/goal", "LineStrips3D"),
        ("/world/obstacles/zones", "LineStrips3D"),
        ("/world/robot/marker", "Points3D"),
        ("/world/robot/marker", "Arrows3D"),
    ):
        r = _radii(store, entity, f"{archetype}:radii")
        assert np.all(r < 0), (entity, archetype, r)
    assert np.all(_radii(store, "/world/robot/geometry/wheels", "Cylinders3D:radii") > 0)
    assert np.all(_radii(store, "/world/obstacles/circles", "Cylinders3D:radii") > 0)
    # the goal circle has the goal's true radius
    _, ring = logs.read_line_strips(store, "/world/goal")
    gx, gy = run["sc"].goal
    np.testing.assert_allclose(np.hypot(ring[0][0][:, 0] - gx, ring[0][0][:, 1] - gy), run["sc"].goal_radius, atol=1e-5)


def test_labels_beside_markers_and_axis_ticks(run):
    store, sc = run["store"], run["sc"]
    _, rows = logs.read_component(store, "/world/labels", "Points3D:labels")
    assert rows[-1] == ["start", "goal"]
    _, pos = logs.read_points(store, "/world/labels", None)
    size = max(sc.workspace.size)
    assert pos[-1][0][1] < sc.start[1] - 0.02 * size and pos[-1][1][1] < sc.goal[1] - 0.02 * size  # below
    _, ticks = logs.read_component(store, "/world/legend/axes", "Points3D:labels")
    assert {"-40", "-20", "0", "20", "40", "x (m)", "y (m)"} <= set(ticks[-1])
    _, bar = logs.read_component(store, "/world/legend/colorbar_ticks", "Points3D:labels")
    assert bar[-1][0] == "0" and bar[-1][-2] == "1" and bar[-1][-1] == "C_map"


def test_summary_text_and_legend_are_readable(run):
    text = logs.read_text(run["store"], "/info/summary_text")
    assert "| J_sim | " + f"{run['sim'].cost:.4g}" + " |" in text
    assert "reached the goal" not in text or "no collision" in text
    assert not [w for w in text.replace("|", " ").split() if len(w.split(".")[-1]) > 6 and w[0].isdigit()]
    legend = logs.read_text(run["store"], "/info/legend")
    assert "colour bar" in legend and "Hover" in legend and "magenta" in legend
    md = summary_markdown(
        {
            "scenario": "s",
            "reached_goal": True,
            "collided": False,
            "J_plan": 1.0,
            "J_sim": 1.01,
            "J_rel_diff": 0.01,
            "max_position_error_m": 0.0123,
            "rms_position_error_m": 0.004,
            "collision": {"time_s": 1.23456789},
        }
    )
    assert "J_plan 1, J_sim 1.01 (+1.00 %)" in md and "12.3 mm" in md and "| collision.time_s | 1.235 |" in md


def test_nice_ticks():
    np.testing.assert_allclose(nice_ticks(-45, 45), [-40, -20, 0, 20, 40])
    np.testing.assert_allclose(nice_ticks(0, 1), [0, 0.25, 0.5, 0.75, 1.0])
    np.testing.assert_allclose(nice_ticks(-20, 20), [-20, -10, 0, 10, 20])
    assert nice_ticks(3.0, 3.0).tolist() == [3.0]


def test_running_cost_defaults_to_the_scenarios(run, tmp_path):
    out = write_recording(tmp_path / "d.rrd", run["sc"], plan=run["plan"], sim=run["sim"])
    _, j_sim = logs.read_scalars(out, "/sim/cost/J_sim")
    assert j_sim[-1] == pytest.approx(run["sim"].cost, rel=1e-9)


def test_logs_plot_draws_the_run_from_the_recording(run, tmp_path, capsys):
    from PIL import Image

    out = tmp_path / "run.png"
    assert main(["logs", "plot", str(run["path"]), "--out", str(out)]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    with Image.open(out) as im:
        assert im.format == "PNG" and im.size[0] > 1000 and im.size[1] > 600
    from sim.recording.plot import read_run

    got = read_run(run["path"])
    np.testing.assert_allclose(got["costmap"]["grid"], run["sc"].costmap.grid[::2, ::2], atol=1e-6)
    assert len(got["tree"]) == N_NODES - 1 and len(got["plan"]) == 1 and len(got["executed"]) == 1
    np.testing.assert_allclose(got["start"], run["sc"].start[:2], atol=1e-5)
    assert got["start_heading"] == pytest.approx(run["sc"].start[2], abs=1e-5)
    assert got["goal_radius"] == pytest.approx(run["sc"].goal_radius, rel=1e-3)
    np.testing.assert_allclose(got["series"]["position_error_m"][1], run["sim"].position_error_m, atol=1e-12)
    assert main(["logs", "plot", str(run["path"]), "--out", str(tmp_path / "run.pdf")]) == 0


def test_logs_plot_bad_input_is_one_line_and_exit_2(run, tmp_path, capsys):
    import rerun as rr

    junk = tmp_path / "junk.rrd"
    junk.write_text("not a recording\n")
    foreign = tmp_path / "foreign.rrd"  # a Rerun recording, but not one of ours
    rec = rr.RecordingStream("someone-else", make_default=False)
    rec.save(foreign)
    rec.log("/points", rr.Points3D([[0.0, 0.0, 0.0]]), static=True)
    rec.flush()
    rec.disconnect()
    (tmp_path / "adir.png").mkdir()
    good = str(run["path"])
    cases = [
        ([str(tmp_path / "missing.rrd"), "--out", str(tmp_path / "a.png")], "no such file"),
        ([str(junk), "--out", str(tmp_path / "a.png")], "junk.rrd"),
        ([str(foreign), "--out", str(tmp_path / "a.png")], "not a costaware recording"),
        ([good, "--out", str(tmp_path / "nofolder" / "a.png")], "does not exist"),
        ([good, "--out", str(tmp_path / "adir.png")], "is a directory"),
        ([good, "--out", str(tmp_path / "a.jpeg")], "unknown picture format"),
    ]
    for argv, text in cases:
        capsys.readouterr()
        assert main(["logs", "plot", *argv]) == 2, argv
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and text in err and err.startswith("costaware: error: "), (argv, err)
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == ["adir.png", "foreign.rrd", "junk.rrd"]


def test_default_recording_path():
    now = dt.datetime(2025, 1, 2, 3, 4, 5, 678901, tzinfo=dt.UTC)
    p = default_recording_path("paper-1", "ce-rrt", 3, "logs", now=now, suffix="a1b2c3")
    assert p == Path("logs/paper-1__ce-rrt__seed3__20250102T030405.678901Z-a1b2c3.rrd")
    assert logs._meta_from_name(p) == {
        "scenario": "paper-1",
        "planner": "ce-rrt",
        "seed": 3,
        "created_utc": "20250102T030405.678901Z",
    }
    assert default_recording_path("paper-1", "ce-rrt", 3, now=now) != default_recording_path(
        "paper-1", "ce-rrt", 3, now=now
    )


def test_large_map_gets_full_resolution_tiles_along_the_path(tmp_path):
    """A 1 km x 600 m map at 0.5 m is shown at 2 m (512 cells a side at most); the tiles of 256 nodes within
    20 m of the plan carry the map's own nodes, and no other tile is logged."""
    from scenario_helpers import scenario_dict

    from planner.model.scenario import parse_scenario
    from sim.recording.scene import DETAIL_REACH_M, DETAIL_TILE_NODES

    rng = np.random.default_rng(3)
    np.save(tmp_path / "r.npy", rng.uniform(size=(31, 51)))
    data = scenario_dict(
        workspace={"xmin": -500.0, "xmax": 500.0, "ymin": -300.0, "ymax": 300.0},
        start={"x": -480.0, "y": -280.0, "theta": 0.5},
        goal={"x": 400.0, "y": 200.0, "radius": 1.0},
        costmap={"source": "raster", "file": str(tmp_path / "r.npy"), "interpolation": "bilinear", "resolution": 0.5},
        obstacles=None,
    )
    sc = parse_scenario(data, "big.toml")
    plan = result_from_controls("test-planner", {}, sc, np.zeros(600), stats={})  # 120 m straight ahead
    out = write_recording(tmp_path / "big.rrd", sc, plan=plan)
    coarse = logs.read_costmap(out)
    assert coarse["hx"] == pytest.approx(2.0)
    grid, t = sc.costmap.grid, DETAIL_TILE_NODES
    xy = plan.states[:, :2]
    want = set()
    for r in range(0, (grid.shape[0] - 1) // t + 1):
        for c in range(0, (grid.shape[1] - 1) // t + 1):
            x0, y0 = -500.0 + c * t * 0.5, -300.0 + r * t * 0.5
            x1, y1 = x0 + t * 0.5, y0 + t * 0.5
            dx = np.maximum(np.maximum(x0 - xy[:, 0], xy[:, 0] - x1), 0.0)
            dy = np.maximum(np.maximum(y0 - xy[:, 1], xy[:, 1] - y1), 0.0)
            if np.min(np.maximum(dx, dy)) <= DETAIL_REACH_M:  # the reach along either axis, as logged
                want.add(f"/world/costmap/detail/{r}_{c}")
    got = {e["entity"] for e in logs.show_recording(out)["entities"] if e["entity"].startswith("/world/costmap/detail")}
    assert got == want and 2 <= len(got) <= 6
    for name in got:
        r, c = (int(v) for v in name.rsplit("/", 1)[1].split("_"))
        g = logs.read_grid_map(out, name)
        block = grid[r * t : (r + 1) * t + 1, c * t : (c + 1) * t + 1]
        np.testing.assert_allclose(g["data"][::-1], block, atol=1e-6)  # C_map itself, rows top-down
        assert g["cell_size"] == pytest.approx(0.5)
        assert g["translation"][:2] == pytest.approx([-500.0 + c * t * 0.5 - 0.25, -300.0 + r * t * 0.5 - 0.25])
    assert f"{len(got)} tiles" in logs.read_text(out, "/info/legend")
