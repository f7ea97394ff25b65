"""A user's tracking check on another robot: the short trip of short.toml on the heavier, wider cart of
models/heavy.xml (cart.toml's [robot] model = "heavy"), planned, driven closed loop and checked."""

from pathlib import Path

import costaware as ca


def test_cart_plan_is_tracked():
    scenario = ca.load_scenario(Path(__file__).with_name("cart.toml"))
    run = ca.simulate(scenario, ca.plan(scenario, seed=0))  # the default sensing: EKF estimate, 20 ms latency
    # measured over sensing seeds 0-2: max error <= 0.0307 m, RMS <= 0.0158 m, |J_sim / J_plan - 1| <= 4.1e-4
    # (the same plan on models/diffdrive.xml: <= 0.0312 m, <= 0.0160 m, <= 4.9e-4)
    assert run.reached_goal and not run.collided
    assert run.max_position_error_m < 0.05 and run.rms_position_error_m < 0.02
    assert abs(run.cost / run.plan_cost - 1) < 0.01
