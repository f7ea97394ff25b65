"""The robot senses its own pose (sim.execution.sensing): the EKF is consistent, ideal sensing is the truth,
every bad sensing input is refused in one line, latency delays the command by whole ticks, and a fix dropout of 1
uses no fixes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.stats import chi2
from sim_fixtures import SPEED_MPS, TS_S, random_smooth_plan, running_cost, synthetic_world

from planner.model.dubins import wrap_angle
from sim.app.cli import main
from sim.execution.control import kanayama_control_scalar
from sim.execution.execute import execute, reference_rollout
from sim.execution.sensing import Sensing

SEEDS = 30
PLAN_S = 8.0


def _run(sensing: Sensing, duration_s: float = PLAN_S, **kw):
    start, u = random_smooth_plan(duration_s=duration_s)
    return execute(
        synthetic_world(),
        running_cost,
        start,
        u,
        TS_S,
        SPEED_MPS,
        goal=(1e3, 1e3),  # never reached: every run lasts the whole plan
        goal_radius=0.5,
        settle_s=0.0,
        sensing=sensing,
        **kw,
    )


def _nees(r) -> np.ndarray:
    e = np.column_stack([r.est_pose[:, :2] - r.pose[:, :2], wrap_angle(r.est_pose[:, 2] - r.pose[:, 2])])
    return np.einsum("ni,nij,nj->n", e, np.linalg.inv(r.est_cov), e)


def test_ekf_is_consistent_over_seeds():
    """ANEES (x, y, theta) of 30 seeded 8 s runs of a hard-turning plan, default sensing: its time average lies in
    the two-sided 95 % chi-square band of 30 x 3 degrees of freedom, and so does ANEES at >= 80 % of the ticks
    (measured: time average 2.86, 97.9 % of the ticks in the band [2.19, 3.94])."""
    nees = [_nees(_run(Sensing(seed=s))) for s in range(SEEDS)]
    n = min(map(len, nees))
    anees = np.mean([x[:n] for x in nees], axis=0)
    lo, hi = chi2.ppf([0.025, 0.975], 3 * SEEDS) / SEEDS
    assert lo <= anees.mean() <= hi, (anees.mean(), lo, hi)
    assert np.mean((anees >= lo) & (anees <= hi)) >= 0.8


def test_ideal_is_the_truth_and_ignores_the_other_fields():
    ideal = _run(Sensing(mode="ideal"), duration_s=3.0)
    noisy = _run(Sensing(mode="ideal", fix_noise_m=1.0, gyro_noise_rad_s=1.0, latency_s=0.2, seed=5), duration_s=3.0)
    assert ideal.sensing == "ideal" and ideal.est_cov is None
    assert np.array_equal(ideal.est_pose, ideal.pose) and not ideal.estimation_error_m.any()
    assert ideal.max_estimation_error_m == 0.0 and ideal.rms_estimation_error_m == 0.0
    assert np.array_equal(noisy.pose, ideal.pose) and np.array_equal(noisy.wheel_cmd_rad_s, ideal.wheel_cmd_rad_s)


def test_default_is_the_ekf_and_errors_are_against_the_truth():
    r = _run(None, duration_s=3.0)
    assert r.sensing == "ekf" and r.est_cov.shape == (len(r.pose), 3, 3)
    ref = r.ref_pose
    assert np.allclose(r.position_error_m, np.hypot(*(r.pose[:, :2] - ref[:, :2]).T))
    assert np.allclose(r.estimation_error_m, np.hypot(*(r.est_pose[:, :2] - r.pose[:, :2]).T))
    assert 0 < r.max_estimation_error_m < 0.1 and r.rms_estimation_error_m <= r.max_estimation_error_m
    same = _run(Sensing(), duration_s=3.0)
    assert np.array_equal(same.pose, r.pose)  # seeded: the same run again
    other = _run(Sensing(seed=1), duration_s=3.0)
    assert not np.array_equal(other.est_pose, r.est_pose)


@pytest.mark.parametrize("latency_s, ticks", [(0.0, 0), (0.03, 3), (0.052, 5)])
def test_latency_delays_the_command_by_whole_ticks(latency_s, ticks):
    """The command applied at tick i was computed at tick j = i - ticks: the Kanayama law on the reference of tick i
    and the estimate of tick j predicted forward (unicycle, midpoint rule, nominal wheels) through the commands
    applied at ticks j .. i - 1 (latency compensation); before that, the plan's feed-forward."""
    r = _run(Sensing(latency_s=latency_s), duration_s=2.0)
    start, u = random_smooth_plan(duration_s=2.0)
    t = r.time_s
    x, y, th, v, w = reference_rollout(start, u, TS_S, SPEED_MPS, t)
    rr_, lw, dt = 0.065, 0.26, 0.01  # the nominal wheel radius and track (models/diffdrive.xml), control tick
    for i in range(len(t) - 1):
        j = i - ticks
        if j < 0:
            v_c, w_c = v[i], w[i]
        else:
            ex, ey, eth = r.est_pose[j]
            for c_l, c_r in np.clip(r.wheel_cmd_rad_s[j:i], -45.0, 45.0):
                ds, dth = 0.5 * rr_ * (c_l + c_r) * dt, rr_ * (c_r - c_l) / lw * dt
                ex, ey, eth = ex + ds * np.cos(eth + 0.5 * dth), ey + ds * np.sin(eth + 0.5 * dth), eth + dth
            v_c, w_c = kanayama_control_scalar(x[i], y[i], th[i], v[i], w[i], ex, ey, eth, _gains())
        expect = ((v_c - 0.5 * lw * w_c) / rr_, (v_c + 0.5 * lw * w_c) / rr_)
        assert r.wheel_cmd_rad_s[i] == pytest.approx(expect, abs=1e-9), i


