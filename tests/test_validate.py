"""The validation floor on any machine: exact intervals against scipy, the cross-entropy falsifier on a planted
worst case, reproducibility for a seed (and trial i independent of the trial count), every bad ``--vary`` one
line with exit 2 and nothing written, one SQLite row per trial, and the ensemble recording's entities as
docs/recording.md documents them."""

from __future__ import annotations

import re
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import binomtest

from planner.model.result import result_from_controls
from planner.model.scenario import load_scenario
from sim.app.cli.main import main
from sim.validation.conditions import ConditionError, parse_vary, trial_conditions
from sim.validation.falsify import cross_entropy_search, margin_bisection
from sim.validation.stats import clopper_pearson
from sim.validation.validate import validate

SHORT = Path(__file__).resolve().parents[1] / "examples" / "short.toml"
SPEC = Path(__file__).resolve().parents[1] / "docs" / "recording.md"


@pytest.mark.parametrize("n", [1, 2, 5, 10, 37, 100, 300, 1000])
def test_clopper_pearson_matches_scipy(n):
    for k in sorted({0, 1, n // 3, n // 2, n - 1, n}):
        if 0 <= k <= n:
            ref = binomtest(k, n).proportion_ci(confidence_level=0.95, method="exact")
            lo, hi = clopper_pearson(k, n)
            assert lo == pytest.approx(ref.low, abs=1e-12) and hi == pytest.approx(ref.high, abs=1e-12), (k, n)


def test_falsifier_finds_a_planted_worst_case():
    peak = np.array([0.83, -0.41, 2.7])

    def f(x):
        return np.exp(-np.sum(((x - peak) / [0.1, 0.1, 0.3]) ** 2, axis=1))

    found = cross_entropy_search(f, [-1, -1, 0], [1, 1, 5], budget=400, seed=3)
    assert np.allclose(found["x"], peak, atol=[0.06, 0.06, 0.2]) and found["value"] > 0.7
    assert len(found["values"]) == 400
    rng = np.random.default_rng(3)  # the same number of uniform draws does far worse
    assert f(rng.uniform([-1, -1, 0], [1, 1, 5], (400, 3))).max() < found["value"]
    low = cross_entropy_search(lambda x: -f(x), [-1, -1, 0], [1, 1, 5], budget=400, seed=3, maximize=False)
    assert np.allclose(low["x"], peak, atol=[0.06, 0.06, 0.2])


def test_falsifier_finds_a_narrow_dip_that_uniform_sampling_misses():
    # a dip of width 0.02 at the bottom of a shallow basin in the unit cube; with 200 evaluations uniform
    # sampling gets below 0.5 in ~6 % of seeds, the falsifier in ~94 % (measured over 100 seeds)
    centre = np.array([0.8, 0.25, 0.6])

    def f(x):
        r2 = np.sum((x - centre) ** 2, axis=1)
        return 1 - 0.3 * np.exp(-r2 / (2 * 0.15**2)) - np.exp(-r2 / (2 * 0.02**2))

    found, uniform = [], []
    for seed in range(30):
        out = cross_entropy_search(f, [0, 0, 0], [1, 1, 1], budget=200, seed=seed, maximize=False)
        assert len(out["values"]) == 200 == sum(out["rounds"]) and out["value"] == out["values"].min()
        found.append(out["value"])
        uniform.append(f(np.random.default_rng(seed).uniform(0, 1, (200, 3))).min())
    found, uniform = np.array(found), np.array(uniform)
    assert (found < 0.5).sum() >= 24 and (uniform < 0.5).sum() <= 6, (found, uniform)
    assert (found < uniform).sum() >= 25
    again = cross_entropy_search(f, [0, 0, 0], [1, 1, 1], budget=200, seed=7, maximize=False)
    assert again["value"] == found[7]  # deterministic for a seed


def test_smoothed_worst_prefers_a_bad_region_to_a_lucky_draw():
    """Noisy samples: a region where the measure is high on average, and elsewhere one extreme draw. The
    falsifier's worst condition is in the region; the single worst draw is the outlier."""
    from sim.validation.conditions import VarySpec
    from sim.validation.validate import _smoothed_worst

    rng = np.random.default_rng(4)
    x = rng.uniform(0.0, 1.0, (300, 2))
    v = np.exp(-np.sum((x - [0.8, 0.3]) ** 2, axis=1) / 0.02) + rng.normal(0.0, 0.1, 300)
    v[0], x[0] = 3.0, [0.1, 0.9]  # the lucky draw, far from the region
    seen = [{"params": {"a": a, "b": b}, "max_error_m": val} for (a, b), val in zip(x, v, strict=True)]
    searched = [VarySpec("a", "uniform", 0.0, 1.0), VarySpec("b", "uniform", 0.0, 1.0)]
    worst = _smoothed_worst(seen, searched, np.zeros(2), np.ones(2), "max_error_m")
    p = worst["params"]
    assert np.hypot(p["a"] - 0.8, p["b"] - 0.3) < 0.1 and worst["sample"] != 0
    assert worst["neighbours"] == 10


def test_margin_bisection_finds_a_threshold():
    out = margin_bisection(lambda x: (int(x > 0.3) * 50, 100), 0.0, 1.0, 0.01, steps=8)
    assert out["margin"] == pytest.approx(0.3, abs=1 / 2**8) and not out["below_range"]
    assert margin_bisection(lambda x: (0, 100), 0.0, 1.0, 0.01)["margin"] is None
    assert margin_bisection(lambda x: (5, 100), 0.0, 1.0, 0.01)["below_range"]


def test_trial_conditions_do_not_depend_on_the_count():
    specs = parse_vary(["actuator_noise_rad_s=0:0.5", "offset_x_m=N(0,0.1)", "payload_kg=1"])
    assert trial_conditions(specs, 4, 7) == trial_conditions(specs, 4, 7)
    assert trial_conditions(specs, 4, 7) != trial_conditions(specs, 4, 8)
    assert all(abs(trial_conditions(specs, 0, i)["offset_x_m"]) <= 0.3 for i in range(500))


@pytest.fixture(scope="module")
def short():
    sc = load_scenario(str(SHORT))
    u = np.zeros(int(round(5.0 / (sc.car.speed * sc.car.ts))))  # 5 m straight: short runs
    return sc, result_from_controls("straight", {}, sc, u, stats={})


def _strip(result):
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in result.trials]


def test_validate_is_reproducible_and_prefix_stable(short, tmp_path):
    sc, plan = short
    vary = {"actuator_noise_rad_s": "0:0.5", "offset_y_m": "N(0,0.05)"}
    a = validate(sc, plan, trials=10, vary=vary, seed=5, workers=2, out=tmp_path / "a")
    b = validate(sc, plan, trials=10, vary=vary, seed=5, workers=1)
    c = validate(sc, plan, trials=5, vary=vary, seed=5, workers=1)
    assert _strip(a) == _strip(b)
    assert _strip(c) == _strip(a)[:5]
    assert all(np.array_equal(x, y) for x, y in zip(a.trajectories, b.trajectories, strict=True))
    conn = sqlite3.connect(a.paths["sqlite"])
    assert conn.execute("SELECT COUNT(*) FROM trials").fetchone()[0] == 10
    assert [r[0] for r in conn.execute("SELECT trial FROM trials ORDER BY trial")] == list(range(10))
    assert {"success", "max_error_m", "param_actuator_noise_rad_s"} <= {
        r[1] for r in conn.execute("PRAGMA table_info(trials)")
    }
    text = Path(a.paths["report"]).read_text()
    assert "Clopper-Pearson" in text and "figures/trajectories.png" in text
    assert (tmp_path / "a" / "figures" / "hist_max_error_m.png").is_file()


def test_falsify_and_margin_run_on_the_simulator(short):
    sc, plan = short
    v = validate(
        sc,
        plan,
        trials=6,
        vary={"actuator_noise_rad_s": "0:3", "offset_y_m": "-0.2:0.2"},
        seed=1,
        workers=1,
        falsify="max_error_m",
        margin="actuator_noise_rad_s",
        margin_steps=1,
        confirm_runs=3,
    )
    f = v.falsification
    assert f["simulations"] == 6 and f["falsifier_worst"]["value"] >= 0
    c = f["confirmation"]  # both worst conditions re-run on 3 shared noise seeds
    assert c["runs"] == 3 and c["worse_by"] == pytest.approx(c["falsifier_mean"] - c["montecarlo_mean"])
    assert c["worse_by_ci95"][0] <= c["worse_by"] <= c["worse_by_ci95"][1]
    assert v.margin["points"] and all(p["n"] == 6 for p in v.margin["points"])


def test_ideal_sensing_trials_are_the_ideal_runs(short):
    """--sensing ideal drives each trial with the true pose: trial i equals simulate() with
    Sensing(mode="ideal") under the same drawn perturbation, and differs from the EKF trial."""
    from sim.execution.execute import Perturbation
    from sim.execution.sensing import Sensing
    from sim.execution.simulate import simulate
    from sim.validation.conditions import trial_noise_seed

    sc, plan = short
    vary = {"offset_y_m": "-0.1:0.1"}
    ideal = validate(sc, plan, trials=2, vary=vary, seed=3, workers=1, sensing="ideal")
    ekf = validate(sc, plan, trials=2, vary=vary, seed=3, workers=1)
    assert ideal.sensing == "ideal" and ekf.sensing == "ekf"
    for i, row in enumerate(ideal.trials):
        rng = np.random.default_rng(trial_noise_seed(3, i))
        sim = simulate(
            sc, plan.controls, perturbation=Perturbation(**row["params"], rng=rng), sensing=Sensing(mode="ideal")
        )
        assert row["max_error_m"] == sim.max_position_error_m
        assert row["max_error_m"] != ekf.trials[i]["max_error_m"]


BAD = [
    (["bogus=1:2"], "unknown key"),
    (["offset_x_m=2:1"], "LO > HI"),
    (["offset_x_m=N(0,-1)"], "SIGMA must be >= 0"),
    (["actuator_noise_rad_s=-1:1"], "actuator_noise_rad_s: expected >= 0"),
    (["payload_kg=-2"], "payload_kg: expected >= 0"),
    (["offset_x_m=abc"], "expected a number"),
    (["offset_x_m"], "expected KEY=LO:HI"),
    (["offset_x_m=N(1)"], "N(MU,SIGMA)"),
    (["offset_x_m=1:"], "expected a number"),
]


@pytest.mark.parametrize(("vary", "words"), BAD)
def test_bad_vary_is_one_line_exit_2_nothing_written(vary, words, tmp_path, capsys):
    with pytest.raises(ConditionError, match=re.escape(words)):
        parse_vary(vary)
    out = tmp_path / "out"
    argv = ["validate", str(SHORT), "--trials", "3", "--out", str(out)]
    for v in vary:
        argv += ["--vary", v]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--vary" in err and words in err, err
    assert not out.exists()


def test_bad_falsify_and_margin_are_usage_errors(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["validate", str(SHORT), "--out", str(out), "--falsify", "speed"]) == 2
    assert main(["validate", str(SHORT), "--out", str(out), "--margin", "payload_kg"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 2 and "--falsify" in err[0] and "--margin payload_kg" in err[1]
    assert not out.exists()


def test_sensing_keys_with_ideal_sensing_are_refused(tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["validate", str(SHORT), "--out", str(out), "--sensing", "ideal", "--vary", "fix_noise_m=0.01:0.1"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--vary fix_noise_m" in err and "--sensing ideal" in err, err
    assert not out.exists()


def test_ensemble_recording_logs_its_documented_entities(short, tmp_path):
    from sim.recording import logs

    sc, plan = short
    v = validate(sc, plan, trials=3, vary={"offset_y_m": "-3:3"}, seed=2, workers=1, out=tmp_path / "e")
    entities = {e["entity"] for e in logs.show_recording(v.paths["recording"])["entities"]}
    section = SPEC.read_text().split("## The ensemble recording", 1)[1]
    documented = re.findall(r"^\|\s*`(/[^`]*)`\s*\|", section, flags=re.M)
    assert documented and set(documented) <= entities
    assert "/world/sim/path" in entities  # the worst trial in full
