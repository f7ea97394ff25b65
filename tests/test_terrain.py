"""The real-data scenario set ``terrain`` (Jacksboro fault DEM, matplotlib sample data)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from planner.maps.costmap import CostMap
from planner.maps.gp import GaussianProcess, RiskAdjustedModel
from planner.maps.readers import read_measurements
from planner.maps.scalable_gp import SKIGaussianProcess
from planner.model.scenario import load_scenario, scenario_sets
from sim.app.cli import main

NAMES = ["terrain-slope", "terrain-sparse", "terrain-sparse-risk", "terrain-survey"]
SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "make_terrain_scenarios.py"


def _script():
    spec = importlib.util.spec_from_file_location("make_terrain_scenarios", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_terrain_set_and_its_files():
    assert scenario_sets()["terrain"] == NAMES
    truth = load_scenario("terrain-slope")
    raster = np.load(truth.costmap_spec.file)
    assert raster.shape == (146, 182) and raster.min() >= 0 and 0.6 < raster.max() < 0.75  # slope, m/m
    sizes = {"terrain-survey": 50_000, "terrain-sparse": 500, "terrain-sparse-risk": 500}
    for name in NAMES:
        sc = load_scenario(name)
        assert sc.workspace.extent == truth.workspace.extent and sc.start == truth.start and sc.goal == truth.goal
        if name in sizes:
            assert len(read_measurements(sc.costmap_spec.file)) == sizes[name]
    assert load_scenario("terrain-sparse-risk").costmap_spec.risk_kappa == 2.0


def test_committed_data_are_what_the_script_makes():
    """The slope raster and the surveys regenerate from matplotlib's DEM (float32 files: to 1e-6)."""
    mod = _script()
    slope, extent, info = mod.slope_window()
    assert info["shape"] == (344, 403) and info["elev"] == (236.0, 1076.0)
    truth = load_scenario("terrain-slope")
    assert extent == truth.workspace.extent
    np.testing.assert_allclose(np.load(truth.costmap_spec.file), slope.astype(np.float32), atol=1e-6)
    dense = mod.survey(slope, extent, 50_000, seed=1600)
    sparse = mod.track_survey(slope, extent, 500, seed=1601)
    for made, name in ((dense, "terrain-survey"), (sparse, "terrain-sparse")):
        data = read_measurements(load_scenario(name).costmap_spec.file)
        np.testing.assert_allclose(data, np.column_stack([made["x"], made["y"], made["value"]]), atol=1e-6)


def test_survey_noise_is_as_stated():
    """Measurement minus the true raster surface: zero mean, sd 0.03 m/m (the script's NOISE_SD)."""
    truth = load_scenario("terrain-slope")
    raster = np.load(truth.costmap_spec.file).astype(float)
    data = read_measurements(load_scenario("terrain-survey").costmap_spec.file)
    resid = data[:, 2] - CostMap(raster, truth.workspace.extent)(data[:, :2])
    assert abs(resid.mean()) < 1e-3 and resid.std() == pytest.approx(0.03, rel=0.02)


def test_terrain_maps_use_the_intended_models():
    """(Builds the 50 000-measurement map, about 30 s on a quiet machine, once per cache.)"""
    models = {name: load_scenario(name).costmap.model for name in NAMES}
    assert isinstance(models["terrain-slope"], CostMap)  # the raster as-is
    assert isinstance(models["terrain-survey"], SKIGaussianProcess)  # 50 000 > SCALABLE_ABOVE
    assert isinstance(models["terrain-sparse"], GaussianProcess)
    risk = models["terrain-sparse-risk"]
    assert isinstance(risk, RiskAdjustedModel) and isinstance(risk.base, GaussianProcess)
    assert risk.base.hyper == models["terrain-sparse"].hyper


def test_scenario_list_terrain(capsys):
    assert main(["scenario", "list", "--set", "terrain", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in rows] == NAMES and {r["set"] for r in rows} == {"terrain"}


@pytest.mark.slow
def test_terrain_plan_and_sim_through_the_cli(tmp_path, capsys):
    plan = tmp_path / "plan.json"
    assert main(["plan", "terrain-survey", "--planner", "lattice-astar", "--runs", "1", "--out", str(plan)]) == 0
    capsys.readouterr()
    assert main(["sim", "terrain-survey", "--plan", str(plan), "--json", "--rrd", str(tmp_path / "r.rrd")]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["reached_goal"] and not out["collided"] and (tmp_path / "r.rrd").exists()
