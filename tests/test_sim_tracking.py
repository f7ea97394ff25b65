"""MuJoCo execution of kinematic Dubins plans: tracking, cost, perturbations, collisions.

Run with:  cd /work/main && /work/venv/bin/python -m pytest tests/test_sim_tracking.py -s
(-s shows the measured errors printed by the tests). The real-time factor is a wall-clock figure, so it
is a benchmark, not a test: ``costaware bench perf`` reports it ("simulation").
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from sim_fixtures import (
    GOAL_RADIUS_M,
    SPEED_MPS,
    TS_S,
    U_MAX_RAD_S,
    CircleObstacle,
    SimWorld,
    Workspace,
    nominal_run,
    plan_case,
    running_cost,
    synthetic_world,
)

from sim.execution.arena import (
    ROBOT_PREFIX,
    arena_spec,
    arena_xml,
    nominal_robot_params,
    robot_params,
)
from sim.execution.control import (
    kanayama_control,
    kanayama_control_scalar,
    twist_from_wheel_speeds,
    wheel_speeds_from_twist,
)
from sim.execution.execute import Perturbation, SimResult, execute, reference_rollout
from sim.execution.sensing import Sensing

# Closed-loop acceptance bounds (brief): position error max / RMS (m), relative cost error.
MAX_ERR_M = 0.05
RMS_ERR_M = 0.02
COST_REL_TOL = 0.02
# Open loop is NOT expected to track; generous bound on the max position error (m):
# 1 m for the 30 s straight line (measured 0.28 m: the tyres' 0.2 mm contact sink shortens
# the rolling radius), 10 m for the 5-turn circle + 20 m exit (measured 5.5 m: 0.25 rad of
# heading lost over the turns) and for the 45 s random plan (measured 2.1 m).
OPEN_LOOP_MAX_ERR_M = {"straight": 1.0, "circle": 10.0, "random": 10.0}


# ----------------------------------------------------------------------------- model


def test_robot_parameters_read_from_model() -> None:
    p = nominal_robot_params()
    assert p.wheel_radius_m == pytest.approx(0.065)
    assert p.track_width_m == pytest.approx(0.26)
    assert p.mass_kg == pytest.approx(4.6)
    assert p.footprint_radius_m == pytest.approx(0.195)
    # 2 m/s at |u| <= pi/2 needs wheel speeds within the actuator range.
    wl, wr = wheel_speeds_from_twist(SPEED_MPS, math.pi / 2, p.wheel_radius_m, p.track_width_m)
    assert max(abs(wl), abs(wr)) < p.wheel_speed_limit_rad_s
    print(f"\nrobot: {p}")


def test_arena_contents_and_options(world: SimWorld) -> None:
    model = arena_spec(world).compile()
    assert model.opt.timestep == pytest.approx(0.002)
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    names = {model.geom(i).name for i in range(model.ngeom)}
    walls = ("wall_east", "wall_west", "wall_north", "wall_south")
    for n in ("floor", *walls, "obstacle_0", "obstacle_1", "obstacle_2"):
        assert n in names
    assert model.geom("obstacle_0").type[0] == mujoco.mjtGeom.mjGEOM_CYLINDER
    assert model.geom("obstacle_2").type[0] == mujoco.mjtGeom.mjGEOM_BOX
    # visual / collision separation
    for i in range(model.ngeom):
        g = model.geom(i)
        if g.name.startswith(ROBOT_PREFIX) and g.name.endswith("_visual"):
            assert g.contype[0] == 0 and g.conaffinity[0] == 0 and g.group[0] == 1
        elif g.name.startswith(ROBOT_PREFIX):
            assert g.group[0] == 3
    assert robot_params(model, ROBOT_PREFIX) == nominal_robot_params()
    # the XML round-trips
    reloaded = mujoco.MjModel.from_xml_string(arena_xml(world))
    assert reloaded.ngeom == model.ngeom


def test_zone_radius_refusal() -> None:
    small = synthetic_world(zone_radius=0.15)
    with pytest.raises(ValueError, match="footprint radius") as err:
        arena_spec(small)
    assert "\n" not in str(err.value)
    arena_spec(synthetic_world(zone_radius=nominal_robot_params().footprint_radius_m))  # fits exactly


def test_wheels_stay_on_the_ground(world: SimWorld) -> None:
    """Sphere collision wheels: both wheels touch the floor in >= 99% of physics steps
    while driving at 2 m/s and alternating between full left and full right turns."""
    model = arena_spec(world).compile()
    data = mujoco.MjData(model)
    p = nominal_robot_params()
    data.qpos[:7] = [0.0, 0.0, p.wheel_radius_m, 1.0, 0.0, 0.0, 0.0]
    data.qvel[0] = SPEED_MPS
    wheels = {model.geom(f"{ROBOT_PREFIX}wheel_{side}_collision").id for side in ("left", "right")}
    floor = model.geom("floor").id
    both = []
    for k in range(2000):  # 4 s
        u = U_MAX_RAD_S if (k // 250) % 2 == 0 else -U_MAX_RAD_S
        data.ctrl[:] = wheel_speeds_from_twist(SPEED_MPS, u, p.wheel_radius_m, p.track_width_m)
        mujoco.mj_step(model, data)
        touching = {int(g) for pair in data.contact.geom[: data.ncon] if floor in pair for g in pair} & wheels
        both.append(len(touching) == 2)
    frac = float(np.mean(both))
    print(f"\nboth wheels in contact in {frac:.4f} of steps")
    assert frac >= 0.99


# ------------------------------------------------------------------------- kinematics


def test_wheel_kinematics_round_trip() -> None:
    v = np.array([0.0, 2.0, -1.0, 2.0])
    w = np.array([1.0, -1.5, 0.3, 0.0])
    wl, wr = wheel_speeds_from_twist(v, w, 0.065, 0.26)
    v2, w2 = twist_from_wheel_speeds(wl, wr, 0.065, 0.26)
    np.testing.assert_allclose(v2, v)
    np.testing.assert_allclose(w2, w)


def test_kanayama_scalar_matches_vectorised() -> None:
    rng = np.random.default_rng(3)
    args = rng.normal(size=(8, 50))
    v, w = kanayama_control(*args)
    for j in range(50):
        vs, ws = kanayama_control_scalar(*args[:, j].tolist())
        assert vs == pytest.approx(v[j]) and ws == pytest.approx(w[j])


def test_saturated_commands_scale_the_correction_and_keep_the_feed_forward() -> None:
    """Beyond the wheel speed limit the command is feed-forward + k (Kanayama - feed-forward), k in [0, 1]
    the largest that brings both wheels within the limit (one at it); within the limit it is the law."""
    from types import SimpleNamespace

    from sim.execution.arena import nominal_robot_params
    from sim.execution.control import DEFAULT_GAINS
    from sim.execution.execute import _wheel_command

    nominal = nominal_robot_params()
    lim, r, b = nominal.wheel_speed_limit_rad_s, nominal.wheel_radius_m, nominal.track_width_m
    rng = np.random.default_rng(11)
    scaled = 0
    for _ in range(500):
        v_r, w_r = 2.0, rng.uniform(-1.56, 1.56)
        ff = wheel_speeds_from_twist(v_r, w_r, r, b)
        ref = SimpleNamespace(pose_rows=[[0.0, 0.0, 0.0]], v=[v_r], omega=[w_r], ff=[ff])
        x, y, th = rng.normal(0.0, 0.3), rng.normal(0.0, 0.3), rng.normal(0.0, 0.5)
        raw = wheel_speeds_from_twist(*kanayama_control_scalar(0.0, 0.0, 0.0, v_r, w_r, x, y, th), r, b)
        c = _wheel_command(True, ref, 0, x, y, th, DEFAULT_GAINS, nominal)
        if max(abs(raw[0]), abs(raw[1])) <= lim:
            assert c == raw
            continue
        scaled += 1
        k = (c[0] - ff[0]) / (raw[0] - ff[0])
        assert 0.0 <= k <= 1.0
        assert c[1] - ff[1] == pytest.approx(k * (raw[1] - ff[1]), abs=1e-9)
        assert max(abs(c[0]), abs(c[1])) == pytest.approx(lim, abs=1e-9)
    assert scaled > 50  # the draws exercise the limit


def test_reference_rollout_is_exact_arc() -> None:
    """Rollout vs. a fine RK4 integration of the Dubins ODE."""
    rng = np.random.default_rng(0)
    u = np.clip(rng.normal(size=100), -U_MAX_RAD_S, U_MAX_RAD_S)
    u[10:20] = 0.0
    start = (1.0, -2.0, 0.4)
    dt = 1e-3
    state = np.array(start, dtype=float)
    for k in range(int(round(len(u) * TS_S / dt))):
        uk = u[min(int(k * dt / TS_S + 1e-9), len(u) - 1)]

        def f(s: np.ndarray, uk: float = uk) -> np.ndarray:
            return np.array([SPEED_MPS * math.cos(s[2]), SPEED_MPS * math.sin(s[2]), uk])

        k1 = f(state)
        k2 = f(state + 0.5 * dt * k1)
        k3 = f(state + 0.5 * dt * k2)
        k4 = f(state + dt * k3)
        state = state + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    x, y, th, _, _ = reference_rollout(start, u, TS_S, SPEED_MPS, np.array([len(u) * TS_S]))
    np.testing.assert_allclose([x[0], y[0], th[0]], state, atol=1e-6)


# ------------------------------------------------------------------- nominal tracking


@pytest.mark.parametrize("name", ["straight", "circle", "random"])
def test_closed_loop_tracking(name: str) -> None:
    _, _, _, j_plan = plan_case(name)
    r = nominal_run(name, "closed")
    rel = abs(r.cost - j_plan) / j_plan
    print(f"\n[{name}] {r.summary()}  J_plan={j_plan:.3f} rel={rel:.2e}")
    assert r.reached_goal and not r.collided
    assert r.max_position_error_m <= MAX_ERR_M
    assert r.rms_position_error_m <= RMS_ERR_M
    assert rel <= COST_REL_TOL
    assert r.min_clearance_m > 0.0
    # per-tick log is complete and consistent
    n = r.time_s.size
    for arr in (r.pose, r.ref_pose, r.wheel_cmd_rad_s, r.wheel_meas_rad_s):
        assert arr.shape == (n, arr.shape[1])
    assert r.heading_error_rad.shape == r.cross_track_error_m.shape == r.saturated.shape == (n,)
    assert np.all(np.abs(r.cross_track_error_m) <= r.position_error_m + 1e-12)


@pytest.mark.parametrize("name", ["straight", "circle", "random"])
def test_open_loop_error_reported(name: str) -> None:
    r = nominal_run(name, "open")
    print(f"\n[{name}] {r.summary()}")
    assert not r.collided
    assert np.isfinite(r.max_position_error_m)
    assert r.max_position_error_m <= OPEN_LOOP_MAX_ERR_M[name]


def test_starts_moving_with_plan() -> None:
    """The run starts at the plan's v and u_0: no start-up lag in the first second."""
    r = nominal_run("circle", "closed")
    first_s = r.time_s <= 1.0
    assert r.position_error_m[first_s].max() <= 0.02
    p = nominal_robot_params()
    v0, w0 = twist_from_wheel_speeds(*r.wheel_meas_rad_s[0], p.wheel_radius_m, p.track_width_m)
    assert v0 == pytest.approx(SPEED_MPS) and w0 == pytest.approx(U_MAX_RAD_S)


