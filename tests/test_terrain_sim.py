"""Terrain in the arena: the [terrain] table, the MuJoCo heightfield, the motors' energy and the stall rule."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import mujoco
import numpy as np
import pytest
from scenario_helpers import scenario_dict

from planner.model.scenario import _dump_toml, load_scenario, parse_scenario
from planner.model.terrain import Terrain, TerrainSpec, load_terrain
from planner.model.world import Workspace, World
from sim.app.cli import main
from sim.execution.arena import ROBOT_PREFIX, arena_spec, arena_xml, nominal_robot_params
from sim.execution.execute import STALL_PROGRESS_FRACTION, STALL_TIME_S, Perturbation, execute
from sim.execution.sensing import Sensing
from sim.execution.simulate import sim_summary, simulate

EXTENT = (-5.0, 5.0, -2.0, 2.0)
WORLD = World(Workspace(*EXTENT), (), zone_radius=0.5)
IDEAL = Sensing(mode="ideal")


def _ramp(sx: float, sy: float, z0: float = 0.3) -> Terrain:
    """A plane z = z0 + sx x + sy y sampled on a 41 x 17 node raster over EXTENT (grid[iy, ix], iy = 0 at ymin)."""
    x = np.linspace(EXTENT[0], EXTENT[1], 41)
    y = np.linspace(EXTENT[2], EXTENT[3], 17)
    return Terrain(z0 + sx * x[None, :] + sy * y[:, None], EXTENT)


def _drive_x(terrain, speed: float, **kw):
    """Straight along +x from (-3, 0) to the goal disk at (3, 0) (radius 0.2 m)."""
    n = int(round(6.0 / speed / 0.1))
    return execute(
        WORLD,
        lambda p: np.ones(len(p)),
        (-3.0, 0.0, 0.0),
        np.zeros(n),
        0.1,
        speed,
        goal=(3.0, 0.0),
        goal_radius=0.2,
        terrain=terrain,
        sensing=IDEAL,
        **kw,
    )


def test_heightfield_surface_is_the_raster():
    """Rays from above hit the heightfield at the raster's elevation: x and y tilts differ, so a transposed or
    flipped grid would miss."""
    ramp = _ramp(0.1, 0.3, z0=0.5)
    model = arena_spec(WORLD, terrain=ramp).compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    geom = np.zeros(1, np.int32)
    for x, y in [(-4.5, -1.5), (4.0, 1.7), (0.33, -0.21), (-1.0, 1.0)]:
        dist = mujoco.mj_ray(model, data, np.array([x, y, 10.0]), np.array([0.0, 0.0, -1.0]), None, 1, -1, geom)
        assert model.geom(int(geom[0])).name == "floor"
        assert 10.0 - dist == pytest.approx(0.5 + 0.1 * x + 0.3 * y, abs=1e-5)


@pytest.mark.parametrize("sx, sy", [(0.15, 0.0), (0.05, 0.2)])
def test_parked_chassis_height_matches_the_ramp(sx, sy):
    """The robot set down at a few x positions settles with its axle a wheel radius above the ramp along the
    normal: z = h(x, y) + r sqrt(1 + |grad h|^2), within 1 mm (the contact sinks ~0.2 mm)."""
    ramp = _ramp(sx, sy)
    model = arena_spec(WORLD, terrain=ramp).compile()
    r = nominal_robot_params().wheel_radius_m
    qa = int(model.joint(ROBOT_PREFIX + "root").qposadr[0])
    for x0 in (-3.0, 0.0, 2.5):
        data = mujoco.MjData(model)
        data.qpos[qa : qa + 3] = [x0, 0.4, ramp.height(x0, 0.4) + r + 0.05]
        mujoco.mj_step(model, data, 500)  # 1 s: fall, settle; the wheel servos hold the wheels still
        x, y, z = data.qpos[qa : qa + 3]
        assert abs(x - x0) < 0.05
        assert z == pytest.approx(ramp.height(x, y) + r * math.sqrt(1 + sx * sx + sy * sy), abs=1e-3)


def test_walls_stand_on_the_terrain():
    ramp = _ramp(0.2, 0.0, z0=1.0)
    model = arena_spec(WORLD, terrain=ramp).compile()
    g = model.geom("wall_east")
    bottom, top = g.pos[2] - g.size[2], g.pos[2] + g.size[2]
    assert bottom <= ramp.grid.min() + 1e-9 and top >= ramp.grid.max() + 0.5 - 1e-9


def test_energy_climbing_a_ramp_is_m_g_h_plus_losses():
    """Straight up a 0.2 ramp at 0.5 m/s: m g h <= E <= 1.25 m g h (measured 1.09: rolling losses of the soft
    contact, ~2 W at 2 m/s on the flat). Flat ground costs the losses only."""
    m = nominal_robot_params().mass_kg
    run = _drive_x(_ramp(0.2, 0.0), 0.5)
    assert run.reached_goal and not run.stalled and run.max_position_error_m < 0.05
    mgh = m * 9.81 * 0.2 * (run.pose[-1, 0] - run.pose[0, 0])
    assert mgh <= run.energy_j <= 1.25 * mgh, (run.energy_j, mgh)
    flat = _drive_x(_ramp(0.0, 0.0), 0.5)
    assert 0.0 < flat.energy_j < 0.25 * mgh


def test_too_steep_a_ramp_stalls():
    """A 45 degree ramp (over the torque and traction limits): the run stops as a stall, not reached."""
    run = _drive_x(_ramp(1.0, 0.0), 1.0)
    assert run.stalled and not run.reached_goal and not run.collided
    assert run.stall_time_s is not None and run.sim_time_s == pytest.approx(run.stall_time_s + STALL_TIME_S, abs=0.02)
    assert run.sim_time_s < 6.0
    assert "STALL" in run.summary()


def test_falling_behind_on_a_climb_stalls():
    """A 0.7 ramp at 2 m/s: the motors near their torque limit cannot keep the plan's speed; the run stops once
    the chassis advanced less than STALL_PROGRESS_FRACTION of the reference in a window (measured: at 3.62 s,
    2.75 m behind); 0.6 and 0.65 at 2 m/s still reach the goal (measured)."""
    run = _drive_x(_ramp(0.7, 0.0), 2.0)
    assert run.stalled and not run.reached_goal and not run.collided
    assert run.sim_time_s == pytest.approx(run.stall_time_s + STALL_TIME_S, abs=0.02)
    window = round(STALL_TIME_S * run.control_rate_hz)
    assert run.pose[-1, 0] - run.pose[-1 - window, 0] < STALL_PROGRESS_FRACTION * 2.0 * STALL_TIME_S
    for grade in (0.6, 0.65):
        ok = _drive_x(_ramp(grade, 0.0), 2.0)
        assert ok.reached_goal and not ok.stalled


# examples/short.toml's plan (geodesic-refined, seed 0; rounded): a 1.56 rad/s first turn, 5.4 s at 2 m/s
SHORT_U = [1.56, 1.35, -0.73, -0.32, -0.31, -0.34, -0.32, -0.3, -0.28, -0.27, -0.24, -0.22, -0.19, -0.18, -0.15]
SHORT_U += [-0.14, -0.11, -0.1, -0.07, -0.06, -0.04, -0.03, -0.01, 0.0, 0.01, 0.01, 0.02, 0.03, 0.03, 0.03, 0.04]
SHORT_U += [0.05, 0.03, -0.05, 0.33, 0.8, 0.81, 0.71, 0.02, 0.03, 0.03, 0.01, 0.0, -0.01, -0.04, -0.05, -0.08]
SHORT_U += [-0.1, -0.14, -0.17, -0.22, -0.25, -0.31, -0.19]


@pytest.mark.parametrize("seed", range(6))
def test_noisy_offset_flat_run_is_not_a_stall(seed):
    """Flat ground (the plane, and a flat heightfield), short.toml's plan at 2 m/s, strong actuator noise (1.5
    rad/s, beyond validate's 0-1) and an initial offset at validate's corners (0.5 m, 0.2 rad): such runs fall
    behind their reference while they recover (a rule on progress alone would call them stalls), but none is a
    stall, even with the progress test disabled: the weaker wheel's torque never stays high."""
    world = World(Workspace(-10.0, 28.0, -10.0, 22.0), (), zone_radius=0.5)
    rng = np.random.default_rng(seed)
    kw = dict(goal=(13.0, 7.0), goal_radius=1.0, settle_s=4.0, sensing=Sensing(seed=seed))
    for terrain in (None, Terrain(np.zeros((5, 5)), (-10.0, 28.0, -10.0, 22.0))):
        pert = Perturbation(
            offset_y_m=0.5 * rng.choice((-1.0, 1.0)),
            offset_theta_rad=0.2 * rng.choice((-1.0, 1.0)),
            actuator_noise_rad_s=1.5,
            rng=rng,
        )
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr("sim.execution.execute.STALL_PROGRESS_FRACTION", 1.0)  # any window behind the plan is slow
            run = execute(
                world,
                lambda p: np.ones(len(p)),
                (2.0, 3.0, 0.35),
                SHORT_U,
                0.1,
                2.0,
                terrain=terrain,
                perturbation=pert,
                **kw,
            )
        assert not run.stalled and run.stall_time_s is None and not run.collided


