"""The anytime benchmark: how tasks follow each planner's declared budget use, the shortcut for planners
whose budget only stops them (checked against separate trials on a deterministic clock), the report, and
the command line (bad input, resume), and a campaign on a Dask cluster against the same campaign run here."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scenario_helpers import scenario_dict

from planner.planners import make_planner, planner_names
from planner.planners.base import BUDGET_USES, budget_use
from planner.protocol import run_until
from sim.app.bench.anytime import Task, estimate_wall_s, make_report, plan_tasks, run_task, summarize
from sim.app.cli import main


@pytest.fixture(scope="module")
def tiny_toml(tmp_path_factory):
    """A 20 m workspace with one obstacle: a lower bound in a fraction of a second."""
    from planner.model.scenario import parse_scenario

    sc = parse_scenario(scenario_dict(name="tiny"), "tiny")
    path = tmp_path_factory.mktemp("tiny") / "tiny.toml"
    path.write_text(sc.to_toml())
    return str(path)


class FakeClock:
    """Advances 1 ms at every reading: timing that depends only on what the planner does."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        self.t += 1e-3
        return self.t


def test_every_registered_planner_declares_a_known_budget_use():
    for name in planner_names():
        assert budget_use(make_planner(name)) in BUDGET_USES
    assert budget_use(make_planner("ce-rrt-refined")) == "schedules"
    assert budget_use(make_planner("lattice-astar")) == "stops"
    assert budget_use(make_planner("lattice-astar-refined")) == "schedules"


def test_tasks_follow_the_declared_budget_use():
    tasks = plan_tasks(["smooth-1"], ["ce-rrt", "ce-rrt-refined"], [2, 0.5, 1], [0, 1])
    by = {}
    for t in tasks:
        by.setdefault(t.planner, []).append(t)
    assert [t.budgets for t in by["ce-rrt"]] == [(0.5, 1.0, 2.0)] * 2  # one trial serves every budget
    assert sorted(t.budgets for t in by["ce-rrt-refined"]) == [(0.5,), (0.5,), (1.0,), (1.0,), (2.0,), (2.0,)]
    assert len({t.key for t in tasks}) == len(tasks)
    assert estimate_wall_s(tasks, workers=2) > 0
    with pytest.raises(ValueError, match="unknown planner"):
        plan_tasks(["smooth-1"], ["no-such-planner"], [1], [0])


@pytest.mark.parametrize("name", sorted(n for n in planner_names() if budget_use(make_planner(n)) == "stops"))
def test_stops_shortcut_equals_a_separate_trial(name):
    """For "stops" planners, the best run ended by t in a long trial is what a trial with deadline t returns."""
    from planner.model.scenario import parse_scenario

    tiny = parse_scenario(scenario_dict(name="tiny"), "tiny")
    runs = 2 if name.startswith("lattice") else 3
    long = run_until(make_planner(name), tiny, 7, deadline_s=1e9, runs=runs, clock=FakeClock())
    ends = [r.end_s for r in long.runs]
    for b in (ends[0] - 1e-4, (ends[0] + ends[1]) / 2, ends[-1] + 1e-4):
        short = run_until(make_planner(name), tiny, 7, deadline_s=b, clock=FakeClock())
        expect = long.best_at(b)
        got = short.best.cost if short.best is not None else float("nan")
        assert (np.isnan(expect) and np.isnan(got)) or got == expect, (b, ends)
        assert [r.success for r in short.runs if r.end_s <= b] == [r.success for r in long.runs if r.end_s <= b]


def test_summary_counts_successes_and_routes():
    rows = []
    for seed, (cost, route) in enumerate([(10.0, "(1,)"), (11.0, "(0,)"), (None, None)]):
        rows.append(
            {
                "scenario": "s",
                "planner": "p",
                "seed": seed,
                "budget_s": 1.0,
                "cost": cost,
                "ratio": None if cost is None else cost / 9.0,
                "route": route,
                "load_avg_1min": 1.0,
            }
        )
    rows.append(
        {
            "scenario": "s",
            "planner": "q",
            "seed": 0,
            "budget_s": 1.0,
            "cost": 10.5,
            "ratio": 10.5 / 9,
            "route": "(1,)",
            "load_avg_1min": 1.5,
        }
    )
    summary = summarize(rows)
    cell = {c["planner"]: c for c in summary["cells"]}
    assert cell["p"]["successes"] == 2 and cell["p"]["seeds"] == 3
    assert cell["p"]["median_ratio"] == pytest.approx(10.5 / 9)
    assert cell["p"]["best_route"] == "(1,)" and cell["p"]["best_route_hits"] == 1
    assert cell["p"]["distinct_routes"] == 2 and cell["q"]["best_route_hits"] == 1
    assert summary["planners"]["p"]["1"]["all_seeds"] == 0 and summary["planners"]["q"]["1"]["all_seeds"] == 1