# ---------------------------------------------------------------------- perturbations


def _run_perturbed(p: Perturbation, name: str = "random") -> tuple[SimResult, float]:
    start, controls, goal, j_plan = plan_case(name)
    r = execute(
        synthetic_world(),
        running_cost,
        start,
        controls,
        TS_S,
        SPEED_MPS,
        goal=goal,
        goal_radius=GOAL_RADIUS_M,
        perturbation=p,
        sensing=Sensing(mode="ideal"),  # the controller's response to the perturbation, not the estimator's
    )
    rel = abs(r.cost - j_plan) / j_plan
    print(f"\n{p}\n  {r.summary()} rel_cost={rel:.2e}")
    assert r.reached_goal and not r.collided
    return r, rel


def test_perturbation_initial_offset() -> None:
    """0.2 m lateral, -0.1 m longitudinal, 0.1 rad offset: converges within 3 s to
    <= 0.02 m and never exceeds the initial offset by more than 0.05 m."""
    p = Perturbation(offset_x_m=-0.1, offset_y_m=0.2, offset_theta_rad=0.1)
    r, rel = _run_perturbed(p)
    initial = math.hypot(0.1, 0.2)
    assert r.max_position_error_m <= initial + 0.05
    assert r.position_error_m[r.time_s >= 3.0].max() <= 0.02
    assert rel <= COST_REL_TOL


