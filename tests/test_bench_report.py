"""`bench report`'s tables from a small synthetic results.sqlite whose answers are worked out by hand.

Two scenarios per group (paper-1, paper-2; paper-1-obstacles, paper-2-obstacles), the four paper planners,
two trials each, deadlines 1 and 2 s. Every trial has three runs unless a case below changes it:

    run 0: 0.0 -> 0.6 s, success, J = Jb + 4, J / T = m + 0.04
    run 1: 0.6 -> 1.4 s, success, J = Jb,     J / T = m
    run 2: 1.4 -> 2.3 s, cut off by the 2 s horizon (unfinished)

with m = M[planner] + 0.1 * scenario index + 0.02 * trial and Jb = JB[planner] + 10 * scenario index +
2 * trial. So at 1 s the best is run 0 (run 1 is still going), at 2 s run 1. Cases: with obstacles CA-RRT's
trial 1 has a failed run 0 (no success by 1 s), CEPP's trial 0 a failed run 0 and its trial 1 no success
at all. CE-RRT's J is above CA-RRT's although its J / T is below: the J / T ordering holds, the J one not.
"""

from __future__ import annotations

import json
import math
import sqlite3

import pytest

from sim.app.bench.report import bench_report, load_tables, margin
from sim.app.bench.sweep import SweepConfig, open_results, store_task, write_meta

FREE = ["paper-1", "paper-2"]
OBST = ["paper-1-obstacles", "paper-2-obstacles"]
PLANNERS = ["b-rrt", "ca-rrt", "cepp", "ce-rrt"]
M = {"ce-rrt": 0.40, "ca-rrt": 0.45, "cepp": 0.50, "b-rrt": 0.55}
JB = {"ce-rrt": 33.0, "ca-rrt": 32.0, "cepp": 34.0, "b-rrt": 36.0}
REF = {0: (25.0, 0.38, 24.9), 1: (30.0, 0.45, 29.9)}  # per scenario index: J_ref, (J/T)_ref, lower bound


def _runs(scenario: str, planner: str, trial: int) -> list[tuple]:
    i = (FREE + OBST).index(scenario) % 2
    obst = scenario in OBST
    m = M[planner] + 0.1 * i + 0.02 * trial
    jb = JB[planner] + 10 * i + 2 * trial
    ok0 = ok1 = 1
    j0 = jb + 4
    if not obst and planner == "b-rrt":  # run 0 has the lower J, run 1 the lower J / T
        j0 = jb - 1
    if obst and planner == "ca-rrt" and trial == 1:
        ok0 = 0
    if obst and planner == "cepp":
        ok0, ok1 = 0, int(trial == 0)
    return [(0, 0.0, 0.6, ok0, j0, m + 0.04, 0), (1, 0.6, 1.4, ok1, jb, m, 0), (2, 1.4, 2.3, 0, 5.0, 0.9, 1)]


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    out = tmp_path_factory.mktemp("synthetic")
    cfg = SweepConfig(scenarios=tuple(FREE + OBST), planners=tuple(PLANNERS), deadlines=(1.0, 2.0), trials=2)
    conn = open_results(out / "results.sqlite")
    write_meta(conn, cfg, resume=False)
    for s in FREE + OBST:
        i = (FREE + OBST).index(s) % 2
        j, m, lb = REF[i]
        store_task(
            conn,
            {
                "kind": "reference",
                "scenario": s,
                "has_obstacles": int(s in OBST),
                "lower_bound": lb,
                "lower_bound_rule": "converged",
                "ref_planner": "lattice-astar",
                "ref_success": 1,
                "ref_cost": j,
                "ref_mean_cost": m,
                "ref_length": 2.0 * j / m,
                "ref_duration": j / m,
                "ref_controls": json.dumps([0.0] * 5),
            },
            cfg,
        )
        for p in PLANNERS:
            for t in range(2):
                runs = _runs(s, p, t)
                ok = [r for r in runs if r[3]]
                best = min(ok, key=lambda r: r[5]) if ok else None
                row = {
                    "kind": "trial",
                    "scenario": s,
                    "planner": p,
                    "trial": t,
                    "seed": t,
                    "horizon_s": 2.0,
                    "has_obstacles": int(s in OBST),
                    "runs": runs,
                    "n_runs": 3,
                    "n_success": len(ok),
                    "n_unfinished": 1,
                    "wall_s": 2.3,
                }
                if best:
                    row.update(
                        best_index=best[0],
                        best_cost=best[4],
                        best_mean_cost=best[5],
                        best_controls=json.dumps([0.1] * 8),
                    )
                if p == "cepp" and t == 0:
                    row.update(failure_index=0, failure_controls=json.dumps([0.2] * 8))
                store_task(conn, row, cfg)
    conn.close()
    return out


