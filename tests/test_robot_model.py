"""A user's own robot: the [robot] table names an MJCF model, which must provide the interface of
docs/simulation.md "Your own robot" (checked in one line, exit 2, naming the file and the problem); the
scenario's speed and turn rate must fit its wheel speed limit; and a second robot (models/heavy.xml) tracks
plans as the default one does and is the one its recording draws."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scenario_helpers import scenario_dict
from sim_fixtures import GOAL_RADIUS_M, SPEED_MPS, TS_S, plan_case, running_cost, synthetic_world

from planner.model.robot import RobotModelSpec, builtin_robots, robot_model_path
from planner.model.scenario import ScenarioError, _dump_toml, load_scenario
from sim.app.cli import main
from sim.execution.execute import execute
from sim.execution.robot import load_robot, wheel_speed_needed
from sim.execution.sensing import Sensing

DEFAULT_XML = robot_model_path(None).read_text()
HEAVY = RobotModelSpec(file=str(robot_model_path("heavy")))

LEFT_ACTUATOR = (
    '<velocity name="wheel_left" joint="wheel_left" kv="1.5" ctrlrange="-45 45"\n              forcerange="-1.2 1.2"/>'
)
assert LEFT_ACTUATOR in DEFAULT_XML

# Each bad model: (label, a change to diffdrive.xml's text as (old, new), [robot] keys, texts the error holds).
BAD_MODELS = [
    ("not MJCF", ("<mujoco model", "<mujoco><mujoco model"), {}, ["not a MuJoCo MJCF model"]),
    ("not compilable", ('size="0.065 0.015"', 'size="-1 0.015"'), {}, ["MuJoCo cannot compile it"]),
    ("no wheel joint", None, {"left_wheel": "wheel_l"}, ["robot.left_wheel", "no joint 'wheel_l'", "wheel_left"]),
    (
        "slide wheel",
        ('<joint name="wheel_left" class="wheel"/>', '<joint name="wheel_left" type="slide" axis="0 1 0"/>'),
        {},
        ["robot.left_wheel", "'wheel_left' is a slide joint, not a hinge"],
    ),
    (
        "wheel axis",
        ('<joint name="wheel_right" class="wheel"/>', '<joint name="wheel_right" class="wheel" axis="1 0 0"/>'),
        {},
        ["robot.right_wheel", "expected 0 1 0"],
    ),
    (
        "motor actuator",
        (LEFT_ACTUATOR, '<motor name="wheel_left" joint="wheel_left" ctrlrange="-45 45"/>'),
        {},
        ["robot.left_wheel", "is a motor (torque) actuator, not a velocity servo"],
    ),
    (
        "position actuator",
        (LEFT_ACTUATOR, '<position name="wheel_left" joint="wheel_left" kp="10" ctrlrange="-45 45"/>'),
        {},
        ["robot.left_wheel", "is a position servo"],
    ),
    (
        "actuator on the wrong joint",
        (LEFT_ACTUATOR, LEFT_ACTUATOR.replace('joint="wheel_left"', 'joint="wheel_right"')),
        {},
        ["robot.left_wheel", "no actuator on joint 'wheel_left'"],
    ),
    (
        "no ctrlrange",
        (LEFT_ACTUATOR, LEFT_ACTUATOR.replace(' ctrlrange="-45 45"', "")),
        {},
        ["ctrlrange none", "wheel speed limit"],
    ),
    (
        "radius numeric",
        ('<numeric name="wheel_radius" data="0.065"/>', '<numeric name="wheel_radius" data="0.07"/>'),
        {},
        ["custom numeric wheel_radius = 0.07 m disagrees with the geometry's 0.065 m"],
    ),
    (
        "track numeric",
        ('<numeric name="track_width" data="0.26"/>', '<numeric name="track_width" data="0.3"/>'),
        {},
        ["custom numeric track_width = 0.3 m disagrees"],
    ),
    ("no free joint", ('<freejoint name="root"/>', ""), {}, ["robot.chassis", "not a free body"]),
    ("no chassis", None, {"chassis": "base"}, ["robot.chassis", "no body 'base'"]),
    (
        "a floor in the file",
        ("<worldbody>", '<worldbody>\n<geom name="floor" type="plane" size="5 5 0.1"/>'),
        {},
        ["geom 'floor'", "the robot alone"],
    ),
    (
        "wheels swapped",
        None,
        {"left_wheel": "wheel_right", "right_wheel": "wheel_left"},
        ["robot.left_wheel", "must be at +y"],
    ),
    ("unknown caster", None, {"casters": ["nope"]}, ["robot.casters", "no collision geom 'nope'"]),
    ("footprint too small", None, {"footprint_radius": 0.1}, ["robot.footprint_radius", "smaller than the reach"]),
    ("footprint beyond the border margin", None, {"footprint_radius": 0.3}, ["robot.model", "border margin"]),
]


def _scenario_file(folder: Path, name: str, robot: dict) -> Path:
    data = scenario_dict(robot=robot)
    path = folder / f"{name}.toml"
    path.write_text(_dump_toml({"description": "", **data}))
    return path


@pytest.mark.parametrize(("label", "change", "keys", "texts"), BAD_MODELS, ids=[c[0] for c in BAD_MODELS])
def test_bad_robot_model_is_one_line_exit_2(label, change, keys, texts, tmp_path, capsys):
    xml = tmp_path / "myrobot.xml"
    text = DEFAULT_XML
    if change is not None:
        assert change[0] in text
        text = text.replace(change[0], change[1], 1)
    xml.write_text(text)
    toml = _scenario_file(tmp_path, "mine", {"model": "myrobot.xml", **keys})
    out = tmp_path / "arena.xml"
    capsys.readouterr()
    assert main(["sim", "model", str(toml), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert str(toml) in err and (str(xml) in err or "footprint_radius" in err), err
    for text in texts:
        assert text in err, (text, err)
    assert not out.exists()


@pytest.mark.parametrize(
    ("model", "texts"),
    [("nope.xml", ["robot.model", "nope.xml", "no such file"]), ("tank", ["no built-in robot 'tank'", "heavy"])],
)
def test_missing_model_is_refused_at_load(model, texts, tmp_path):
    toml = _scenario_file(tmp_path, "mine", {"model": model})
    with pytest.raises(ScenarioError) as err:
        load_scenario(toml)
    assert "\n" not in str(err.value) and str(toml) in str(err.value)
    for text in texts:
        assert text in str(err.value)


def test_plan_faster_than_the_wheels_is_refused(tmp_path, capsys):
    """The scenario's speed at its largest turn rate needs (v + omega L / 2) / r of the outer wheel: 3 m/s at
    1.56 rad/s is 49.2 rad/s on models/diffdrive.xml, beyond its 45 rad/s; the same on models/heavy.xml is
    (3 + 0.25) / 0.08 = 40.6 rad/s, beyond its 36 rad/s. Refused before any planning, by every command."""
    p = load_robot().params
    assert wheel_speed_needed(p, 2.0, math.pi / 2 - 0.01) == pytest.approx((2.0 + 1.5608 * 0.13) / 0.065, rel=1e-4)
    for model, need, limit in ((None, "49.2", "45"), ("heavy", "40.6", "36")):
        robot = {"speed": 3.0} | ({"model": model} if model else {})
        toml = _scenario_file(tmp_path, f"fast-{model}", robot)
        capsys.readouterr()
        assert main(["plan", str(toml), "--runs", "1"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"{toml}: robot.speed:" in err and need in err and limit in err, err
    assert (
        main(
            [
                "sim",
                "model",
                str(_scenario_file(tmp_path, "ok", {"model": "heavy", "speed": 2.5})),
                "--out",
                str(tmp_path / "a.xml"),
            ]
        )
        == 0
    )  # (2.5 + 0.25) / 0.08 = 34.4 rad/s fits


def test_own_part_names(tmp_path):
    """A model whose chassis and wheels have other names drives once the [robot] table names them; the
    actuators are found by the joint they drive, whatever their names."""
    text = DEFAULT_XML
    for old, new in (
        ('body name="chassis"', 'body name="base"'),
        ('joint name="wheel_left"', 'joint name="l"'),
        ('joint name="wheel_right"', 'joint name="r"'),
        ('joint="wheel_left"', 'joint="l"'),
        ('joint="wheel_right"', 'joint="r"'),
        ('velocity name="wheel_left"', 'velocity name="motor_l"'),
        ('velocity name="wheel_right"', 'velocity name="motor_r"'),
    ):
        text = text.replace(old, new)
    (tmp_path / "named.xml").write_text(text)
    sc = load_scenario(
        _scenario_file(
            tmp_path, "named", {"model": "named.xml", "chassis": "base", "left_wheel": "l", "right_wheel": "r"}
        )
    )
    robot = load_robot(sc.robot)
    assert robot.actuators == ("motor_l", "motor_r") and robot.casters == ("caster_front", "caster_back")
    assert robot.params == load_robot().params
    assert load_scenario(sc.source).to_toml() == sc.to_toml()  # the model path is written out whole
    start, controls, _, _ = plan_case("circle")
    runs = [
        execute(
            synthetic_world(),
            running_cost,
            start,
            controls[:50],
            TS_S,
            SPEED_MPS,
            goal=(100.0, 0.0),
            goal_radius=GOAL_RADIUS_M,
            sensing=Sensing(mode="ideal"),
            robot=r,
        )
        for r in (robot, None)
    ]
    np.testing.assert_array_equal(runs[0].pose, runs[1].pose)  # the same robot under other names drives alike
    assert not runs[0].collided and runs[0].max_position_error_m < 0.02


def test_heavy_robot_model():
    """models/heavy.xml: larger wheels, wider track, three times the mass, as its comment derives."""
    assert {"diffdrive", "heavy"} <= set(builtin_robots())
    p = load_robot(HEAVY).params
    assert (p.wheel_radius_m, p.track_width_m, p.footprint_radius_m) == (0.08, 0.32, 0.24)
    assert p.mass_kg == pytest.approx(13.6) and p.wheel_speed_limit_rad_s == 36.0 and p.torque_limit_nm == 4.5
    assert wheel_speed_needed(p, 2.0, math.pi / 2 - 0.01) < 0.8 * p.wheel_speed_limit_rad_s


# Closed-loop bounds of tests/test_sim_tracking.py. Measured on the synthetic plans, ideal sensing (max / RMS m):
# circle 0.0065 / 0.0054 (diffdrive.xml 0.0067 / 0.0055), random 0.0076 / 0.0040 (0.0072 / 0.0041).
MAX_ERR_M, RMS_ERR_M, COST_REL_TOL = 0.05, 0.02, 0.02


@pytest.mark.parametrize("name", ["circle", "random"])
def test_heavy_robot_tracks_like_the_default(name):
    start, controls, goal, j_plan = plan_case(name)
    runs = {
        label: execute(
            synthetic_world(),
            running_cost,
            start,
            controls,
            TS_S,
            SPEED_MPS,
            goal=goal,
            goal_radius=GOAL_RADIUS_M,
            sensing=Sensing(mode="ideal"),
            robot=robot,
        )
        for label, robot in (("default", None), ("heavy", HEAVY))
    }
    heavy, default = runs["heavy"], runs["default"]
    print(f"\n[{name}] heavy {heavy.summary()}\n[{name}] default {default.summary()}")
    assert heavy.reached_goal and not heavy.collided
    assert heavy.max_position_error_m <= MAX_ERR_M and heavy.rms_position_error_m <= RMS_ERR_M
    assert abs(heavy.cost - j_plan) / j_plan <= COST_REL_TOL
    # comparable to the default robot: within twice its error plus 5 mm (measured within 0.0004 m)
    assert heavy.max_position_error_m <= 2 * default.max_position_error_m + 0.005
    assert heavy.rms_position_error_m <= 2 * default.rms_position_error_m + 0.005
    assert heavy.min_clearance_m > 0.0


def test_recording_draws_the_robot_the_run_drove(tmp_path):
    """A run of cart.toml (models/heavy.xml) records the heavy robot: its parameters in /info/robot and its
    visual geoms (the 0.38 x 0.24 x 0.10 m chassis box, 0.08 m wheels) under /world/robot/geometry."""
    from sim.recording import logs
    from sim.recording.record import write_recording

    sc = load_scenario(Path(__file__).parents[1] / "examples" / "cart.toml")
    assert sc.robot == HEAVY
    u = np.zeros(30)
    run = execute(
        sc.world,
        lambda p: np.ones(len(p)),
        sc.start,
        u,
        sc.car.ts,
        sc.car.speed,
        goal=sc.goal,
        goal_radius=sc.goal_radius,
        robot=sc.robot,
    )
    out = write_recording(tmp_path / "cart.rrd", sc, sim=run)
    store = logs.open_store(out)
    info = logs.read_json(store, "/info/robot")
    assert info["model"] == "heavy" and info["file"] == HEAVY.file and info["wheel_radius_m"] == 0.08
    _, boxes = logs.read_component(store, "/world/robot/geometry/boxes", "Boxes3D:half_sizes", "sim_time")
    halves = np.asarray(boxes[0], dtype=float)
    assert any(np.allclose(h, [0.19, 0.12, 0.05]) for h in halves)
    _, radii = logs.read_component(store, "/world/robot/geometry/wheels", "Cylinders3D:radii", "sim_time")
    np.testing.assert_allclose(np.asarray(radii[0], dtype=float), [0.08, 0.08])