def test_flat_terrain_drives_like_the_plane():
    """A flat heightfield at z = 0 and the plane floor give the same run to 2 mm; terrain None is the plane."""
    u = 0.4 * np.sin(np.arange(30) * 0.2)
    kw = dict(goal=(4.5, 1.5), goal_radius=0.2, sensing=IDEAL)
    start = (-3.0, 0.0, 0.0)
    plane = execute(WORLD, lambda p: np.ones(len(p)), start, u, 0.1, 1.0, **kw)
    flat = execute(WORLD, lambda p: np.ones(len(p)), start, u, 0.1, 1.0, terrain=_ramp(0.0, 0.0, 0.0), **kw)
    assert len(flat.pose) == len(plane.pose)
    assert np.abs(flat.pose[:, :2] - plane.pose[:, :2]).max() < 2e-3
    assert "hfield" not in arena_xml(WORLD) and "hfield" in arena_xml(WORLD, terrain=_ramp(0.1, 0.0))


def test_flat_scenario_run_is_unchanged_by_the_terrain_code():
    """A scenario without [terrain] runs on the plane: the same poses as an explicit terrain=None run."""
    sc = parse_scenario(scenario_dict(obstacles=None), "flat")
    assert sc.terrain is None and "terrain" not in sc.raw
    u = np.zeros(40)
    a = simulate(sc, u, sensing=IDEAL)
    b = execute(
        sc.world,
        sc.objective.running_cost,
        sc.start,
        u,
        sc.car.ts,
        sc.car.speed,
        goal=sc.goal,
        goal_radius=sc.goal_radius,
        sensing=IDEAL,
        terrain=None,
    )
    assert np.array_equal(a.pose, b.pose) and a.energy_j == b.energy_j > 0
    s = sim_summary(sc, "none", 0, None, a)
    assert s["stalled"] is False and s["energy_j"] == a.energy_j and s["stall_time_s"] is None


