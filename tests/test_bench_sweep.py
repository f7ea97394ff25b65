"""The paper sweep (`costaware bench paper` / `bench report`), its OMPL export, the Dask path and the OMPL peers.

Kept short: runs=1 (deterministic, no deadlines) on two scenarios and two fast planners, one trial, no
reference or MuJoCo unless a test needs it.
"""

from __future__ import annotations

import importlib.util
import sqlite3

import numpy as np
import pytest

from sim.app.bench.sweep import RESULTS_NAME, SweepConfig, bench_paper, derive_results, sweep_tasks

SCEN = ["paper-1", "paper-1-obstacles"]
PLAN = ["b-rrt", "ca-rrt"]


def _rows(path, sql):
    conn = sqlite3.connect(str(path))
    try:
        return conn.execute(sql).fetchall()
    finally:
        conn.close()


def test_derive_results_best_by_deadline():
    # (k, start_s, end_s, success, J, J/T, unfinished)
    runs = [(0, 0.0, 1.0, 1, 10.0, 0.5, 0), (1, 1.0, 2.5, 1, 8.0, 0.4, 0), (2, 2.5, 4.2, 0, 9.0, 0.45, 0)]
    d = derive_results(runs, [2.0, 3.0, 4.0], speed=2.0)
    assert [r["n_runs"] for r in d] == [2, 3, 3]
    assert [r["best_index"] for r in d] == [0, 1, 1]
    assert d[0]["n_unfinished"] == 1 and d[0]["n_success"] == 1  # run 1 still going at t = 2
    assert d[1]["best_length"] == pytest.approx(2.0 * 8.0 / 0.4)


def test_derive_results_counts_cut_off_runs_apart():
    # the last run of a deadline trial is stopped by the budget: cut off, never a success, never finished
    runs = [(0, 0.0, 0.8, 1, 10.0, 0.5, 0), (1, 0.8, 1.6, 0, 9.0, 0.45, 0), (2, 1.6, 2.01, 1, 8.0, 0.4, 1)]
    (d,) = derive_results(runs, [2.0], speed=2.0)
    assert (d["n_runs"], d["n_unfinished"], d["n_success"], d["best_index"]) == (3, 1, 1, 0)
    (d,) = derive_results(runs, None, speed=2.0)  # a runs=N trial: only the budget flag cuts a run off
    assert (d["n_runs"], d["n_unfinished"], d["n_success"]) == (3, 1, 1)


def test_tiny_sweep_end_to_end_and_report(tmp_path):
    pytest.importorskip("matplotlib")
    from sim.app.bench.ompl_export import export_ompl
    from sim.app.bench.report import bench_report

    out = tmp_path / "sweep"
    summary = bench_paper(out, scenarios=SCEN, planners=PLAN, runs=1, trials=1, workers=1)
    assert summary["ran"] == 2 + 4 and not summary["errors"]
    db = out / RESULTS_NAME
    assert _rows(db, "SELECT count(*) FROM trials")[0][0] == 4
    assert _rows(db, "SELECT count(*) FROM scenarios WHERE lower_bound > 0")[0][0] == 2
    sims = _rows(db, "SELECT J_plan, J_sim FROM trials WHERE best_cost IS NOT NULL")
    assert sims and all(js is not None and abs(js - jp) / jp < 0.05 for jp, js in sims)
    meta = dict(_rows(db, "SELECT key, value FROM meta"))
    assert {"config", "versions", "machine", "created"} <= set(meta)

    rep = bench_report(out)
    md = (out / "report.md").read_text()
    for needle in (
        "Table I:",
        "Table II:",
        "Table III:",
        "Table III-mean",
        "Table IV",
        "MuJoCo",
        "reference (lattice A*)",
        "| B-RRT |",
        "| CA-RRT |",
        "finished runs",
        "cut off",
    ):
        assert needle in md, needle
    assert (out / "fig1_maps_free.png").stat().st_size > 0
    assert (out / "fig3_maps_obstacles.png").stat().st_size > 0
    assert rep["tables"]["table3_obstacles"]["lattice-astar"]["J_over_bound"] >= 0.99

    exp = export_ompl(out)
    assert len(exp["logs"]) == 2
    tables = {r[0] for r in _rows(exp["database"], "SELECT name FROM sqlite_master WHERE type='table'")}
    assert {"experiments", "plannerConfigs", "runs", "progress", "enums"} <= tables
    assert _rows(exp["database"], "SELECT count(*) FROM runs")[0][0] == 4 + 2  # trials + one reference each
    if importlib.util.find_spec("ompl") is not None:  # OMPL's own parser reads our logs
        from ompl._benchmark_statistics import readBenchmarkLog

        parsed = tmp_path / "parsed.db"
        readBenchmarkLog(str(parsed), exp["logs"], False)
        assert _rows(parsed, "SELECT count(*) FROM runs")[0][0] == 6