def _gains():
    from sim.execution.control import DEFAULT_GAINS

    return DEFAULT_GAINS


def test_fix_dropout_one_uses_no_fixes():
    none = _run(Sensing(fix_dropout=1.0), duration_s=3.0)
    dead = _run(Sensing(fix_rate_hz=0.0), duration_s=3.0)
    some = _run(Sensing(), duration_s=3.0)
    assert none.fixes_used == 0 and none.fixes_lost == 16  # 5 Hz at ticks 0, 20, ..., 300
    assert dead.fixes_used == dead.fixes_lost == 0
    assert some.fixes_used > 10
    # every fix lost: the run is the dead-reckoned one (the other streams do not depend on the fixes), and the
    # covariance only grows
    assert np.array_equal(none.est_pose, dead.est_pose) and np.array_equal(none.pose, dead.pose)
    assert np.all(np.diff(np.trace(none.est_cov, axis1=1, axis2=2)) >= -1e-15)
    assert not np.array_equal(some.est_pose, dead.est_pose)


BAD = [
    ("mode", "kalman"),
    ("encoder_cpr", 0),
    ("encoder_cpr", 10.5),
    ("encoder_noise_counts", -1.0),
    ("gyro_noise_rad_s", -0.1),
    ("gyro_bias_rad_s", float("nan")),
    ("fix_rate_hz", -1.0),
    ("fix_noise_m", -0.02),
    ("fix_dropout", 1.5),
    ("fix_dropout", -0.1),
    ("latency_s", -0.01),
    ("latency_s", float("inf")),
    ("initial_position_std_m", -1.0),
    ("initial_heading_std_rad", "x"),
    ("seed", -1),
]


@pytest.mark.parametrize("name, value", BAD)
def test_bad_sensing_is_one_line_naming_the_field(name, value):
    with pytest.raises(ValueError) as exc:
        Sensing(**{name: value})
    text = str(exc.value)
    assert text.startswith(f"{name}: ") and "\n" not in text


def test_sensing_fields_have_units_or_are_known():
    names = [f.name for f in dataclasses.fields(Sensing)]
    assert names[0] == "mode" and names[-1] == "seed"
    for n in names[1:-1]:
        assert n.endswith(("_m", "_s", "_hz", "_rad_s", "_rad", "_counts", "_cpr", "dropout")), n


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--sensing", "kalman"], "--sensing"),
        (["--sense", "fix_dropout=2"], "--sense fix_dropout"),
        (["--sense", "warp=1"], "--sense: unknown sensing parameter 'warp'"),
        (["--sense", "latency_s=abc"], "--sense latency_s: expected a number"),
        (["--sense", "gyro_noise_rad_s"], "--sense: expected KEY=VALUE"),
        (["--sense", "encoder_cpr=0"], "--sense encoder_cpr"),
    ],
)
def test_cli_bad_sensing_is_exit_2_one_line(argv, needle, capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        code = main(["sim", "--no-rrd", "--runs", "1", *argv])
        raise SystemExit(code)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) <= 2, err  # argparse prints its usage line above the message


def test_cli_sensing_reaches_the_run(tmp_path, capsys):
    plan = tmp_path / "plan.json"
    assert main(["plan", "paper-2-obstacles", "--planner", "lattice-astar", "--runs", "1", "--out", str(plan)]) == 0
    capsys.readouterr()
    assert main(["sim", "paper-2-obstacles", "--plan", str(plan), "--no-rrd", "--json", "--sensing", "ideal"]) == 0
    import json

    ideal = json.loads(capsys.readouterr().out)
    assert ideal["sensing"] == "ideal" and ideal["max_estimation_error_m"] == 0.0
    argv = ["sim", "paper-2-obstacles", "--plan", str(plan), "--no-rrd", "--json", "--sense", "fix_noise_m=0.05"]
    assert main(argv) == 0
    ekf = json.loads(capsys.readouterr().out)
    assert ekf["sensing"] == "ekf" and 0 < ekf["max_estimation_error_m"] < 0.3