def test_builtin_terrain_scenarios_carry_the_elevation():
    sc = load_scenario("terrain-slope")
    assert sc.terrain is not None and Path(sc.terrain.file).name == "elevation.npy"
    assert sc.terrain.scale == pytest.approx(1 / 150) and sc.terrain.extent == sc.workspace.extent
    raw = np.load(sc.terrain.file)
    assert raw.dtype == np.float32 and raw.shape == (146, 182) and 236 <= raw.min() < raw.max() <= 1076
    t = load_terrain(sc.terrain)
    assert t.grid.max() == pytest.approx(raw.max() / 150, rel=1e-6)
    again = parse_scenario(tomllib.loads(sc.to_toml()), "round-trip")  # what `scenario show` prints
    assert again.terrain == sc.terrain
    for name in ("terrain-survey", "terrain-sparse", "terrain-sparse-risk"):
        assert load_scenario(name).terrain == sc.terrain


# --------------------------------------------------------------------------------------------- bad inputs
@pytest.fixture(scope="module")
def bad(tmp_path_factory) -> dict[str, str]:
    d = tmp_path_factory.mktemp("terrain")
    np.save(d / "good.npy", np.zeros((5, 5)))
    np.save(d / "line.npy", np.zeros(7))
    np.save(d / "thin.npy", np.zeros((1, 5)))
    nan = np.zeros((5, 5))
    nan[2, 3] = np.nan
    np.save(d / "nan.npy", nan)
    np.save(d / "big.npy", np.zeros((300, 300), dtype=np.float32))
    np.savez(d / "two.npz", elevation=np.zeros((4, 4)), other=np.ones((4, 4)))
    (d / "text.npy").write_text("1 2\n3 4\n")
    cases = {
        "missing": {"file": str(d / "nope.npy")},
        "nofile": {"scale": 1.0},
        "line": {"file": str(d / "line.npy")},
        "thin": {"file": str(d / "thin.npy")},
        "nan": {"file": str(d / "nan.npy")},
        "text": {"file": str(d / "text.npy")},
        "array_unknown": {"file": str(d / "two.npz"), "array": "height"},
        "array_unnamed": {"file": str(d / "two.npz")},
        "array_npy": {"file": str(d / "good.npy"), "array": "elevation"},
        "scale_zero": {"file": str(d / "good.npy"), "scale": 0.0},
        "scale_neg": {"file": str(d / "good.npy"), "scale": -2.0},
        "scale_inf": {"file": str(d / "good.npy"), "scale": math.inf},
        "scale_text": {"file": str(d / "good.npy"), "scale": "1/150"},
        "extent_short": {"file": str(d / "good.npy"), "extent": [-10.0, 10.0]},
        "extent_cover": {"file": str(d / "good.npy"), "extent": [-10.0, 5.0, -10.0, 10.0]},
        "extent_order": {"file": str(d / "good.npy"), "extent": [10.0, -10.0, -10.0, 10.0]},
        "typo": {"file": str(d / "good.npy"), "scal": 1.0},
        "big": {"file": str(d / "big.npy")},
    }
    out = {}
    for key, table in cases.items():
        data = scenario_dict(terrain=table)
        if key == "big":
            data["limits"] = {"grid_nodes": 5e4}  # the cost map's 40 401 nodes pass, the raster's 90 000 do not
        full = {"name": key, "description": "", **{k: v for k, v in data.items() if k != "name"}}
        (d / f"{key}.toml").write_text(_dump_toml(full))
        out[key] = str(d / f"{key}.toml")
    good = scenario_dict(terrain={"file": "good.npy", "scale": 0.5})  # relative to the TOML file
    (d / "good.toml").write_text(_dump_toml({"name": "good", "description": "", **good}))
    out["good"] = str(d / "good.toml")
    return out