def test_resume_skips_finished_trials(tmp_path):
    out = tmp_path / "r"
    kw = dict(scenarios=SCEN, planners=PLAN, runs=1, trials=1, workers=1, simulate=False, reference=False)
    first = bench_paper(out, max_tasks=2, **kw)  # an "interrupted" sweep: 2 of 4 trials done
    assert first["ran"] == 2
    before = _rows(out / RESULTS_NAME, "SELECT scenario, planner, trial, finished_at, wall_s FROM trials")
    with pytest.raises(FileExistsError):
        bench_paper(out, **kw)
    second = bench_paper(out, resume=True, **kw)
    assert second["skipped"] == 2 and second["ran"] == 2
    after = _rows(out / RESULTS_NAME, "SELECT scenario, planner, trial, finished_at, wall_s FROM trials")
    assert len(after) == 4 and set(before) <= set(after)  # the first two untouched
    third = bench_paper(out, resume=True, **kw)
    assert third["ran"] == 0


def _results(path):
    return _rows(
        path,
        "SELECT scenario, planner, trial, seed, n_runs, n_success, best_index, best_cost, "
        "best_mean_cost FROM trials ORDER BY scenario, planner, trial",
    )


def test_dask_matches_local(tmp_path, dask_scheduler):
    """The sweep on a real cluster (tests/dask_fixtures.py: dask scheduler and dask worker processes on the
    loopback) stores what the local run stores, for fixed seeds and a fixed number of runs."""
    kw = dict(scenarios=SCEN, planners=PLAN, runs=1, trials=2, simulate=False, reference=False)
    bench_paper(tmp_path / "local", workers=1, **kw)
    bench_paper(tmp_path / "dask", scheduler=dask_scheduler, **kw)  # as --scheduler tcp://...
    local, dask = _results(tmp_path / "local" / RESULTS_NAME), _results(tmp_path / "dask" / RESULTS_NAME)
    assert len(local) == 8 and local == dask


def test_seeds_independent_and_recorded():
    cfg = SweepConfig(scenarios=tuple(SCEN), planners=tuple(PLAN), runs=1, deadlines=None, trials=3)
    seeds = [t["seed"] for t in sweep_tasks(cfg) if t["kind"] == "trial"]
    assert len(seeds) == len(set(seeds)) == 12


# ------------------------------------------------------------------------------------------- OMPL peers
ompl_missing = importlib.util.find_spec("ompl") is None


@pytest.mark.skipif(ompl_missing, reason="ompl not installed (the peers extra: ompl==2.0.1)")
def test_ompl_peer_short_run_is_feasible():
    from planner.methods.budget import Budget
    from planner.model.scenario import load_scenario
    from planner.planners import make_planner, planner_names

    assert {"ompl-rrtstar", "ompl-informedrrtstar", "ompl-bitstar"} <= set(planner_names())
    sc = load_scenario("smooth-1")
    res = make_planner("ompl-rrtstar").plan(sc, np.random.default_rng(0), Budget(10.0))
    assert res.success, res.stats
    m = sc.objective.plan_metrics(np.array(sc.start), res.controls)  # our evaluator, not OMPL's numbers
    assert m.feasible and m.reached_goal
    assert res.cost == pytest.approx(m.cost)


def test_ompl_peer_module_imports_without_ompl(monkeypatch):
    import planner.planners.ompl.peer as peer

    monkeypatch.setattr(peer, "OMPL_AVAILABLE", False)
    from planner.model.scenario import load_scenario

    with pytest.raises(RuntimeError, match="ompl"):
        peer.OmplPeer().plan(load_scenario("smooth-1"), np.random.default_rng(0))


def test_path_to_controls_follows_an_arc():
    from planner.planners.ompl.convert import path_to_controls

    r, v, ts = 2.0, 2.0, 0.1  # a left circle of radius 2 m: u = v / r = 1 rad/s
    a = np.linspace(0, np.pi, 400)
    states = np.stack([r * np.sin(a), r - r * np.cos(a), a], axis=1)
    u = path_to_controls(states, v, ts, 1.56)
    assert np.allclose(u[:-1], 1.0, atol=2e-3)