def test_compiled_filter_matches_the_numpy_reference(monkeypatch):
    """The compiled EKF (the default) against the numpy reference (predict_reference, update_reference) over whole
    closed-loop runs of default sensing, three seeds: the estimate and the truth agree to 1e-12 relative, the pose
    covariance to 1e-12 relative (measured: estimate and truth bit for bit, covariance 2e-16: the 6 x 6 products
    are summed in another order than numpy's BLAS)."""
    from sim.execution.sensing import PoseEstimator

    for seed in range(3):
        monkeypatch.setattr(PoseEstimator, "compiled", False)
        ref = _run(Sensing(seed=seed), duration_s=4.0)
        monkeypatch.setattr(PoseEstimator, "compiled", True)
        fast = _run(Sensing(seed=seed), duration_s=4.0)
        assert fast.fixes_used == ref.fixes_used > 0 and len(fast.pose) == len(ref.pose)
        np.testing.assert_allclose(fast.est_pose, ref.est_pose, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(fast.pose, ref.pose, rtol=1e-12, atol=1e-12)
        scale = np.abs(ref.est_cov).max(axis=(1, 2))[:, None, None]
        assert np.abs(fast.est_cov - ref.est_cov).max() <= 1e-12 * scale.max()
        assert np.all(np.abs(fast.est_cov - ref.est_cov) <= 1e-12 * scale)


def test_compiled_filter_steps_match_the_reference_on_random_inputs():
    """One predict and one fix update from random states and covariances, wide odometry and gyro readings (sideslip
    clamp included): the compiled functions equal the numpy reference to 1e-12 relative."""
    from sim.execution.sensing import _predict_compiled, _update_compiled, predict_reference, update_reference

    rng = np.random.default_rng(7)
    prm = np.array([0.01, 0.5, 3e-9, 0.0025, 4e-4])
    for _ in range(200):
        state = rng.normal(size=6) * (10.0, 10.0, 3.0, 0.01, 0.02, 0.05)
        a = rng.normal(size=(6, 6))
        P = a @ a.T * 1e-3 + np.eye(6) * 1e-6
        d_l, d_r, gyro = rng.normal(0.02, 0.01), rng.normal(0.02, 0.01), rng.normal(0.0, 3.0)
        s_ref, p_ref = predict_reference(state, P, d_l, d_r, gyro, prm)
        s_c, p_c = state.copy(), P.copy()
        _predict_compiled(s_c, p_c, d_l, d_r, gyro, prm)
        assert np.array_equal(s_c, s_ref)
        np.testing.assert_allclose(p_c, p_ref, rtol=0, atol=1e-12 * np.abs(p_ref).max())
        z = state[:2] + rng.normal(size=2) * 0.05
        s_ref, p_ref = update_reference(s_c, p_c, z, prm)
        _update_compiled(s_c, p_c, z[0], z[1], prm)
        np.testing.assert_allclose(s_c, s_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(p_c, p_ref, rtol=0, atol=1e-12 * np.abs(p_ref).max())


def _short_offset_run(seed: int, offset_y_m: float, **kw):
    """short.toml's plan (test_terrain_sim.SHORT_U) at 2 m/s on the plane, started offset_y_m to the side."""
    from test_terrain_sim import SHORT_U

    from planner.model.world import Workspace, World
    from sim.execution.execute import Perturbation

    world = World(Workspace(-10.0, 28.0, -10.0, 22.0), (), zone_radius=0.5)
    pert = Perturbation(offset_y_m=offset_y_m)
    cost = lambda p: np.ones(len(p))  # noqa: E731
    return execute(world, cost, (2.0, 3.0, 0.35), SHORT_U, 0.1, 2.0, goal=(13.0, 7.0), goal_radius=1.0,
                   settle_s=4.0, perturbation=pert, **kw)  # fmt: skip


@pytest.mark.parametrize("offset_y_m", [-0.4, 0.4])
@pytest.mark.parametrize("seed", range(6))
def test_closed_loop_converges_from_a_start_offset(seed, offset_y_m):
    """Default sensing (EKF, 20 ms latency), 0.4 m start offset on either side: the run converges to the path.
    Measured, seeds 0-19, both sides: worst error after 2 s 0.040 m. It needs both the latency compensation
    (without it 17 of 20 -0.4 m runs miss the goal) and the saturation rule (clipping each wheel instead, 3 of
    the 40 wind up and diverge: short.toml's first turn leaves little headroom below the wheel limit). Bound
    0.1 m."""
    r = _short_offset_run(seed, offset_y_m, sensing=Sensing(seed=seed))
    assert r.reached_goal and not r.collided
    assert r.position_error_m[r.time_s >= 2.0].max() <= 0.1


@pytest.mark.parametrize("sensing", [Sensing(latency_s=0.0), Sensing(mode="ideal")], ids=["latency0", "ideal"])
def test_no_latency_runs_never_call_the_predictor(sensing, monkeypatch):
    """With no latency the predictor is never called and the run is bit for bit what it was without it."""
    a = _short_offset_run(0, 0.3, sensing=sensing)

    def boom(*_a, **_k):
        raise AssertionError("the latency predictor ran with no latency")

    monkeypatch.setattr("sim.execution.execute._predict_through_latency", boom)
    b = _short_offset_run(0, 0.3, sensing=sensing)
    for name in ("pose", "wheel_cmd_rad_s", "est_pose"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert a.cost == b.cost and a.energy_j == b.energy_j
