"""The Python API (planner.plan, sim.simulate, sim.record and the costaware alias): what a user's own tests
call, checked for types, determinism, and one-line errors on misuse."""

from __future__ import annotations

import numpy as np
import pytest
from scenario_helpers import scenario_dict

import costaware as ca
import planner
import sim
from planner.model.result import PlanResult
from planner.model.scenario import Scenario, parse_scenario
from planner.protocol import ProtocolResult
from sim.execution.execute import SimResult
from sim.recording import logs


@pytest.fixture(scope="module")
def small() -> Scenario:
    return parse_scenario(scenario_dict(), "api-test")


def test_alias_and_packages_name_the_same_objects():
    for name in ca.__all__:
        owner = planner if name in planner.__all__ else sim
        assert getattr(ca, name) is getattr(owner, name), name
    with pytest.raises(AttributeError):
        ca.no_such_name  # noqa: B018


def test_plan_returns_typed_reproducible_results(small):
    first = ca.plan(small, "b-rrt", runs=2, seed=4)
    again = ca.plan(small, "b-rrt", runs=2, seed=4)
    assert isinstance(first, ProtocolResult) and isinstance(first.best, PlanResult)
    assert len(first.runs) == 2 and first.trial_seed == 4
    np.testing.assert_array_equal(first.best.controls, again.best.controls)  # same machine: bit for bit
    assert first.best.cost == again.best.cost


def test_plan_takes_budget_and_planner_from_the_scenario(small):
    data = scenario_dict(planner={"name": "b-rrt", "runs": 1, "seed": 2})
    result = ca.plan(parse_scenario(data, "api-defaults"))
    assert result.planner == "b-rrt" and len(result.runs) == 1 and result.trial_seed == 2


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"deadline": 1.0, "runs": 1}, "not both"),
        ({"deadline": float("inf")}, "deadline"),
        ({"deadline": 0.0}, "deadline"),
        ({"runs": 0}, "runs"),
        ({"runs": 1.5}, "runs"),
        ({"runs": 1, "planner": "no-such-planner"}, "no-such-planner"),
        ({"runs": 1, "params": {"no_such_param": 1}}, "no_such_param"),
    ],
)
def test_plan_refuses_bad_arguments_in_one_line(small, kwargs, message):
    kwargs = {"planner": "b-rrt"} | kwargs
    with pytest.raises(ValueError, match=message) as err:
        ca.plan(small, **kwargs)
    assert "\n" not in str(err.value)


def test_simulate_accepts_a_result_a_protocol_or_controls(small):
    result = ca.plan(small, "b-rrt", runs=1, seed=0)
    from_protocol = ca.simulate(small, result)
    from_plan = ca.simulate(small, result.best)
    from_controls = ca.simulate(small, result.best.controls)
    assert isinstance(from_protocol, SimResult)
    np.testing.assert_array_equal(from_protocol.pose, from_plan.pose)
    np.testing.assert_array_equal(from_plan.pose, from_controls.pose)
    assert from_plan.plan_cost == result.best.cost and from_controls.plan_cost is None
    assert from_plan.position_error_m.shape == from_plan.time_s.shape  # the per-tick tracking error series
    assert from_plan.max_position_error_m == from_plan.position_error_m.max()
    assert ca.simulate(small, result, mode="open").mode == "open"


def test_simulate_refuses_what_it_cannot_run(small):
    failed = ProtocolResult(planner="b-rrt", trial_seed=0, key="cost", best=None, best_index=None)
    with pytest.raises(ValueError, match="no successful run"):
        ca.simulate(small, failed)
    with pytest.raises(ValueError, match="non-empty"):
        ca.simulate(small, np.zeros((2, 3)))
    with pytest.raises(ValueError, match="mode"):
        ca.simulate(small, np.zeros(5), mode="sideways")


def test_record_writes_a_readable_recording(small, tmp_path):
    result = ca.plan(small, "b-rrt", runs=1, seed=0)
    run = ca.simulate(small, result)
    path = ca.record(tmp_path / "run.rrd", small, plan=result, sim=run)
    assert path.is_file()
    info = logs.show_recording(path)
    assert info["summary"]["J_sim"] == pytest.approx(run.cost)
    assert info["summary"]["J_plan"] == pytest.approx(result.best.cost)
