"""The plan / sim / reference / logs commands end to end, and their bad-input handling."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from planner.model.scenario import load_scenario
from planner.planfile import check_plan_matches, load_plan
from sim.app.cli import main


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("plans") / "smooth-1.json"
    assert main(["plan", "smooth-1", "--planner", "ce-rrt", "--runs", "1", "--seed", "0", "--out", str(path)]) == 0
    return path


def test_plan_file_contents(plan_file):
    doc = json.loads(plan_file.read_text())
    for key in (
        "scenario",
        "planner",
        "params",
        "seed",
        "ts",
        "v",
        "start",
        "u",
        "states",
        "J",
        "mean_cost",
        "length",
        "duration",
        "success",
        "stats",
    ):
        assert key in doc, key
    assert doc["scenario"] == "smooth-1" and doc["planner"] == "ce-rrt" and doc["success"]
    assert len(doc["states"]) == len(doc["u"]) + 1
    assert doc["stats"]["protocol"]["runs"][0]["success"]
    sc = load_scenario("smooth-1")
    plan = load_plan(plan_file)
    check_plan_matches(plan, sc)
    m = sc.objective.plan_metrics(np.array(sc.start), plan.u)
    assert m.cost == pytest.approx(doc["J"], rel=1e-12)
    assert m.length == pytest.approx(doc["length"]) and m.duration == pytest.approx(doc["duration"])


def test_plan_is_reproducible_with_runs(plan_file, tmp_path):
    again = tmp_path / "again.json"
    assert main(["plan", "smooth-1", "--planner", "ce-rrt", "--runs", "1", "--seed", "0", "--out", str(again)]) == 0
    assert json.loads(again.read_text())["u"] == json.loads(plan_file.read_text())["u"]


def test_sim_with_plan_file_json(plan_file, tmp_path, capsys):
    capsys.readouterr()
    rrd = tmp_path / "run.rrd"
    assert main(["sim", "smooth-1", "--plan", str(plan_file), "--json", "--rrd", str(rrd)]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in (
        "scenario",
        "planner",
        "seed",
        "mode",
        "reached_goal",
        "collided",
        "J_plan",
        "J_sim",
        "J_rel_diff",
        "max_position_error_m",
        "rms_position_error_m",
        "final_position_error_m",
        "min_clearance_m",
        "sim_time_s",
        "wall_time_s",
        "real_time_factor",
    ):
        assert key in out, key
    assert out["reached_goal"] and not out["collided"] and out["mode"] == "closed"
    assert abs(out["J_rel_diff"]) <= 0.02
    assert rrd.exists() and out["recording"] == str(rrd)


def test_sim_open_loop_and_perturbation(plan_file, capsys):
    capsys.readouterr()
    code = main(["sim", "smooth-1", "--plan", str(plan_file), "--json", "--no-rrd", "--open-loop"])
    out = json.loads(capsys.readouterr().out)
    assert out["mode"] == "open" and code in (0, 1)
    assert (
        main(
            [
                "sim",
                "smooth-1",
                "--plan",
                str(plan_file),
                "--json",
                "--no-rrd",
                "--perturb",
                "payload_kg=3",
                "--perturb",
                "offset_y_m=0.1",
            ]
        )
        == 0
    )
    out = json.loads(capsys.readouterr().out)
    assert out["reached_goal"] and out["max_position_error_m"] >= 0.09  # the offset itself


def _write(tmp_path, doc, name="bad.json"):
    path = tmp_path / name
    path.write_text(json.dumps(doc) if not isinstance(doc, str) else doc)
    return path


@pytest.mark.parametrize(
    "mutate, field",
    [
        (lambda d: d.update(start=[0.0, 0.0, 0.0]), "start"),
        (lambda d: d.update(ts=0.05), "ts"),
        (lambda d: d.update(v=1.0), "v"),
        (lambda d: d.update(workspace=[-40, 40, -40, 40]), "workspace"),
        (lambda d: d["u"].__setitem__(3, 1.6), "u[3]"),
        (lambda d: d.update(u="fast"), "u"),
        (lambda d: d.pop("J"), "J"),
        (lambda d: d.update(format="other"), "format"),
    ],
)
def test_sim_rejects_bad_or_foreign_plans(plan_file, tmp_path, capsys, mutate, field):
    doc = json.loads(plan_file.read_text())
    mutate(doc)
    path = _write(tmp_path, doc)
    capsys.readouterr()
    assert main(["sim", "smooth-1", "--plan", str(path), "--no-rrd"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(path) in err and field in err and "Traceback" not in err


def test_sim_rejects_plan_of_another_map_and_malformed_json(plan_file, tmp_path, capsys):
    # smooth-1's plan on a scenario with the same start and workspace but another map: caught by J
    doc = json.loads(plan_file.read_text())
    other = load_scenario("smooth-1").raw
    other["costmap"]["seed"] = 999
    from planner.model.scenario import _dump_toml

    (tmp_path / "other.toml").write_text(_dump_toml(other))
    capsys.readouterr()
    assert main(["sim", str(tmp_path / "other.toml"), "--plan", str(_write(tmp_path, doc)), "--no-rrd"]) == 2
    assert "its cost map changed" in capsys.readouterr().err
    assert main(["sim", "smooth-1", "--plan", str(_write(tmp_path, "{not json")), "--no-rrd"]) == 2
    assert "malformed JSON" in capsys.readouterr().err
    assert main(["sim", "smooth-1", "--plan", str(tmp_path / "missing.json"), "--no-rrd"]) == 2


@pytest.mark.parametrize(
    "argv, text",
    [
        (["plan", "smooth-1", "--planner", "nope", "--runs", "1"], "unknown planner"),
        (["plan", "smooth-1", "--param", "bogus=1", "--runs", "1"], "unknown parameter"),
        (["plan", "smooth-1", "--deadline", "-1"], "--deadline"),
        (["plan", "smooth-1", "--deadline", "1", "--runs", "1"], "exclusive"),
        (["sim", "smooth-1", "--perturb", "gravity=2", "--runs", "1"], "unknown perturbation"),
        (["sim", "smooth-1", "--perturb", "payload_kg", "--runs", "1"], "KEY=VALUE"),
        (["sim", "--all", "--set", "nope"], "no built-in set"),
    ],
)
def test_usage_errors(argv, text, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert text in err and err.count("\n") == 1


def test_sim_model_writes_loadable_mjcf(tmp_path, capsys):
    out = tmp_path / "arena.xml"
    assert main(["sim", "model", "paper-2-obstacles", "--out", str(out)]) == 0
    model = mujoco.MjModel.from_xml_path(str(out))
    names = {model.geom(i).name for i in range(model.ngeom)}
    assert {f"obstacle_{i}" for i in range(7)} <= names and "wall_east" in names


def test_reference_command_json(capsys):
    assert main(["reference", "smooth-2", "--json", "--no-heading"]) == 0
    rep = json.loads(capsys.readouterr().out)
    lb = rep["lower_bound"]
    assert rep["heading_aware"] is None and lb["kind"] == "estimate" and lb["error"] >= 0
    assert len(lb["values"]) == 2 and lb["chosen"] <= rep["reference"]["cost"]
    assert rep["gap_percent"] <= 1.0
