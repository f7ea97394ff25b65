"""Plug-in planners: the example distribution (examples/plugin) registered through its entry point and run by
every command that takes a planner name, in worker processes too; ``check-planner`` passing it and failing
a broken planner, naming the check; and each way a plug-in can be bad, one line naming its entry point."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from importlib.metadata import entry_points

import numpy as np
import pytest

from planner.model.scenario import parse_scenario
from planner.planners import make_planner, planner_names, register
from planner.planners.base import REGISTRY
from planner.planners.contract import CONTRACT_SCENARIOS, assert_planner, check_planner
from sim.app.cli import main

EXAMPLE = "example-pursuit"


@pytest.fixture(scope="module")
def example():
    """The example plug-in's name. CI installs it (.ci/run, which sets COSTAWARE_REQUIRE_PLUGIN): there, or
    under CI=true, the tests fail without it; elsewhere they skip."""
    if not any(ep.name == EXAMPLE for ep in entry_points(group="costaware.planners")):
        if os.environ.get("COSTAWARE_REQUIRE_PLUGIN") == "1" or os.environ.get("CI") == "true":
            pytest.fail("the example plug-in is not installed: pip install -e examples/plugin (as .ci/run does)")
        pytest.skip("the example plug-in is not installed (pip install -e examples/plugin)")
    return EXAMPLE


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """The contract's 20 m scenario with one obstacle, as a TOML file."""
    path = tmp_path_factory.mktemp("plugin") / "tiny.toml"
    path.write_text(parse_scenario(CONTRACT_SCENARIOS["obstacle"], "tiny").to_toml())
    return str(path)


def test_the_example_is_registered_and_listed(example, capsys):
    assert example in planner_names()
    planner = make_planner(example, n_candidates=16)
    assert type(planner).__module__ == "costaware_example_planner" and planner.params.n_candidates == 16
    assert main(["planners", "--json"]) == 0
    rows = {r["name"]: r for r in json.loads(capsys.readouterr().out)}
    assert rows[example]["origin"] == "plug-in costaware-example-planner 0.1.0"
    assert rows[example]["budget_use"] == "stops" and rows["ce-rrt"]["origin"] == "built-in"


