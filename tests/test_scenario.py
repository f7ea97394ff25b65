"""Scenario files: built-ins, round trips, every kind of bad input, and the scenario commands."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from scenario_helpers import scenario_dict

from planner.model.scenario import (
    DEFAULT_SCENARIO,
    ScenarioError,
    builtin_scenarios,
    load_scenario,
    parse_scenario,
    scenario_sets,
)
from sim.app.cli import main


def test_builtin_sets():
    sets = scenario_sets()
    assert sorted(sets) == ["field", "hard", "paper", "smooth", "terrain"]
    assert len(sets["paper"]) == 10 and len(sets["smooth"]) == 3 and len(sets["terrain"]) == 4
    assert len(sets["hard"]) == 9 and len(sets["field"]) == 2
    for k in range(1, 6):  # each paper map with and without obstacles, same map
        free, obst = load_scenario(f"paper-{k}"), load_scenario(f"paper-{k}-obstacles")
        assert not free.has_obstacles and obst.has_obstacles
        assert free.costmap_spec == obst.costmap_spec
        assert free.costmap_spec.sigma_f2 == 1.0 and free.costmap_spec.length_scale2 == 5.0
        assert math.dist(free.start[:2], free.goal) > 80  # start and goal far apart, as in Fig. 1
    for name in sets["smooth"]:
        sc = load_scenario(name)
        assert sc.costmap_spec.length_scale2 == pytest.approx(64.0)
        assert all(hasattr(o, "radius") for o in sc.world.obstacles)
    assert DEFAULT_SCENARIO in builtin_scenarios()


@pytest.mark.parametrize("name", list(builtin_scenarios()))
def test_every_builtin_round_trips_through_show(name, tmp_path):
    sc = load_scenario(name)
    path = tmp_path / f"{name}.toml"
    path.write_text(sc.to_toml())
    again = load_scenario(path)
    for field in (
        "name",
        "workspace",
        "start",
        "goal",
        "goal_radius",
        "world",
        "car",
        "alpha",
        "beta",
        "phi_weight",
        "costmap_spec",
        "planner",
    ):
        assert getattr(again, field) == getattr(sc, field), field
    np.testing.assert_array_equal(again.costmap.grid, sc.costmap.grid)


def test_data_file_paths_are_relative_to_the_scenario(tmp_path):
    (tmp_path / "maps").mkdir()
    np.save(tmp_path / "maps" / "r.npy", np.random.default_rng(0).uniform(size=(11, 11)))
    data = scenario_dict(costmap={"source": "raster", "file": "maps/r.npy", "interpolation": "bilinear"})
    toml = _toml(data)
    (tmp_path / "s.toml").write_text(toml)
    sc = load_scenario(tmp_path / "s.toml")
    assert sc.costmap_spec.file == str((tmp_path / "maps" / "r.npy").resolve())
    assert sc.costmap.value_range == pytest.approx((0.0, 1.0))


def _toml(data: dict) -> str:
    from planner.model.scenario import _dump_toml, _toml_value

    full = {"name": data["name"], "description": data.get("description", "")}
    full.update({k: v for k, v in data.items() if k not in ("name", "description")})
    scalars = [
        f"{k} = {_toml_value(v)}"
        for k, v in full.items()
        if k not in ("name", "description") and not isinstance(v, dict | list)
    ]
    return "\n".join(scalars) + "\n" + _dump_toml(full)


def _bad(**overrides):
    return scenario_dict(**overrides)


BAD_CASES = [
    ("unknown top-level key", lambda: {**_bad(), "wrokspace": {}}, "wrokspace", "unknown key"),
    ("typo in a table", lambda: _bad(goal={"x": 8.0, "y": 8.0, "raduis": 1.0}), "goal.raduis", "unknown key"),
    ("missing key", lambda: _bad(goal={"x": 8.0, "y": 8.0}), "goal.radius", "missing"),
    ("missing table", lambda: _bad(start=None), "start", "missing"),
    ("wrong type", lambda: _bad(start={"x": "left", "y": 0.0, "theta": 0.0}), "start.x", "expected a number"),
    ("bool is not a number", lambda: _bad(start={"x": True, "y": 0.0, "theta": 0.0}), "start.x", "number"),
    ("NaN", lambda: _bad(start={"x": float("nan"), "y": 0.0, "theta": 0.0}), "start.x", "finite"),
    ("infinite", lambda: _bad(goal={"x": 8.0, "y": float("inf"), "radius": 1.0}), "goal.y", "finite"),
    ("start outside", lambda: _bad(start={"x": -11.0, "y": 0.0, "theta": 0.0}), "start", "outside the workspace"),
    ("start on the border margin", lambda: _bad(start={"x": -9.9, "y": 0.0, "theta": 0.0}), "start", "border"),
    ("goal in a zone", lambda: _bad(goal={"x": 3.0, "y": 0.0, "radius": 1.0}), "goal", "soft-obstacle zone"),
    ("start inside an obstacle", lambda: _bad(start={"x": 0.5, "y": 0.0, "theta": 0.0}), "start", "zone"),
    ("non-positive goal radius", lambda: _bad(goal={"x": 8.0, "y": 8.0, "radius": 0.0}), "goal.radius", "> 0"),
    (
        "negative obstacle radius",
        lambda: _bad(obstacles=[{"type": "circle", "x": 0.0, "y": 0.0, "radius": -1.0}]),
        "obstacles[0].radius",
        "> 0",
    ),
    (
        "unknown obstacle type",
        lambda: _bad(obstacles=[{"type": "blob", "x": 0.0, "y": 0.0}]),
        "obstacles[0].type",
        "circle",
    ),
    (
        "zero length scale",
        lambda: _bad(costmap={"source": "gp-prior", "length_scale2": 0.0}),
        "costmap.length_scale2",
        "> 0",
    ),
    ("negative zone", lambda: _bad(zone={"radius": -1.0}), "zone.radius", "> 0"),
    (
        "empty workspace",
        lambda: _bad(workspace={"xmin": 1.0, "xmax": 1.0, "ymin": 0.0, "ymax": 2.0}),
        "workspace.xmax",
        "> xmin",
    ),
    ("unknown map source", lambda: _bad(costmap={"source": "magic"}), "costmap.source", "gp-prior"),
    (
        "missing data file",
        lambda: _bad(costmap={"source": "measurements", "file": "/nonexistent/m.csv"}),
        "costmap.file",
        "no such file",
    ),
    (
        "partial hyperparameters",
        lambda: _bad(costmap={"source": "measurements", "file": __file__, "sigma_f2": 1.0}),
        "costmap.length_scale2",
        "all of",
    ),
    ("table given as a value", lambda: {**_bad(), "zone": 3}, "zone", "expected a table"),
]


@pytest.mark.parametrize("label, make, key, problem", BAD_CASES, ids=[c[0] for c in BAD_CASES])
def test_bad_scenarios_name_file_key_and_problem(label, make, key, problem, tmp_path, capsys):
    data = make()
    with pytest.raises(ScenarioError) as err:
        parse_scenario(data, "bad.toml", tmp_path).costmap  # noqa: B018  (building the map checks data files)
    msg = str(err.value)
    assert msg.startswith("bad.toml: ") and key in msg and problem in msg and "\n" not in msg
    # through the command line: one line on stderr, exit code 2, no traceback
    if not any(
        isinstance(v, float) and not math.isfinite(v) for t in data.values() if isinstance(t, dict) for v in t.values()
    ):
        path = tmp_path / "bad.toml"
        path.write_text(_toml(data))
        assert main(["scenario", "validate", str(path)]) == 2
        err_text = capsys.readouterr().err
        assert err_text.count("\n") == 1 and key in err_text and "Traceback" not in err_text


@pytest.mark.parametrize(
    "content, problem",
    [
        ("x,y,value\n0,0,1\n1,1,2\n", "at least 3 measurements"),
        ("x,y,value\n0,0,1\n1,1\n2,2,2\n", "expected 3 columns"),
        ("x,y,value\n0,0,1\n1,1,abc\n2,2,2\n", "non-numeric"),
        ("0,0,1\n1,1,nan\n2,2,2\n", "NaN or infinite"),
    ],
)
def test_bad_measurement_files(content, problem, tmp_path, capsys):
    (tmp_path / "m.csv").write_text(content)
    path = tmp_path / "s.toml"
    path.write_text(_toml(scenario_dict(costmap={"source": "measurements", "file": "m.csv"})))
    assert main(["scenario", "validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert "costmap.file" in err and problem in err and err.count("\n") == 1


@pytest.mark.parametrize(
    "writer, problem",
    [
        (lambda p: p.write_bytes(b"not a numpy file"), "not a readable .npy"),
        (lambda p: np.save(p, np.zeros(5)), "2-D array"),
        (lambda p: np.save(p, np.array([[0.0, np.inf], [1.0, 2.0]])), "NaN or infinite"),
    ],
)
def test_bad_raster_files(writer, problem, tmp_path, capsys):
    writer(tmp_path / "r.npy")
    if not (tmp_path / "r.npy").exists():
        (tmp_path / "r.npy.npy").rename(tmp_path / "r.npy")
    path = tmp_path / "s.toml"
    path.write_text(_toml(scenario_dict(costmap={"source": "raster", "file": "r.npy"})))
    assert main(["scenario", "validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert "costmap.file" in err and problem in err and err.count("\n") == 1


def test_malformed_toml_and_unknown_name(tmp_path, capsys):
    path = tmp_path / "broken.toml"
    path.write_text("name = \n[[[")
    assert main(["scenario", "validate", str(path)]) == 2
    assert "malformed TOML" in capsys.readouterr().err
    assert main(["scenario", "show", "no-such-scenario"]) == 2
    err = capsys.readouterr().err
    assert "no built-in scenario" in err and err.count("\n") == 1


def test_cli_list_show_validate(tmp_path, capsys):
    assert main(["scenario", "list", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {r["name"] for r in rows} == set(builtin_scenarios())
    assert main(["scenario", "show", "paper-2-obstacles"]) == 0
    (tmp_path / "mine.toml").write_text(capsys.readouterr().out)
    assert main(["scenario", "validate", str(tmp_path / "mine.toml")]) == 0
    assert "ok" in capsys.readouterr().out
    assert main(["scenario", "list", "--set", "nope"]) == 2


def test_console_script_exits_2_without_traceback():
    proc = subprocess.run(
        [sys.executable, "-m", "sim.app.cli", "scenario", "show", "nope"], capture_output=True, text=True, check=False
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and proc.stderr.count("\n") == 1
    proc = subprocess.run(
        [sys.executable, "-m", "sim.app.cli", "frobnicate"], capture_output=True, text=True, check=False
    )
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1