@pytest.mark.parametrize("mismatch", [0.05, -0.05])
def test_perturbation_wheel_radius(mismatch: float) -> None:
    """+-5 % true wheel radius vs. the controller's nominal one: max <= 0.05 m,
    RMS <= 0.03 m (a steady along-track offset ~ 1.5 cm remains, proportional gain)."""
    r, rel = _run_perturbed(Perturbation(wheel_radius_mismatch=mismatch))
    assert r.max_position_error_m <= 0.05
    assert r.rms_position_error_m <= 0.03
    assert rel <= COST_REL_TOL


def test_perturbation_floor_friction() -> None:
    """Floor friction x0.5 (mu = 0.5; the plan uses 64 % of it laterally at u_max):
    max <= 0.05 m, RMS <= 0.02 m."""
    r, rel = _run_perturbed(Perturbation(floor_friction_scale=0.5))
    assert r.max_position_error_m <= 0.05
    assert r.rms_position_error_m <= 0.02
    assert rel <= COST_REL_TOL


def test_perturbation_actuator_noise() -> None:
    """2 rad/s std Gaussian noise on each wheel command per 10 ms tick (seeded):
    max <= 0.05 m, RMS <= 0.02 m; the same seed reproduces the same run."""
    r, rel = _run_perturbed(Perturbation(actuator_noise_rad_s=2.0, rng=np.random.default_rng(1)))
    assert r.max_position_error_m <= 0.05
    assert r.rms_position_error_m <= 0.02
    assert rel <= COST_REL_TOL
    r2, _ = _run_perturbed(Perturbation(actuator_noise_rad_s=2.0, rng=np.random.default_rng(1)))
    np.testing.assert_array_equal(r.pose, r2.pose)