BAD = [
    ("missing", ["terrain.file", "no such file"]),
    ("nofile", ["terrain.file", "missing"]),
    ("line", ["terrain.file", "2-D"]),
    ("thin", ["terrain.file", "2 x 2"]),
    ("nan", ["terrain.file", "NaN or infinite", "grid[2, 3]"]),
    ("text", ["terrain.file", "not a readable"]),
    ("array_unknown", ["terrain.array", "'height'", "elevation, other"]),
    ("array_unnamed", ["terrain.array", "2 arrays"]),
    ("array_npy", ["terrain.array", ".npz"]),
    ("scale_zero", ["terrain.scale", "> 0"]),
    ("scale_neg", ["terrain.scale", "> 0"]),
    ("scale_inf", ["terrain.scale", "finite"]),
    ("scale_text", ["terrain.scale", "a number"]),
    ("extent_short", ["terrain.extent", "4 finite numbers"]),
    ("extent_cover", ["terrain.extent", "does not cover the workspace"]),
    ("extent_order", ["terrain.extent", "xmin < xmax"]),
    ("typo", ["terrain.scal", "unknown key"]),
    ("big", ["terrain.file", "limits.grid_nodes"]),
]


@pytest.mark.parametrize("case, texts", BAD, ids=[b[0] for b in BAD])
def test_bad_terrain_is_one_line_exit_2(case, texts, bad, capsys):
    capsys.readouterr()
    assert main(["scenario", "validate", bad[case]]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("costaware: error: "), err
    assert "Traceback" not in err and bad[case] in err, err
    for text in texts:
        assert text in err, (text, err)


def test_good_terrain_validates_and_resolves_relative_paths(bad, capsys):
    assert main(["scenario", "validate", bad["good"]]) == 0
    sc = load_scenario(bad["good"])
    assert sc.terrain == TerrainSpec(
        file=str((Path(bad["good"]).parent / "good.npy").resolve()), extent=sc.workspace.extent, scale=0.5
    )
