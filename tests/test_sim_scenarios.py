"""The users' tracking-error checks: planner outputs executed closed loop on the MuJoCo robot.

For every `paper` scenario with obstacles and the default `smooth` scenario, a CE-RRT plan (fixed seed,
one run: reproducible) and the lattice reference plan must reach the goal without collision, with
max position error <= 0.06 m, RMS <= 0.02 m and |J_sim - J_plan| / J_plan <= 2 %. Open-loop error is
computed and printed (run with -s to see it); its bound is generous and stated below.
Select the quick half with `-m "not slow"` (the lattice cases are marked slow).
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from planner.model.scenario import DEFAULT_SCENARIO, load_scenario, scenario_sets
from planner.planners import make_planner
from planner.protocol import run_until
from sim.execution.simulate import simulate

SCENARIOS = [n for n in scenario_sets()["paper"] if n.endswith("-obstacles")] + [DEFAULT_SCENARIO]
# With the default sensing (EKF, 20 ms latency; the tracking error against the true pose), measured over 10 sensing
# seeds of each ce-rrt plan on paper-1..5-obstacles and smooth-1: max error <= 0.0454 m (smooth-1), RMS <= 0.0112 m,
# dJ <= 1.5e-3; the max bound is 0.06 m (1.32x the worst seed; with ideal sensing these plans track to 1-2 cm).
MAX_ERR_M, RMS_ERR_M, REL_J = 0.06, 0.02, 0.02
# Open loop the robot drifts (turn rate lags every change of command); over a 60-90 s plan on these
# maps it was measured at 1-6 m. The bound only guards against a broken feed-forward path.
OPEN_LOOP_MAX_ERR_M = 25.0


@functools.cache
def plan_for(scenario_name: str, planner: str):
    sc = load_scenario(scenario_name)
    proto = run_until(make_planner(planner), sc, 0, runs=1)
    assert proto.best is not None, f"{planner} found no plan on {scenario_name} with seed 0"
    return sc, proto.best


def check_closed_loop(scenario_name: str, planner: str) -> None:
    sc, plan = plan_for(scenario_name, planner)
    res = simulate(sc, plan.controls)
    rel = abs(res.cost - plan.cost) / plan.cost
    print(
        f"\n{scenario_name} {planner}: closed loop max {res.max_position_error_m:.4f} m, "
        f"rms {res.rms_position_error_m:.4f} m, dJ {100 * rel:.3f} %, clearance {res.min_clearance_m:.3f} m, "
        f"RTF {res.real_time_factor:.0f}x"
    )
    assert res.reached_goal and not res.collided, res.summary()
    assert res.max_position_error_m <= MAX_ERR_M
    assert res.rms_position_error_m <= RMS_ERR_M
    assert rel <= REL_J
    assert len(res.time_s) == len(res.pose) == len(res.position_error_m)


@pytest.mark.parametrize("scenario_name", SCENARIOS)
def test_ce_rrt_plan_tracks_closed_loop(scenario_name):
    check_closed_loop(scenario_name, "ce-rrt")


@pytest.mark.slow
@pytest.mark.parametrize("scenario_name", SCENARIOS)
def test_lattice_reference_tracks_closed_loop(scenario_name):
    check_closed_loop(scenario_name, "lattice-astar")


@pytest.mark.parametrize("scenario_name", [DEFAULT_SCENARIO, "paper-1-obstacles"])
def test_open_loop_error_is_reported(scenario_name):
    sc, plan = plan_for(scenario_name, "ce-rrt")
    res = simulate(sc, plan.controls, mode="open")
    print(
        f"\n{scenario_name} ce-rrt: OPEN loop max {res.max_position_error_m:.3f} m, "
        f"rms {res.rms_position_error_m:.3f} m, final {res.final_position_error_m:.3f} m, "
        f"reached goal {res.reached_goal}, collided {res.collided}"
    )
    assert np.isfinite(res.max_position_error_m)
    assert res.max_position_error_m <= OPEN_LOOP_MAX_ERR_M