def test_perturbation_payload() -> None:
    """5 kg payload on top of the 4.6 kg robot: max <= 0.05 m, RMS <= 0.02 m."""
    r, rel = _run_perturbed(Perturbation(payload_kg=5.0))
    assert r.max_position_error_m <= 0.05
    assert r.rms_position_error_m <= 0.02
    assert rel <= COST_REL_TOL


# ------------------------------------------------------------------------- collisions


@pytest.mark.parametrize("mode", ["closed", "open"])
def test_collision_with_obstacle_detected(mode: str) -> None:
    """Straight plan from (0, 6) along +x into obstacle_0 (circle r = 2 m at (20, 6)):
    contact at x = 20 - 2 - 0.195 = 17.8 m, t ~ 8.9 s."""
    w = synthetic_world()
    start = (0.0, 6.0, 0.0)
    controls = np.zeros(150)
    r = execute(
        w, running_cost, start, controls, TS_S, SPEED_MPS, goal=(28.0, 6.0), goal_radius=GOAL_RADIUS_M, mode=mode
    )
    print(f"\n{r.summary()}")
    assert r.collided and not r.reached_goal
    assert r.collision is not None
    assert r.collision.geom_name == "obstacle_0"
    assert r.collision.robot_geom_name.startswith(ROBOT_PREFIX)
    x_contact = 20.0 - 2.0 - nominal_robot_params().footprint_radius_m
    assert r.collision.position_m[0] == pytest.approx(x_contact, abs=0.1)
    assert r.collision.time_s == pytest.approx(x_contact / SPEED_MPS, abs=0.1)
    assert r.min_clearance_m < 0.01
    assert r.sim_time_s == pytest.approx(r.collision.time_s)


def test_collision_with_wall_detected() -> None:
    w = SimWorld(workspace=Workspace(0.0, 10.0, 0.0, 10.0), obstacles=[CircleObstacle(2.0, 8.0, 0.5)])
    r = execute(
        w, running_cost, (5.0, 5.0, 0.0), np.zeros(50), TS_S, SPEED_MPS, goal=(5.0, 0.5), goal_radius=GOAL_RADIUS_M
    )
    assert r.collided and r.collision is not None and r.collision.geom_name == "wall_east"
    x_contact = 10.0 - nominal_robot_params().footprint_radius_m
    assert r.collision.position_m[0] == pytest.approx(x_contact, abs=0.1)