def test_report_sets_the_best_peer_against_the_default_planner(tmp_path):
    """The report's peer section divides the cheapest peer's median by the default planner's, per kind
    (refined, plain), and counts the cells a peer wins; the plots draw J / bound - 1 on a log axis."""
    costs = {  # planner: J per seed, at both budgets; lower bound 10
        "geodesic-refined": [10.1, 10.1, 10.2],
        "ompl-rrtstar": [12.0, 11.0, 13.0],
        "ompl-bitstar": [10.5, 10.6, 10.4],
        "ompl-bitstar-refined": [10.05, 10.0, 10.1],
        "ompl-fmt-refined": [10.3, 10.3, 10.3],
    }
    rows = [
        {
            "scenario": "s",
            "planner": planner,
            "seed": seed,
            "budget_s": budget,
            "cost": cost,
            "ratio": cost / 10.0,
            "route": "()",
            "load_avg_1min": 1.0,
            "lower_bound": 10.0,
            "task": f"s|{planner}|{seed}",
        }
        for planner, js in costs.items()
        for seed, cost in enumerate(js)
        for budget in (1.0, 10.0)
    ]
    (tmp_path / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (tmp_path / "bounds.json").write_text(json.dumps({"s": {"lower_bound": 10.0, "correction": -0.02}}))
    made = make_report(tmp_path)
    table = (tmp_path / "table.md").read_text()
    section = table[table.index("## The best OMPL peer against geodesic-refined") :].split("\n## ")[0]
    row = next(line for line in section.splitlines() if line.startswith("| s |"))
    # refined: bitstar-refined's median 10.05 over 10.1; plain: bitstar's 10.5 over 10.1
    assert row == "| s | 0.9950 (bitstar) | 0.9950 (bitstar) | 1.0396 (bitstar) | 1.0396 (bitstar) |"
    assert "refined 2 of 2, plain 0 of 2" in section
    assert (tmp_path / "plots" / "overview.png").is_file() and len(made["plots"]) == 2


def test_run_task_rows_per_budget(tiny_toml):
    rows = run_task(Task(tiny_toml, "ce-rrt", 0, (0.3, 1.0), "stops"), bound=1.0)
    assert [r["budget_s"] for r in rows] == [0.3, 1.0]
    assert rows[0]["runs"] <= rows[1]["runs"]
    if rows[0]["cost"] is not None:
        assert rows[1]["cost"] <= rows[0]["cost"]
    for r in rows:
        assert (r["cost"] is None) == (r["ratio"] is None) and r["load_avg_1min"] is not None


def test_run_task_anytime_peer_uses_its_curve(tiny_toml):
    pytest.importorskip("ompl", reason="ompl not installed (the peers extra)")
    rows = run_task(Task(tiny_toml, "ompl-rrtstar", 0, (0.8, 2.0), "anytime"), bound=1.0)
    assert [r["runs"] for r in rows] == [1, 1]
    costs = [r["cost"] for r in rows]
    if costs[0] is not None:
        assert costs[1] <= costs[0] and rows[0]["route"] is not None


def test_cli_campaign_resume_and_bad_input(tiny_toml, tmp_path, capsys):
    out = tmp_path / "any"
    args = [
        "bench",
        "anytime",
        "--scenarios",
        tiny_toml,
        "--planners",
        "ce-rrt,ce-rrt-refined",
        "--budgets",
        "0.3,0.6",
        "--seeds",
        "1",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    rows = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert len(rows) == 4 and {r["planner"] for r in rows} == {"ce-rrt", "ce-rrt-refined"}
    table = (out / "table.md").read_text()
    assert "ce-rrt-refined" in table and "Budget 0.6 s" in table
    assert (out / "summary.json").is_file() and (out / "plots" / "overview.png").is_file()
    assert main([*args, "--resume"]) == 0
    assert "0 tasks run, 3 already done" in capsys.readouterr().out
    for bad, word in (
        (["--planners", "nope"], "--planners"),
        (["--budgets", "0,-1"], "--budgets"),
        (["--seeds", "0"], "--seeds"),
        (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "--scheduler"),
        ([], "already holds"),
    ):
        capsys.readouterr()
        assert main([*args, *bad]) == 2
        err = capsys.readouterr().err
        assert word in err and len(err.strip().splitlines()) == 1


# Fields of a row that do not depend on how long anything took; for a planner whose every run returns the same
# plan (lattice-astar: a deterministic search, which the budget only stops), the plan's too, where both found it.
IDENTITY = ("task", "scenario", "planner", "seed", "budget_s", "budget_use", "lower_bound")
PLAN_FIELDS = ("cost", "ratio", "route")


def _campaign(folder) -> tuple[dict, dict]:
    lines = (folder / "results.jsonl").read_text().splitlines()
    bounds = json.loads((folder / "bounds.json").read_text())
    return {(r["task"], r["budget_s"]): r for r in map(json.loads, lines)}, bounds


def test_dask_campaign_matches_the_local_one(tiny_toml, dask_scheduler, tmp_path, monkeypatch, capsys):
    """``bench anytime --scheduler`` on a real cluster (tests/dask_fixtures.py) runs the local campaign's tasks
    and writes the same rows and bounds. The budgets are wall-clock deadlines (the command has no run-count
    budget), so what is compared is what does not depend on timing: the task list, the lower bound, each
    row's identity, and the plan of lattice-astar (every run the same search) wherever both campaigns had
    found it by the budget. The scenario is named by a path relative to this folder, which the worker (in a
    folder of its own) cannot read as given."""
    from pathlib import Path

    monkeypatch.chdir(Path(tiny_toml).parent)
    args = ["bench", "anytime", "--scenarios", "tiny.toml", "--planners", "lattice-astar", "--budgets", "1,3"]
    args += ["--seeds", "2"]
    assert main([*args, "--out", str(tmp_path / "local")]) == 0
    assert main([*args, "--scheduler", dask_scheduler, "--out", str(tmp_path / "dask")]) == 0
    assert "2 tasks run, 0 already done, 0 errors" in capsys.readouterr().out
    (local, local_bounds), (dask, dask_bounds) = _campaign(tmp_path / "local"), _campaign(tmp_path / "dask")
    assert len(local) == 4 and local.keys() == dask.keys()
    assert local_bounds.keys() == dask_bounds.keys() == {"tiny.toml"}
    assert local_bounds["tiny.toml"]["lower_bound"] == dask_bounds["tiny.toml"]["lower_bound"]
    assert local_bounds["tiny.toml"]["rule"] == dask_bounds["tiny.toml"]["rule"]
    for key, row in local.items():
        other = dask[key]
        assert [row[f] for f in IDENTITY] == [other[f] for f in IDENTITY], key
        assert row["runs"] >= row["successes"] and other["runs"] >= other["successes"]
        if row["success"] and other["success"]:
            assert [row[f] for f in PLAN_FIELDS] == [other[f] for f in PLAN_FIELDS], key
    config = json.loads((tmp_path / "dask" / "config.json").read_text())[-1]
    assert config["scheduler"] == dask_scheduler and config["workers"] == 1
    assert f"of the Dask cluster {dask_scheduler}" in (tmp_path / "dask" / "table.md").read_text()
    capsys.readouterr()
    assert main([*args, "--scheduler", dask_scheduler, "--out", str(tmp_path / "dask"), "--resume"]) == 0
    assert "0 tasks run, 2 already done" in capsys.readouterr().out


def test_a_worker_compiles_the_kernels_before_its_first_task():
    """The first job of a process compiles (or loads) every kernel a planner would otherwise compile at its
    first use inside a deadline; later jobs do not repeat it."""
    from planner.model import kernel
    from sim.app.bench import anytime

    anytime._warm_up()
    assert set(kernel.WARM_PARTS) <= set(kernel._WARM) and anytime._WARMED == [True]
    anytime._warm_up()
    assert anytime._WARMED == [True]