def test_tables_one_and_two_count_the_trials_and_pair_them(synthetic):
    tb = load_tables(synthetic, floors=False)
    assert tb["budgets"] == ["1s", "2s"]
    ce = tb["table_best_mean_cost_obstacles"]["ce-rrt"]
    assert ce["1s"]["mean"] == pytest.approx(0.50) and ce["2s"]["mean"] == pytest.approx(0.46)
    assert (ce["2s"]["n"], ce["2s"]["of"]) == (4, 4)
    ca = tb["table_best_mean_cost_obstacles"]["ca-rrt"]
    assert (ca["1s"]["n"], ca["1s"]["missing"]) == (2, 2) and ca["1s"]["mean"] == pytest.approx(0.54)
    assert ca["2s"]["n"] == 4 and ca["2s"]["mean"] == pytest.approx(0.51)
    cepp = tb["table_best_mean_cost_obstacles"]["cepp"]
    assert cepp["1s"]["n"] == 0 and math.isnan(cepp["1s"]["mean"])
    assert cepp["2s"]["n"] == 2 and cepp["2s"]["mean"] == pytest.approx(0.55)
    # paired: the same trials at both deadlines (CA-RRT: only trials 0), CEPP none
    pa = tb["table_best_mean_cost_obstacles_paired"]
    assert (pa["ca-rrt"]["n"], pa["ca-rrt"]["of"]) == (2, 4)
    assert pa["ca-rrt"]["1s"]["mean"] == pytest.approx(0.54) and pa["ca-rrt"]["2s"]["mean"] == pytest.approx(0.50)
    assert pa["cepp"]["n"] == 0 and pa["ce-rrt"]["n"] == 4
    # the J version: CE-RRT's J at 2 s without obstacles: trials 33, 35, 43, 45
    assert tb["table_best_cost_free"]["ce-rrt"]["2s"]["mean"] == pytest.approx(39.0)


def test_table_three_the_papers_way_and_the_mean(synthetic):
    tb = load_tables(synthetic, floors=False)
    t3 = tb["table3_obstacles"]["ce-rrt"]  # per scenario trial 0 is best: (0.40, J 33), (0.50, J 43)
    assert t3["scenarios"] == 2 and t3["mean_cost"] == pytest.approx(0.45) and t3["cost"] == pytest.approx(38.0)
    # T = J / (J/T): 82.5 s and 86 s; 2 m/s; t_s = 0.1 s
    assert t3["length"] == pytest.approx((165.0 + 172.0) / 2) and t3["steps"] == pytest.approx((825 + 860) / 2)
    assert t3["J_over_ref"] == pytest.approx((33 / 25 + 43 / 30) / 2)
    assert t3["JT_over_ref"] == pytest.approx((0.40 / 0.38 + 0.50 / 0.45) / 2)
    assert t3["J_over_bound"] == pytest.approx((33 / 24.9 + 43 / 29.9) / 2)
    assert {s: v["trial"] for s, v in t3["per_scenario"].items()} == {s: 0 for s in OBST}
    mean = tb["table3_mean_obstacles"]["ce-rrt"]  # every trial
    assert mean["mean_cost"] == pytest.approx(0.46) and mean["cost"] == pytest.approx(39.0)
    assert mean["J_over_ref"] == pytest.approx(((33 + 35) / 2 / 25 + (43 + 45) / 2 / 30) / 2)
    cepp = tb["table3_obstacles"]["cepp"]  # only trial 0 of each scenario succeeded, by run 1
    assert cepp["scenarios"] == 2 and cepp["mean_cost"] == pytest.approx(0.55)
    ref = tb["table3_obstacles"]["lattice-astar"]
    assert ref["cost"] == pytest.approx(27.5) and ref["J_over_bound"] == pytest.approx((25 / 24.9 + 30 / 29.9) / 2)
    assert ref["steps"] == pytest.approx((round(25 / 0.38 / 0.1) + round(30 / 0.45 / 0.1)) / 2)