def test_plan_and_sim_with_the_example(example, tiny, tmp_path, capsys):
    out = tmp_path / "plan.json"
    assert main(["plan", tiny, "--planner", example, "--runs", "1", "--json", "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["planner"] == example and summary["success"]
    assert json.loads(out.read_text())["success"]
    assert main(["sim", tiny, "--planner", example, "--runs", "1", "--json", "--no-rrd"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["planner"] == example, doc
    named = tmp_path / "named.toml"  # a scenario whose [planner] table names the plug-in
    named.write_text(parse_scenario({**CONTRACT_SCENARIOS["obstacle"], "planner": {"name": example}}).to_toml())
    assert main(["plan", str(named), "--runs", "1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["planner"] == example
    code = main(["plan", tiny, "--planner", example, "--runs", "1", "--param", "n_candidates=0"])
    assert code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--param n_candidates" in err and EXAMPLE in err


def test_the_sweep_runs_the_example_in_worker_processes(example, tiny, tmp_path, capsys):
    """Two spawned workers build the plug-in by name (each loads it from its entry point)."""
    out = tmp_path / "sweep"
    argv = ["bench", "paper", "--scenarios", tiny, "--planners", f"{example},b-rrt", "--runs", "1"]
    argv += ["--trials", "1", "--workers", "2", "--no-sim", "--no-reference", "--out", str(out)]
    assert main(argv) == 0, capsys.readouterr().err
    import sqlite3

    with sqlite3.connect(out / "results.sqlite") as conn:
        rows = conn.execute("SELECT planner, n_success, error FROM trials ORDER BY planner, trial").fetchall()
    assert [(p, e) for p, _, e in rows] == [("b-rrt", None), (example, None)]
    assert all(s for p, s, _ in rows if p == example)


def test_check_planner_passes_the_example(example, capsys):
    assert main(["check-planner", example]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines and all(line.startswith("pass  ") for line in lines[:-1]), lines
    assert {"pass  budget use stops", "pass  runs in a spawned worker process"} <= set(lines)
    assert lines[-1] == f"{example}: {len(lines) - 1} of {len(lines) - 1} checks passed"
    assert_planner(example, {"n_candidates": 8}, worker=False)  # the pytest helper


@pytest.fixture
def broken():
    """A registered planner that misreports J (twice the objective's) and returns an infeasible plan."""
    from dataclasses import dataclass

    from planner.model.result import result_from_controls

    @dataclass(frozen=True)
    class BrokenParams:
        turns: int = 3

    @register("test-broken", BrokenParams)
    class Broken:
        def __init__(self, params):
            self.params = params

        def plan(self, scenario, rng, budget=None):
            u = np.zeros(int(22.6 * 2 / scenario.car.step_length))  # straight through the obstacle
            r = result_from_controls(self.name, {}, scenario, u, stats={"wall_time_s": 0.0})
            r.cost *= 2.0
            return r

    yield "test-broken"
    del REGISTRY["test-broken"]


def test_check_planner_fails_a_broken_planner_naming_the_check(broken, capsys):
    assert main(["check-planner", broken, "--no-worker"]) == 1
    out = capsys.readouterr().out
    failed = [line for line in out.splitlines() if line.startswith("FAIL  ")]
    assert any(line.startswith("FAIL  objective verifies the result [open]: J ") for line in failed), out
    assert any(line.startswith("FAIL  feasible plan [obstacle]") for line in failed), out
    assert any(line.startswith("FAIL  zero budget gives no plan") for line in failed), out
    assert "pass  registered" in out and "pass  validates its parameters" in out
    checks = {c.name: c for c in check_planner(broken, worker=False)}
    assert not checks["objective verifies the result [open]"].passed and checks["picklable"].passed is False


def test_check_planner_bad_input(capsys):
    assert main(["check-planner", "no-such-planner"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown planner 'no-such-planner'" in err
    assert main(["check-planner", "b-rrt", "--param", "goal_bias=2"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--param goal_bias" in err


# ------------------------------------------------------------------------------------------ bad plug-ins
_BAD_MODULE = """
from dataclasses import dataclass
from planner.planners import register

@dataclass(frozen=True)
class Params:
    n: int = 1

@register("no-plan", Params)
class NoPlan:
    def __init__(self, params):
        self.params = params

class NotRegistered:
    def plan(self, scenario, rng, budget=None):
        raise AssertionError

class Loose:
    n = 1

@register("loose-params", Loose)
class LooseParams:
    def __init__(self, params):
        self.params = params
    def plan(self, scenario, rng, budget=None):
        raise AssertionError

def helper():
    pass
"""

# planner name -> (entry point value, what its line says)
_BAD = {
    "missing-module": (
        "costaware_no_such_module:Planner",
        "cannot import costaware_no_such_module: ModuleNotFoundError",
    ),
    "ce-rrt": ("badplug:NoPlan", "the name is a built-in planner's"),
    "twin": ("badplug:NotRegistered", "the name is also declared by otherplug 2.0"),
    "no-plan": ("badplug:NoPlan", "NoPlan has no plan method"),
    "not-registered": ("badplug:NotRegistered", "NotRegistered is not registered: decorate it"),
    "not-a-class": ("badplug:helper", "not a planner class"),
    "loose-params": ("badplug:LooseParams", "is not a dataclass"),
    "no-attribute": ("badplug:Missing", "cannot load badplug:Missing: AttributeError"),
}

_PROBE = """
import contextlib, io, json, sys, warnings
sys.path.insert(0, {site!r})
from sim.app.cli import main
from planner.planners import plugins
out = {{}}
def run(key, argv):
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
        warnings.showwarning = lambda m, *a, **k: print(f"costaware: warning: {{m}}", file=sys.stderr)
        code = main(argv)
    out[key] = [code, err.getvalue()]
run("builtin", ["plan", {tiny!r}, "--planner", "b-rrt", "--runs", "1"])
out["entry points read"] = plugins._ENTRY_POINTS is not None
for name in {names!r}:
    run(name, ["plan", {tiny!r}, "--planner", name, "--runs", "1"])
run("planner.name", ["plan", {named!r}, "--runs", "1"])
run("list", ["planners"])
print(json.dumps(out))
"""


def _dist(site, name: str, version: str, entries: dict[str, str]) -> None:
    info = site / f"{name}-{version}.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n")
    lines = "\n".join(f"{k} = {v}" for k, v in entries.items())
    (info / "entry_points.txt").write_text(f"[costaware.planners]\n{lines}\n")


def test_bad_plugins_are_one_line_each_and_do_not_stop_other_planners(tmp_path, tiny):
    """A temporary site folder holds two distributions whose entry points are bad in every way the registry
    can tell: a built-in planner runs without a word about them; asking for one by name is one line naming
    its entry point and distribution, exit 2; listing warns once per bad plug-in and lists the rest."""
    site = tmp_path / "site"
    site.mkdir()
    (site / "badplug.py").write_text(textwrap.dedent(_BAD_MODULE))
    _dist(site, "badplug", "1.0", {name: value for name, (value, _) in _BAD.items()})
    _dist(site, "otherplug", "2.0", {"twin": "badplug:NotRegistered"})
    named = tmp_path / "named.toml"
    named.write_text(parse_scenario({**CONTRACT_SCENARIOS["obstacle"], "planner": {"name": "no-plan"}}).to_toml())
    code = _PROBE.format(site=str(site), tiny=tiny, named=str(named), names=[n for n in _BAD if n != "ce-rrt"])
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    assert out.pop("builtin") == [0, ""] and out.pop("entry points read") is False
    code, err = out.pop("planner.name")  # the scenario's error, naming its key
    assert code == 2 and err.count("\n") == 1 and "planner.name" in err and "NoPlan has no plan method" in err, err
    code, listing = out.pop("list")
    assert code == 0
    for name, (value, says) in _BAD.items():
        head = f"plug-in planner {name!r} (entry point {name} = {value} of distribution badplug 1.0): "
        if name != "ce-rrt":  # the built-in's name stays the built-in planner
            code, err = out[name]
            assert code == 2 and err.count("\n") == 1, (name, err)
            assert err.startswith(f"costaware: error: --planner: {head}") and says in err, (name, err)
        warned = [line for line in listing.splitlines() if head in line]
        assert len(warned) == 1 and warned[0].startswith("costaware: warning: ") and says in warned[0], name
        assert warned[0].endswith("; left out")
    assert listing.count("\n") == len(_BAD)  # the twin of otherplug is the same line
