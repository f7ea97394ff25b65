"""A user's own tracking check, as the README shows it: plan on my scenario, drive the plan on the MuJoCo
robot closed loop, and check the robot followed it and paid what the planner promised."""

from pathlib import Path

import costaware as ca


def test_yard_plan_is_tracked():
    scenario = ca.load_scenario(Path(__file__).with_name("yard.toml"))
    run = ca.simulate(scenario, ca.plan(scenario, seed=0))  # the default sensing: EKF estimate, 20 ms latency
    # measured over 20 sensing seeds: max error <= 0.0345 m, RMS <= 0.0146 m, |J_sim / J_plan - 1| <= 3.6e-4
    assert run.reached_goal and not run.collided
    assert run.max_position_error_m < 0.05 and run.rms_position_error_m < 0.02
    assert abs(run.cost / run.plan_cost - 1) < 0.01