def test_table_four_separates_finished_successful_and_cut_off_runs(synthetic):
    t4 = load_tables(synthetic, floors=False)["table4_obstacles"]
    ce, ca, cepp = t4["ce-rrt"]["all"], t4["ca-rrt"]["all"], t4["cepp"]["all"]
    assert (ce["finished"], ce["successes"], ce["cut_off"], ce["success_rate"]) == (8, 8, 4, 1.0)
    assert (ca["finished"], ca["successes"], ca["cut_off"]) == (8, 6, 4) and ca["success_rate"] == 0.75
    assert (cepp["finished"], cepp["successes"], cepp["cut_off"]) == (8, 2, 4) and cepp["success_rate"] == 0.25
    assert t4["cepp"]["paper-1-obstacles"] == {
        "trials": 2,
        "started": 6,
        "finished": 4,
        "successes": 1,
        "cut_off": 2,
        "success_rate": 0.25,
    }
    assert set(load_tables(synthetic, floors=False)["table4_free"]) == set(PLANNERS)


def test_ordering_per_scenario_with_margins(synthetic):
    od = load_tables(synthetic, floors=False)["ordering_free"]
    assert od["claims"] == [[("ce-rrt", "ca-rrt"), ("ca-rrt", "b-rrt")], [("ce-rrt", "cepp")]]
    cell = od["cells"]["best_mean_cost"]["2s"]["paper-1"]
    assert cell["planners"]["ce-rrt"]["mean"] == pytest.approx(0.41) and cell["planners"]["ce-rrt"]["n"] == 2
    chain, cepp = cell["claims"]
    assert chain["holds"] and cepp["holds"]
    m = chain["margins"][0]  # CA-RRT 0.46 vs CE-RRT 0.41; 2 trials each: too few for a standard error
    assert m["rel"] == pytest.approx(0.05 / 0.46) and math.isnan(m["z"])
    three = {"mean": 0.46, "std": 0.02, "n": 3}
    m = margin({"mean": 0.41, "std": 0.01, "n": 3}, three)
    assert m["holds"] and m["z"] == pytest.approx(0.05 / math.sqrt(0.0001 / 3 + 0.0004 / 3))
    # J takes each trial's lowest-J run: B-RRT's run 0 (J 35, 37 on paper-1), not its best-J / T run (36, 38)
    jcell = od["cells"]["min_cost"]["2s"]["paper-1"]["planners"]
    assert jcell["b-rrt"]["mean"] == pytest.approx(36.0) and jcell["ce-rrt"]["mean"] == pytest.approx(34.0)
    tb = load_tables(synthetic, floors=False)
    assert [
        r["best_cost"]
        for r in tb["results"]
        if r["scenario"] == "paper-1" and r["planner"] == "b-rrt" and r["budget"] == "2s"
    ] == [36.0, 38.0]
    # by J, CE-RRT (33 + ...) is above CA-RRT (32 + ...) everywhere: the chain fails in all 4 cells
    summary = {tuple(s["claim"]): (s["holds"], s["evaluated"]) for s in od["summary"]["min_cost"]}
    assert summary[(("ce-rrt", "ca-rrt"), ("ca-rrt", "b-rrt"))] == (0, 4)
    assert summary[(("ce-rrt", "cepp"),)] == (4, 4)
    obst = load_tables(synthetic, floors=False)["ordering_obstacles"]
    assert obst["claims"] == [[("ce-rrt", "ca-rrt"), ("ca-rrt", "b-rrt")]]  # no CEPP claim with obstacles
    assert obst["summary"]["best_mean_cost"][0]["evaluated"] == 4


