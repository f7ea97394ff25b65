"""A user's validation check: plan my short trip once, drive the plan 300 times on the MuJoCo robot with noisy
actuators, a start offset and the default sensing, and check "P(collision) at most 1 % at 95 % confidence and
the 95th percentile of max tracking error under 10 cm". With 0 collisions in n trials the Clopper-Pearson
upper bound is 1 - 0.025^(1/n) (two-sided 95 %), <= 1 % from n = 368; 300 trials give 1.22 %, so the check
uses the one-sided 95 % bound 1 - 0.05^(1/n) (the 90 % two-sided interval's upper end): 0.99 % at n = 300."""

from pathlib import Path

import costaware as ca

TRIALS = 300


def test_short_trip_is_safe_and_tracked():
    scenario = ca.load_scenario(Path(__file__).with_name("short.toml"))
    plan = ca.plan(scenario, seed=0, runs=1)
    v = ca.validate(
        scenario,
        plan,
        trials=TRIALS,
        vary={"actuator_noise_rad_s": "0:0.5", "offset_x_m": "N(0,0.02)", "offset_y_m": "N(0,0.02)"},
        seed=0,
        workers=2,
    )
    assert len(v.trials) == TRIALS
    collisions = v.intervals["collision"]["k"]
    assert collisions == 0
    upper = 1 - 0.05 ** (1 / TRIALS)  # one-sided 95 % Clopper-Pearson upper bound with 0 collisions
    assert upper <= 0.01
    assert v.summary["max_error_m"]["q95"] < 0.10