def test_report_markdown_and_five_small_figures(synthetic):
    pytest.importorskip("matplotlib")
    rep = bench_report(synthetic)
    md = (synthetic / "report.md").read_text()
    for needle in (
        "0.5400 ± 0.0707 (2/4)",
        "Table I-paired",
        "Table III-mean",
        "cut off",
        "success rate",
        "75 %",
        "**no**",
        "J / T floor",
        "not with a J / T optimum",
        "costaware bench paper --scenarios paper-1,paper-2,paper-1-obstacles,paper-2-obstacles",
    ):
        assert needle in md, needle
    assert [p.rsplit("/", 1)[1] for p in rep["figures"]] == [
        "fig1_maps_free.png",
        "fig2_cost_vs_deadline_free.png",
        "fig3_maps_obstacles.png",
        "fig4_cepp_failures.png",
        "fig5_cost_vs_deadline_obstacles.png",
    ]
    for f in rep["figures"]:
        size = (synthetic / f.rsplit("/", 1)[1]).stat().st_size
        assert 2_000 < size < 200_000, (f, size)
    floor = rep["tables"]["jt_floor"]
    assert set(floor) == set(FREE + OBST)
    assert all(0.1 <= v < 0.2 for k, v in floor.items() if k in FREE)  # alpha + min of a map normalised to [0, 1]


def test_results_file_rows_are_what_the_tables_read(synthetic):
    conn = sqlite3.connect(str(synthetic / "results.sqlite"))
    try:
        rows = conn.execute(
            "SELECT budget, n_runs, n_success, n_unfinished FROM results WHERE scenario = "
            "'paper-1-obstacles' AND planner = 'ca-rrt' AND trial = 1 ORDER BY deadline_s"
        ).fetchall()
    finally:
        conn.close()
    assert rows == [("1s", 2, 0, 1), ("2s", 3, 1, 1)]


def test_loiter_check_inserts_closed_loops_that_lower_j_over_t():
    import numpy as np
    from scenario_helpers import cut_down

    from sim.app.bench.report import loiter_check

    sc = cut_down(
        "paper-1", "loiter", goal={"x": -20.0, "y": 0.0, "radius": 1.0}, start={"x": -30.0, "y": 0.0, "theta": 0.0}
    )
    u = np.zeros(46)  # 9.2 m straight east, ending 0.8 m from the goal
    assert sc.objective.plan_metrics(np.array(sc.start), u).reached_goal
    lo = loiter_check(sc, u, loops=10)
    n = round(lo["loop_s"] / sc.car.ts)
    w = 2 * math.pi / lo["loop_s"]
    assert abs(w) <= sc.car.max_turn_rate and n == 41  # the fewest periods that close a circle at 2 m/s
    end = sc.car.rollout(np.array(sc.start), np.full(n, w))[0][-1]
    np.testing.assert_allclose(end, np.array(sc.start) + [0.0, 0.0, 2 * math.pi], atol=1e-9)
    # the loops are feasible and keep the goal, and J / T moves from the plan's towards the loop's mean cost
    assert math.isfinite(lo["mean_cost_loops"])
    lo_jt, hi_jt = sorted([lo["mean_cost"], lo["mean_cost_limit"]])
    assert lo_jt <= lo["mean_cost_loops"] <= hi_jt
