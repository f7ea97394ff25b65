"""Every bad input a user can give, one table: each gets exit code 2, one line on stderr naming the flag or
file and the field, no traceback, and leaves nothing written."""

from __future__ import annotations

import json
import os
import sqlite3
import stat
from pathlib import Path

import numpy as np
import pytest
from scenario_helpers import scenario_dict

from planner.model.scenario import _dump_toml, load_scenario
from sim.app.bench.sweep import SCHEMA
from sim.app.cli import main


def _toml(data: dict) -> str:
    full = {"name": data.get("name", "test"), "description": data.get("description", "")}
    full.update({k: v for k, v in data.items() if k not in ("name", "description")})
    return _dump_toml(full)


def _scenario(folder: Path, name: str, **overrides) -> str:
    path = folder / f"{name}.toml"
    path.write_text(_toml(scenario_dict(**overrides)))
    return str(path)


def _with(table: str, **values) -> dict:
    """A scenario_dict override of one table, merged into the helper's defaults."""
    base = scenario_dict().get(table, {})
    return {table: {**base, **values}}


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, str]:
    """The bad inputs: scenario and data files, plan files, special files, results files, output targets."""
    d = tmp_path_factory.mktemp("bad")
    f: dict[str, str] = {"dir": str(d / "adir"), "missing": str(d / "no" / "such" / "folder")}
    (d / "adir").mkdir()
    os.mkfifo(d / "fifo.json")
    (d / "broken.json").symlink_to(d / "nonexistent")
    f |= {"fifo": str(d / "fifo.json"), "broken": str(d / "broken.json")}
    (d / "text.npy").write_text("0.1 0.2\n0.3 0.4\n")
    (d / "same.csv").write_text("x,y,value\n" + "1,1,5\n" * 5)
    (d / "plain.txt").write_text("not a folder\n")
    f["file"] = str(d / "plain.txt")
    # numeric data files: beyond the input range, complex, for measurements, rasters and terrain
    rng = np.random.default_rng(0)
    xy = rng.uniform(-9.0, 9.0, (30, 2))
    rows = np.column_stack([xy, rng.uniform(1, 2, 30) * 1e155])  # values the hyperparameter fit cannot square
    (d / "huge.csv").write_text("x,y,value\n" + "".join(f"{x},{y},{v}\n" for x, y, v in rows))
    np.save(d / "complex.npy", np.column_stack([xy, rng.uniform(0, 1, 30)]).astype(complex))
    np.savez(d / "complex.npz", x=xy[:, 0].astype(complex), y=xy[:, 1], value=rng.uniform(0, 1, 30))
    np.save(d / "complex_raster.npy", rng.uniform(0, 1, (20, 20)) + 0.5j)
    np.save(d / "huge_raster.npy", rng.uniform(1, 2, (20, 20)) * 1e200)
    (d / "latin1.csv").write_bytes("x,y,value # co\xfbt\n0,0,1\n1,0,2\n0,1,3\n".encode("latin-1"))
    big = {"xmin": 0.0, "xmax": 10000.0, "ymin": 0.0, "ymax": 10000.0}
    scen = {
        "seed": _with("costmap", seed=-1),
        "planner_name": {"planner": {"name": "nope"}},
        "deadline": {"planner": {"deadline_s": -1.0}},
        "runs": {"planner": {"runs": 0}},
        "pseed": {"planner": {"seed": -3}},
        "ts_long": {"robot": {"ts": 1e9}},
        "ts_short": {"robot": {"ts": 1e-5}},
        "limit_neg": {"limits": {"grid_nodes": -1.0}},
        "limit_typo": {"limits": {"grid_node": 1e9}},
        "huge": {
            "workspace": big,
            "start": {"x": 5.0, "y": 5.0, "theta": 0.0},
            "goal": {"x": 9995.0, "y": 9995.0, "radius": 1.0},
            "obstacles": None,
        },
        "fine": _with("costmap", resolution=1e-5),
        "spacing": _with("costmap", site_spacing=0.001),
        "sites": _with("costmap", sites="random", n_sites=200000),
        "fmm": {"limits": {"fmm_nodes": 1000.0}},
        "zone": {"zone": {"radius": 0.05}},
        "npy": {"costmap": {"source": "raster", "file": str(d / "text.npy")}},
        "csv": {"costmap": {"source": "measurements", "file": str(d / "same.csv")}},
        "cm_fifo": {"costmap": {"source": "measurements", "file": f["fifo"]}},
        "cm_dir": {"costmap": {"source": "measurements", "file": f["dir"]}},
        "cm_broken": {"costmap": {"source": "raster", "file": f["broken"]}},
        "start_goal": {"goal": {"x": -7.5, "y": -7.6, "radius": 1.0}},
        "goal_huge": {"goal": {"x": 8.0, "y": 8.0, "radius": 1e9}},
        "theta_huge": _with("start", theta=1e17),
        "theta_deg": _with("start", theta=45.0),
        "rect_angle": {
            "obstacles": [{"type": "rectangle", "x": 0.0, "y": 0.0, "width": 2.0, "height": 1.0, "angle": 1e17}]
        },
        "meas_huge": {"costmap": {"source": "measurements", "file": str(d / "huge.csv")}},
        "meas_complex": {"costmap": {"source": "measurements", "file": str(d / "complex.npy")}},
        "meas_complex_npz": {"costmap": {"source": "measurements", "file": str(d / "complex.npz")}},
        "raster_complex": {"costmap": {"source": "raster", "file": str(d / "complex_raster.npy")}},
        "raster_huge": {"costmap": {"source": "raster", "file": str(d / "huge_raster.npy")}},
        "terrain_complex": {"terrain": {"file": str(d / "complex_raster.npy")}},
        "terrain_huge": {"terrain": {"file": str(d / "huge_raster.npy")}},
        "alpha_huge": {"objective": {"alpha": 1e200}},
        "seed_huge": {"planner": {"seed": 10**30}},
        "csv_latin1": {"costmap": {"source": "measurements", "file": str(d / "latin1.csv")}},
        "plan_limit": {"limits": {"plan_bytes": 1000.0}},
    }
    for key, overrides in scen.items():
        f[f"sc_{key}"] = _scenario(d, key, **overrides)
    # a plan of smooth-1, and the same plan claimed by another scenario, or with hand-edited controls
    plan = d / "plan.json"
    assert main(["plan", "smooth-1", "--planner", "ce-rrt", "--runs", "1", "--seed", "0", "--out", str(plan)]) == 0
    doc = json.loads(plan.read_text())
    other = dict(doc, scenario="paper-1")
    (d / "other.json").write_text(json.dumps(other))
    edited = json.loads(plan.read_text())
    edited["u"][5] += 0.01
    (d / "edited.json").write_text(json.dumps(edited))
    f |= {"plan": str(plan), "other_plan": str(d / "other.json"), "edited_plan": str(d / "edited.json")}
    # plan files: too many controls, non-finite states, a huge number, a heading beyond a full turn, Latin-1
    variants = {
        "long": {"u": [0.0] * 300_000, "states": None},
        "nan_states": {"states": [s if i != 3 else [s[0], s[1], float("nan")] for i, s in enumerate(doc["states"])]},
        "big_J": {"J": 1e200},
        "theta_plan": {"start": [*doc["start"][:2], 1e17]},
    }
    for name, changes in variants.items():
        (d / f"{name}.json").write_text(json.dumps(dict(doc, **changes)))
        f[name] = str(d / f"{name}.json")
    latin1 = plan.read_text().replace('"scenario_digest"', '"note": "caf\xe9", "scenario_digest"', 1)
    (d / "plan_latin1.json").write_bytes(latin1.encode("latin-1"))
    f["plan_latin1"] = str(d / "plan_latin1.json")
    # scenario TOML files an editor could write: Latin-1 bytes, NUL bytes
    text = _toml(scenario_dict())
    (d / "latin1.toml").write_bytes(text.replace('description = "', 'description = "caf\xe9 ').encode("latin-1"))
    (d / "binary.toml").write_bytes(text.encode() + b"\x00\x00")
    f |= {"toml_latin1": str(d / "latin1.toml"), "toml_binary": str(d / "binary.toml")}
    # results files: not SQLite at all, and a copy of a WAL-mode file without its -wal (an older sweep)
    (d / "corrupt").mkdir()
    (d / "corrupt" / "results.sqlite").write_bytes(np.random.default_rng(0).bytes(20000))
    (d / "wal").mkdir()
    (d / "walless").mkdir()
    conn = sqlite3.connect(d / "wal" / "results.sqlite")
    conn.execute("PRAGMA journal_mode=WAL")
    conn.executescript(SCHEMA)  # committed to the -wal file; the main file stays a bare header
    conn.execute("INSERT INTO meta VALUES ('config', '{}')")
    conn.commit()
    (d / "walless" / "results.sqlite").write_bytes((d / "wal" / "results.sqlite").read_bytes())  # copied alone
    conn.close()
    f |= {"corrupt": str(d / "corrupt"), "walless": str(d / "walless")}
    # a folder nobody can write in (root ignores permissions: then those rows are skipped)
    ro = d / "readonly"
    ro.mkdir()
    ro.chmod(stat.S_IRUSR | stat.S_IXUSR)
    try:
        (ro / "probe").write_text("")
        (ro / "probe").unlink()
        f["readonly"] = ""
    except OSError:
        f["readonly"] = str(ro)
    f["root"] = str(d)
    return f


_SWEEP = [
    "bench",
    "paper",
    "--scenarios",
    "smooth-1",
    "--planners",
    "b-rrt",
    "--runs",
    "1",
    "--trials",
    "1",
    "--no-sim",
    "--no-reference",
    "--workers",
    "1",
]

# (id, argv with {placeholders} for the files fixture, texts the one line must contain)
BAD = [
    # scenario files: keys, planner defaults, seeds, sizes, data files
    ("costmap.seed", ["scenario", "validate", "{sc_seed}"], ["costmap.seed", ">= 0"]),
    ("planner.name", ["plan", "{sc_planner_name}"], ["planner.name", "unknown planner"]),
    ("planner.name validate", ["scenario", "validate", "{sc_planner_name}"], ["planner.name"]),
    ("planner.deadline_s", ["scenario", "validate", "{sc_deadline}"], ["planner.deadline_s", "> 0"]),
    ("planner.runs", ["plan", "{sc_runs}"], ["planner.runs"]),
    ("planner.seed", ["scenario", "validate", "{sc_pseed}"], ["planner.seed"]),
    ("robot.ts too long", ["scenario", "validate", "{sc_ts_long}"], ["robot.ts", "workspace diagonal"]),
    ("robot.ts too short", ["scenario", "validate", "{sc_ts_short}"], ["robot.ts", "limits.rollout_nodes"]),
    ("limits negative", ["scenario", "validate", "{sc_limit_neg}"], ["limits.grid_nodes", "> 0"]),
    ("limits typo", ["scenario", "validate", "{sc_limit_typo}"], ["limits.grid_node", "unknown key"]),
    ("10 km workspace", ["scenario", "validate", "{sc_huge}"], ["costmap.resolution", "limits.grid_nodes", "GB"]),
    ("10 km plan", ["plan", "{sc_huge}", "--runs", "1"], ["costmap.resolution", "limits.grid_nodes"]),
    ("resolution 1e-5", ["scenario", "show", "{sc_fine}"], ["costmap.resolution", "limits.grid_nodes"]),
    ("site_spacing", ["scenario", "validate", "{sc_spacing}"], ["costmap.site_spacing", "limits.gp_lattice_axis"]),
    ("n_sites", ["plan", "{sc_sites}", "--runs", "1"], ["costmap.n_sites", "limits.gp_sites"]),
    ("text .npy", ["scenario", "validate", "{sc_npy}"], ["costmap.file", "no NumPy header"]),
    ("identical rows", ["scenario", "validate", "{sc_csv}"], ["costmap.file", "one point"]),
    ("costmap.file FIFO", ["scenario", "validate", "{sc_cm_fifo}"], ["costmap.file", "FIFO"]),
    ("costmap.file directory", ["scenario", "validate", "{sc_cm_dir}"], ["costmap.file", "directory"]),
    ("costmap.file broken link", ["scenario", "validate", "{sc_cm_broken}"], ["costmap.file", "broken symbolic"]),
    ("scenario FIFO", ["scenario", "validate", "{fifo}"], ["fifo.json", "FIFO"]),
    ("scenario directory", ["plan", "{dir}"], ["adir", "directory"]),
    ("scenario broken link", ["sim", "{broken}"], ["broken.json", "broken symbolic link"]),
    ("reference sizes", ["reference", "{sc_fmm}"], ["limits.fmm_nodes"]),
    # a start inside the goal disk: every command refuses it the same way, at load
    (
        "start in goal",
        ["scenario", "validate", "{sc_start_goal}"],
        ["start", "inside the goal disk", "nothing to plan"],
    ),
    ("start in goal plan", ["plan", "{sc_start_goal}", "--planner", "b-rrt", "--runs", "1"], ["inside the goal disk"]),
    ("start in goal reference", ["reference", "{sc_start_goal}"], ["start", "inside the goal disk"]),
    (
        "start in goal bench",
        ["bench", "paper", "--scenarios", "{sc_start_goal}", *_SWEEP[4:], "--out", "{root}/goal"],
        ["start", "inside the goal disk"],
    ),
    ("goal over the workspace", ["sim", "{sc_goal_huge}", "--runs", "1", "--no-rrd"], ["start", "goal.radius 1e+09"]),
    # angles: radians within a full turn
    ("start.theta 1e17", ["scenario", "validate", "{sc_theta_huge}"], ["start.theta", "full turn"]),
    ("start.theta degrees", ["plan", "{sc_theta_deg}", "--runs", "1"], ["start.theta", "0.785398 rad"]),
    ("obstacle angle", ["scenario", "validate", "{sc_rect_angle}"], ["obstacles[0].angle", "full turn"]),
    # numbers: real, finite, within +-1e100, in the scenario and its data files
    (
        "measurements 1e155",
        ["scenario", "validate", "{sc_meas_huge}"],
        ["costmap.file", "huge.csv", "line 2, field value", "beyond the input range"],
    ),
    ("measurements complex .npy", ["scenario", "validate", "{sc_meas_complex}"], ["complex.npy", "complex numbers"]),
    ("measurements complex .npz", ["scenario", "validate", "{sc_meas_complex_npz}"], ["array x", "complex numbers"]),
    ("raster complex", ["scenario", "validate", "{sc_raster_complex}"], ["costmap.file", "complex numbers"]),
    ("raster 1e200", ["scenario", "validate", "{sc_raster_huge}"], ["grid[0, 0]", "beyond the input range"]),
    ("terrain complex", ["scenario", "validate", "{sc_terrain_complex}"], ["terrain.file", "complex numbers"]),
    ("terrain 1e200", ["scenario", "validate", "{sc_terrain_huge}"], ["terrain.file", "beyond the input range"]),
    ("number 1e200", ["scenario", "validate", "{sc_alpha_huge}"], ["objective.alpha", "beyond the input range"]),
    ("integer beyond 64 bits", ["scenario", "validate", "{sc_seed_huge}"], ["planner.seed", "64-bit"]),
    # text encodings that cannot be read
    ("TOML Latin-1", ["scenario", "validate", "{toml_latin1}"], ["latin1.toml", "not UTF-8", "0xE9", "line 2"]),
    ("TOML binary", ["plan", "{toml_binary}"], ["binary.toml", "NUL bytes"]),
    ("CSV Latin-1", ["scenario", "validate", "{sc_csv_latin1}"], ["costmap.file", "not UTF-8", "0xFB", "line 1"]),
    # plan flags
    ("plan --seed", ["plan", "smooth-1", "--seed", "-5", "--runs", "1"], ["--seed", ">= 0"]),
    ("--param abc", ["plan", "smooth-1", "--planner", "ce-rrt", "--param", "n_samples=abc"], ["--param n_samples"]),
    ("--param 0", ["plan", "smooth-1", "--planner", "ce-rrt", "--param", "n_samples=0"], ["--param n_samples", ">= 1"]),
    ("--param -5", ["plan", "smooth-1", "--planner", "cepp", "--param", "n_samples=-5"], ["--param n_samples"]),
    (
        "--param 2.5",
        ["plan", "smooth-1", "--planner", "b-rrt", "--param", "max_extensions=2.5"],
        ["--param max_extensions", "integer"],
    ),
    (
        "--param range",
        ["plan", "smooth-1", "--planner", "ce-rrt", "--param", "goal_bias=1.5"],
        ["--param goal_bias", "[0, 1]"],
    ),
    (
        "--param bool",
        ["plan", "smooth-1", "--planner", "ce-rrt", "--param", "connect_goal=1"],
        ["--param connect_goal", "true or false"],
    ),
    (
        "--param choice",
        ["plan", "smooth-1", "--planner", "ce-rrt", "--param", "elite_key=best"],
        ["--param elite_key", "mean_cost"],
    ),
    ("--param pair", ["plan", "smooth-1", "--planner", "ce-rrt", "--param", "d_init=[2,1]"], ["--param d_init"]),
    ("--param unknown", ["plan", "smooth-1", "--param", "bogus=1"], ["--param bogus", "unknown parameter"]),
    (
        "--param refine",
        ["plan", "smooth-1", "--planner", "ce-rrt-refined", "--param", "refine_scale_bounds=[1.2,2]"],
        ["--param refine_scale_bounds"],
    ),
    ("--planner empty", ["plan", "smooth-1", "--planner", "", "--runs", "1"], ["--planner", "empty"]),
    ("--planner unknown", ["plan", "smooth-1", "--planner", "nope"], ["--planner", "unknown planner"]),
    ("--deadline inf", ["plan", "smooth-1", "--deadline", "inf"], ["--deadline", "finite"]),
    ("--deadline nan", ["plan", "smooth-1", "--deadline", "nan"], ["--deadline"]),
    ("--deadline 0", ["plan", "smooth-1", "--deadline", "0"], ["--deadline"]),
    ("--runs 0", ["plan", "smooth-1", "--runs", "0"], ["--runs", ">= 1"]),
    ("--out directory", ["plan", "smooth-1", "--runs", "1", "--out", "{dir}"], ["--out", "is a directory"]),
    (
        "--out missing folder",
        ["plan", "smooth-1", "--runs", "1", "--out", "{missing}/p.json"],
        ["--out", "does not exist"],
    ),
    ("--out read-only", ["plan", "smooth-1", "--runs", "1", "--out", "{readonly}/p.json"], ["--out", "cannot write"]),
    ("--rrd directory", ["plan", "smooth-1", "--runs", "1", "--rrd", "{dir}"], ["--rrd", "is a directory"]),
    (
        "lattice keys",
        ["plan", "smooth-1", "--planner", "lattice-astar", "--param", "cell_size=0.01"],
        ["cell_size", "limits.lattice_keys"],
    ),
    (
        "CE batch",
        ["plan", "smooth-1", "--planner", "ce-rrt", "--param", "n_samples=10000000"],
        ["n_samples", "limits.batch_nodes"],
    ),
    (
        "lattice batch",
        ["plan", "smooth-1", "--planner", "lattice-astar", "--param", "durations=[100000]"],
        ["durations", "limits.batch_nodes"],
    ),
    # sim
    ("sim --seed", ["sim", "smooth-1", "--seed", "-5", "--runs", "1"], ["--seed"]),
    (
        "sim plan of another scenario",
        ["sim", "smooth-1", "--plan", "{other_plan}", "--no-rrd"],
        ["other.json", "scenario", "'paper-1'"],
    ),
    ("sim edited controls", ["sim", "smooth-1", "--plan", "{edited_plan}", "--no-rrd"], ["edited.json", "u", "edited"]),
    ("sim plan FIFO", ["sim", "smooth-1", "--plan", "{fifo}", "--no-rrd"], ["fifo.json", "FIFO"]),
    ("sim plan directory", ["sim", "smooth-1", "--plan", "{dir}", "--no-rrd"], ["adir", "directory"]),
    ("sim plan broken link", ["sim", "smooth-1", "--plan", "{broken}", "--no-rrd"], ["broken.json", "broken"]),
    (
        "plan file bytes",
        ["sim", "{sc_plan_limit}", "--plan", "{plan}", "--no-rrd"],
        ["plan.json", "file", "above the limit limits.plan_bytes", "[limits]"],
    ),
    (
        "plan of 300,000 controls",
        ["sim", "smooth-1", "--plan", "{long}", "--no-rrd"],
        ["long.json", "u: 300,000 controls", "above the limit limits.rollout_nodes"],
    ),
    ("plan NaN state", ["sim", "smooth-1", "--plan", "{nan_states}", "--no-rrd"], ["states[3][2]", "NaN"]),
    ("plan J 1e200", ["sim", "smooth-1", "--plan", "{big_J}", "--no-rrd"], ["big_J.json", "J", "beyond the input"]),
    ("plan theta 1e17", ["sim", "smooth-1", "--plan", "{theta_plan}", "--no-rrd"], ["start[2]", "full turn"]),
    ("plan Latin-1", ["sim", "smooth-1", "--plan", "{plan_latin1}", "--no-rrd"], ["plan_latin1.json", "not UTF-8"]),
    (
        "wheel_radius_mismatch",
        ["sim", "smooth-1", "--plan", "{plan}", "--no-rrd", "--perturb", "wheel_radius_mismatch=-1"],
        ["--perturb wheel_radius_mismatch", "> -1"],
    ),
    (
        "payload NaN",
        ["sim", "smooth-1", "--plan", "{plan}", "--no-rrd", "--perturb", "payload_kg=NaN"],
        ["--perturb payload_kg", "finite"],
    ),
    (
        "payload negative",
        ["sim", "smooth-1", "--plan", "{plan}", "--no-rrd", "--perturb", "payload_kg=-100"],
        ["--perturb payload_kg", ">= 0"],
    ),
    (
        "friction negative",
        ["sim", "smooth-1", "--plan", "{plan}", "--no-rrd", "--perturb", "floor_friction_scale=-1"],
        ["--perturb floor_friction_scale"],
    ),
    (
        "offset outside",
        ["sim", "smooth-1", "--plan", "{plan}", "--no-rrd", "--perturb", "offset_x_m=1e6"],
        ["--perturb offset_x_m", "outside the workspace"],
    ),
    (
        "wheel too large",
        ["sim", "smooth-1", "--plan", "{plan}", "--no-rrd", "--perturb", "wheel_radius_mismatch=1e6"],
        ["--perturb wheel_radius_mismatch", "zone_radius"],
    ),
    (
        "payload 1e300",
        ["sim", "smooth-1", "--plan", "{plan}", "--no-rrd", "--perturb", "payload_kg=1e300"],
        ["--perturb payload_kg", "<= 460 kg", "robot's 4.6 kg"],
    ),
    (
        "friction 10",
        ["sim", "smooth-1", "--plan", "{plan}", "--no-rrd", "--perturb", "floor_friction_scale=10"],
        ["--perturb floor_friction_scale", "<= 3"],
    ),
    (
        "noise beyond the motors",
        ["sim", "smooth-1", "--plan", "{plan}", "--no-rrd", "--perturb", "actuator_noise_rad_s=100"],
        ["--perturb actuator_noise_rad_s", "wheel speed limit"],
    ),
    (
        "heading offset",
        ["sim", "smooth-1", "--plan", "{plan}", "--no-rrd", "--perturb", "offset_theta_rad=7"],
        ["--perturb offset_theta_rad", "[-pi, pi]"],
    ),
    (
        "validate payload range",
        ["validate", "smooth-1", "--plan", "{plan}", "--vary", "payload_kg=0:1000", "--out", "{root}/v"],
        ["--vary payload_kg", "0:1000 (HI)", "460 kg"],
    ),
    (
        "validate offset outside",
        ["validate", "smooth-1", "--plan", "{plan}", "--vary", "offset_x_m=0:1e6", "--out", "{root}/v"],
        ["--vary offset_x_m", "outside the workspace"],
    ),
    (
        "zone narrower than the robot",
        ["sim", "{sc_zone}", "--runs", "1", "--planner", "b-rrt", "--no-rrd"],
        ["zone.radius", "footprint"],
    ),
    ("sim --rrd directory", ["sim", "smooth-1", "--plan", "{plan}", "--rrd", "{dir}"], ["--rrd", "is a directory"]),
    (
        "sim --logs-dir file",
        ["sim", "smooth-1", "--plan", "{plan}", "--logs-dir", "{file}"],
        ["--logs-dir", "not a folder"],
    ),
    (
        "sim --logs-dir read-only",
        ["sim", "smooth-1", "--plan", "{plan}", "--logs-dir", "{readonly}/logs"],
        ["--logs-dir", "cannot create"],
    ),
    ("sim model --out directory", ["sim", "model", "smooth-1", "--out", "{dir}"], ["--out", "is a directory"]),
    ("export --out directory", ["scenario", "export", "smooth-1", "--out", "{dir}"], ["--out", "is a directory"]),
    # logs
    ("logs list file", ["logs", "list", "{file}"], ["plain.txt", "not a folder"]),
    ("logs list missing", ["logs", "list", "{missing}"], ["no such folder"]),
    ("logs show directory", ["logs", "show", "{dir}"], ["adir", "directory"]),
    ("logs show FIFO", ["logs", "show", "{fifo}"], ["fifo.json", "FIFO"]),
    # bench
    ("--deadlines inf", ["bench", "paper", "--deadlines", "inf", "--out", "{root}/inf"], ["--deadlines", "finite"]),
    ("--deadlines nan", ["bench", "paper", "--deadlines", "2,nan", "--out", "{root}/nan"], ["--deadlines"]),
    ("--deadlines empty item", ["bench", "paper", "--deadlines", "2,,4", "--out", "{root}/e"], ["--deadlines"]),
    ("--deadlines negative", ["bench", "paper", "--deadlines", "-1", "--out", "{root}/n"], ["--deadlines"]),
    ("bench --seed", [*_SWEEP, "--seed", "-5", "--out", "{root}/s"], ["--seed", ">= 0"]),
    ("bench --trials", ["bench", "paper", "--trials", "0"], ["--trials", ">= 1"]),
    ("bench --workers", ["bench", "paper", "--workers", "0"], ["--workers", ">= 1"]),
    ("bench --planners", [*_SWEEP[:4], "--planners", "nope", "--out", "{root}/p"], ["unknown planner 'nope'"]),
    ("bench --out file", [*_SWEEP, "--out", "{file}"], ["--out", "not a folder"]),
    ("bench --out read-only", [*_SWEEP, "--out", "{readonly}"], ["--out", "cannot write"]),
    ("bench --out read-only new", [*_SWEEP, "--out", "{readonly}/new"], ["--out", "cannot create"]),
    ("resume corrupt", [*_SWEEP, "--out", "{corrupt}", "--resume"], ["results.sqlite", "not a results file"]),
    ("resume WAL-less copy", [*_SWEEP, "--out", "{walless}", "--resume"], ["results.sqlite", "holds no sweep"]),
    ("report corrupt", ["bench", "report", "{corrupt}"], ["results.sqlite", "not a results file"]),
    ("report WAL-less copy", ["bench", "report", "{walless}"], ["results.sqlite", "holds no sweep"]),
    ("report missing", ["bench", "report", "{missing}"], ["no such folder"]),
    # the command line itself
    ("unknown command", ["frobnicate"], ["invalid choice"]),
    ("missing argument", ["plan"], ["plan: ", "required"]),
    ("bad int", ["sim", "smooth-1", "--runs", "x"], ["sim: ", "--runs"]),
]


def _listing(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


@pytest.mark.parametrize("label, argv, texts", BAD, ids=[b[0] for b in BAD])
def test_bad_input_is_one_line_exit_2(label, argv, texts, files, capsys):
    if any("{readonly}" in a for a in argv) and not files["readonly"]:
        pytest.skip("running as root: permissions do not stop writes here")
    args = [a.format(**files) for a in argv]
    root = Path(files["root"])
    before = _listing(root)
    capsys.readouterr()
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("costaware: error: "), err
    assert "Traceback" not in err and "Warning" not in err and "costaware: error: costaware" not in err, err
    for text in texts:
        assert text in err, (text, err)
    assert _listing(root) == before  # nothing written, no temporary file left


def test_cache_setting_is_one_line(monkeypatch, capsys):
    monkeypatch.setenv("COSTAWARE_CACHE_MAX_MB", "lots")
    assert main(["cache", "list"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "COSTAWARE_CACHE_MAX_MB" in err and "'lots'" in err


def test_help_lists_no_suppressed_entry(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    assert "SUPPRESS" not in out and "sim-model" not in out and "cache" in out
    with pytest.raises(SystemExit):
        main(["sim", "--help"])
    assert "sim model" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["sim", "model", "--help"])
    assert "costaware sim model" in capsys.readouterr().out


def test_scenario_limits_can_be_raised(tmp_path):
    """A refused size passes once the scenario's [limits] table allows it (the message says which key)."""
    from planner.model.scenario import ScenarioError, parse_scenario

    data = scenario_dict(costmap={"source": "gp-prior", "seed": 3, "length_scale2": 5.0, "site_spacing": 0.005})
    with pytest.raises(ScenarioError, match="limits.gp_lattice_axis"):
        parse_scenario(data, "s.toml")
    data["limits"] = {"gp_lattice_axis": 5000}
    sc = parse_scenario(data, "s.toml")
    assert sc.limits == {"gp_lattice_axis": 5000.0}
    assert "[limits]" in sc.to_toml() and "gp_lattice_axis = 5000.0" in sc.to_toml()
    assert "[limits]" not in load_scenario("smooth-1").to_toml()  # defaults are not written out


ENCODINGS = {
    "UTF-8 BOM": lambda t: b"\xef\xbb\xbf" + t.encode(),
    "CRLF": lambda t: t.replace("\n", "\r\n").encode(),
    "CR": lambda t: t.replace("\n", "\r").encode(),
    "UTF-16 BOM": lambda t: t.encode("utf-16"),
    "UTF-16 BE BOM": lambda t: b"\xfe\xff" + t.encode("utf-16-be"),
}


@pytest.mark.parametrize("encoding", list(ENCODINGS))
def test_text_inputs_read_in_any_common_encoding(encoding, files, tmp_path):
    """What editors write (a BOM, CRLF or CR line ends, UTF-16 with its BOM) reads as the plain UTF-8 file."""
    from planner.maps.readers import read_measurements
    from planner.planfile import load_plan

    write = ENCODINGS[encoding]
    base = load_scenario("smooth-1")
    (tmp_path / "s.toml").write_bytes(write(base.to_toml()))
    assert load_scenario(tmp_path / "s.toml").raw == base.raw
    csv_text = "# survey\nx,y,value\n0,0,1\n1,0,2\n\n0,1,3\n"
    (tmp_path / "m.csv").write_bytes(write(csv_text))
    np.testing.assert_array_equal(read_measurements(str(tmp_path / "m.csv")), [[0, 0, 1], [1, 0, 2], [0, 1, 3]])
    (tmp_path / "p.json").write_bytes(write(json.dumps(json.loads(Path(files["plan"]).read_text()), indent=1)))
    plan, ref = load_plan(tmp_path / "p.json"), load_plan(files["plan"])
    np.testing.assert_array_equal(plan.u, ref.u)
    assert plan.scenario_digest == ref.scenario_digest


def test_perturbations_have_physical_bounds():
    """Each field of a Perturbation is refused beyond its physical bound, by name; the bounds themselves pass."""
    from sim.execution.execute import MAX_FRICTION_SCALE, Perturbation

    Perturbation(payload_kg=460.0, floor_friction_scale=MAX_FRICTION_SCALE, actuator_noise_rad_s=45.0)
    Perturbation(offset_theta_rad=-np.pi)
    for field, value in (
        ("payload_kg", 461.0),
        ("payload_kg", 1e300),
        ("floor_friction_scale", 3.01),
        ("actuator_noise_rad_s", 45.5),
        ("offset_theta_rad", 3.2),
        ("offset_theta_rad", -1e17),
    ):
        with pytest.raises(ValueError, match=field):
            Perturbation(**{field: value})


def _blow_up_after(monkeypatch, ticks: int) -> None:
    """Make the simulated physics blow up after ``ticks`` control ticks: velocities beyond MuJoCo's bound (1e10),
    which its next step reports as an unstable simulation (and resets)."""
    import sim.execution.execute as execute

    real = execute._step_with

    def step(robot, c_l, c_r):
        saturated = real(robot, c_l, c_r)
        robot.steps_taken = getattr(robot, "steps_taken", 0) + 1  # counted per run (one robot a run)
        if robot.steps_taken == ticks:
            robot.data.qvel[:] = 1e12
        return saturated

    monkeypatch.setattr(execute, "_step_with", step)


def test_a_diverged_run_is_a_failed_run(monkeypatch, files, tmp_path, capfd):
    """The run stops at the tick MuJoCo reports the instability, fails with the reason, keeps only finite numbers
    from before it, and MuJoCo prints nothing (no terminal lines, no MUJOCO_LOG.TXT)."""
    from planner.planfile import load_plan
    from sim.execution.sensing import Sensing
    from sim.execution.simulate import simulate

    monkeypatch.chdir(tmp_path)
    _blow_up_after(monkeypatch, 5)
    sc = load_scenario("smooth-1")
    run = simulate(sc, load_plan(files["plan"]).u, sensing=Sensing(mode="ideal"))
    assert run.diverged and not run.reached_goal and "qvel" in run.diverge_reason
    assert len(run.pose) == 6 and run.diverge_time_s == pytest.approx(0.06)  # tick 5 (the sixth step) reset it
    assert np.isfinite(run.pose).all() and np.isfinite(run.cost) and 0 <= run.energy_j < 100
    assert any("unstable" in w for w in run.mujoco_warnings)
    assert main(["sim", "smooth-1", "--plan", files["plan"], "--no-rrd", "--sensing", "ideal"]) == 1
    out, err = capfd.readouterr()
    assert "diverged   t = 0.06 s: MuJoCo found NaN, Inf or huge values in qvel" in out and "the run failed" in out
    assert "WARNING" not in out + err and not (tmp_path / "MUJOCO_LOG.TXT").exists()
    assert main(["sim", "smooth-1", "--plan", files["plan"], "--no-rrd", "--sensing", "ideal", "--json"]) == 1
    summary = json.loads(capfd.readouterr().out)
    assert summary["diverged"] and summary["diverge_time_s"] == pytest.approx(0.06) and not summary["reached_goal"]


def test_a_diverged_validation_trial_fails(monkeypatch, files):
    from planner.planfile import load_plan
    from sim.validation.montecarlo import make_tasks, run_trial

    _blow_up_after(monkeypatch, 3)
    sc, plan = load_scenario("smooth-1"), load_plan(files["plan"])
    row = run_trial(make_tasks(sc, plan.u, plan.cost, (), 0, [0], sensing="ideal")[0], sc)
    assert row["diverged"] and not row["success"] and not row["reached_goal"]


# ------------------------------------------------------------------------ commands, flags and the Python API
LONG = "l" * 300  # a file name over NAME_MAX (255 bytes)


@pytest.fixture(scope="module")
def more(files) -> dict[str, str]:
    """The files fixture plus paths with names too long, a tiny scenario with a long name, and its plan."""
    root = Path(files["root"])
    f = dict(files, long=str(root / LONG), long_dir=str(root / LONG / "logs"))
    f["sc_cm_long"] = _scenario(root, "cm_long", costmap={"source": "raster", "file": str(root / f"{LONG}.npy")})
    (root / "long_name.toml").write_text(_toml(scenario_dict(name="n" * 240)))
    f["sc_long_name"] = str(root / "long_name.toml")
    return f


# (id, argv, texts the one line must contain): contradictory flags, flags that need another, paths that
# cannot be used, checked before any work
COMMANDS = [
    (
        "sim --rrd --no-rrd",
        ["sim", "smooth-1", "--plan", "{plan}", "--rrd", "{root}/x.rrd", "--no-rrd"],
        ["--no-rrd", "--rrd"],
    ),
    (
        "sim --no-rrd --logs-dir",
        ["sim", "smooth-1", "--plan", "{plan}", "--no-rrd", "--logs-dir", "{root}/lg"],
        ["--no-rrd", "--logs-dir"],
    ),
    (
        "sim --rrd --logs-dir",
        ["sim", "smooth-1", "--plan", "{plan}", "--rrd", "{root}/x.rrd", "--logs-dir", "{root}/lg"],
        ["--rrd", "--logs-dir"],
    ),
    ("sim --plan --seed", ["sim", "smooth-1", "--plan", "{plan}", "--seed", "3", "--no-rrd"], ["--plan", "--seed"]),
    (
        "sim --plan --planner",
        ["sim", "smooth-1", "--plan", "{plan}", "--planner", "b-rrt", "--no-rrd"],
        ["--plan", "--planner"],
    ),
    (
        "sim --set without --all",
        ["sim", "smooth-1", "--plan", "{plan}", "--set", "smooth", "--no-rrd"],
        ["--set needs --all"],
    ),
    (
        "sim --sense with ideal sensing",
        ["sim", "smooth-1", "--plan", "{plan}", "--no-rrd", "--sensing", "ideal", "--sense", "latency_s=0.1"],
        ["--sense latency_s", "--sensing ideal"],
    ),
    ("reference --verbose without --json", ["reference", "smooth-1", "--verbose"], ["--verbose needs --json"]),
    (
        "validate --confirm without --falsify",
        ["validate", "smooth-1", "--plan", "{plan}", "--trials", "1", "--confirm", "3", "--out", "{root}/v"],
        ["--confirm needs --falsify"],
    ),
    (
        "validate --level without --margin",
        ["validate", "smooth-1", "--plan", "{plan}", "--trials", "1", "--level", "0.1", "--out", "{root}/v"],
        ["--level needs --margin"],
    ),
    ("bench paper --set --scenarios", [*_SWEEP, "--set", "smooth", "--out", "{root}/b"], ["--set", "--scenarios"]),
    (
        "bench anytime --set --scenarios",
        [
            "bench",
            "anytime",
            "--set",
            "smooth",
            "--scenarios",
            "smooth-1",
            "--planners",
            "b-rrt",
            "--budgets",
            "0.1",
            "--seeds",
            "1",
            "--out",
            "{root}/a",
        ],
        ["--set", "--scenarios"],
    ),
    (
        "bench anytime --workers --scheduler",
        ["bench", "anytime", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1", "--out", "{root}/a"],
        ["--workers", "--scheduler"],
    ),
    (
        "bench anytime --report-only --seeds",
        ["bench", "anytime", "--report-only", "--seeds", "3", "--out", "{root}"],
        ["--report-only", "--seeds"],
    ),
    # outputs: names over NAME_MAX, refused before any planning
    ("plan --out too long", ["plan", "smooth-1", "--runs", "1", "--out", "{long}.json"], ["--out", "305 bytes", "255"]),
    ("plan --rrd too long", ["plan", "smooth-1", "--runs", "1", "--rrd", "{long}.rrd"], ["--rrd", "bytes long"]),
    (
        "sim --logs-dir too long",
        ["sim", "smooth-1", "--plan", "{plan}", "--logs-dir", "{long_dir}"],
        ["--logs-dir", "bytes long"],
    ),
    ("export --out too long", ["scenario", "export", "smooth-1", "--out", "{long}.npz"], ["--out", "bytes long"]),
    ("sim model --out too long", ["sim", "model", "smooth-1", "--out", "{long}.xml"], ["--out", "bytes long"]),
    (
        "validate --out too long",
        ["validate", "smooth-1", "--plan", "{plan}", "--out", "{long}"],
        ["--out", "bytes long"],
    ),
    ("bench --out too long", [*_SWEEP, "--out", "{long}"], ["--out", "bytes long"]),
    ("logs plot --out too long", ["logs", "plot", "{plan}", "--out", "{long}.png"], ["--out", "bytes long"]),
    # inputs: what each command says of a FIFO (never opened), a folder, a broken link, a name too long
    ("logs plot FIFO", ["logs", "plot", "{fifo}", "--out", "{root}/p.png"], ["fifo.json", "FIFO"]),
    ("logs plot directory", ["logs", "plot", "{dir}", "--out", "{root}/p.png"], ["adir", "directory"]),
    (
        "logs plot broken link",
        ["logs", "plot", "{broken}", "--out", "{root}/p.png"],
        ["broken.json", "broken symbolic"],
    ),
    ("logs show broken link", ["logs", "show", "{broken}"], ["broken.json", "broken symbolic"]),
    ("logs show too long", ["logs", "show", "{long}.rrd"], ["bytes long"]),
    ("logs list FIFO", ["logs", "list", "{fifo}"], ["fifo.json", "not a folder"]),
    ("bench report FIFO", ["bench", "report", "{fifo}"], ["fifo.json", "not a folder"]),
    ("scenario too long", ["plan", "{long}.toml"], ["scenario", "bytes long"]),
    ("sim --plan too long", ["sim", "smooth-1", "--plan", "{long}.json", "--no-rrd"], ["file", "bytes long"]),
    ("costmap.file too long", ["scenario", "validate", "{sc_cm_long}"], ["costmap.file", "bytes long"]),
]


@pytest.mark.parametrize("label, argv, texts", COMMANDS, ids=[c[0] for c in COMMANDS])
def test_command_refuses_in_one_line(label, argv, texts, more, capsys):
    test_bad_input_is_one_line_exit_2(label, argv, texts, more, capsys)


def test_generated_recording_name_fits_the_file_system(more, tmp_path, capsys):
    """A scenario name of 240 characters gives a recording name of at most 128 bytes, the same each time."""
    from sim.recording.record import RECORDING_NAME_BYTES, default_recording_path

    logs_dir = tmp_path / "logs"
    argv = ["sim", more["sc_long_name"], "--runs", "1", "--planner", "b-rrt", "--seed", "0", "--json"]
    assert main([*argv, "--logs-dir", str(logs_dir)]) == 0
    (rec,) = logs_dir.glob("*.rrd")
    assert len(rec.name.encode()) <= RECORDING_NAME_BYTES and rec.name.startswith("n" * 40)
    assert json.loads(capsys.readouterr().out)["recording"] == str(rec)
    head = rec.name.split("__seed0__")[0]
    assert str(default_recording_path("n" * 240, "b-rrt", 0).name).startswith(head + "__seed0__")


_OMPL_PROBE = """
import contextlib, io, json, sys
{setup}
from planner.planners import planner_names
from sim.app.bench.anytime import DEFAULT_PLANNERS
from sim.app.cli import main
from sim.app.cli.args import planner_list
out = {{}}
for key, argv in {argvs!r}.items():
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main(argv)
    out[key] = [code, err.getvalue()]
err = io.StringIO()
with contextlib.redirect_stderr(err):
    chosen = planner_list(None, "--planners", DEFAULT_PLANNERS)
out["default"] = [chosen, err.getvalue()]
out["names"] = planner_names()
print(json.dumps(out))
"""


@pytest.mark.parametrize("how", ["missing", "broken"])
def test_ompl_peers_are_known_names_and_say_what_is_missing(how, more, tmp_path):
    """Without ompl (or with one whose import fails) every command that takes a planner name says so in one
    line with the install hint (and the import error's message); the default campaign leaves them out in
    one line."""
    import subprocess
    import sys

    if how == "missing":
        setup = "sys.modules['ompl'] = None"
    else:
        (tmp_path / "ompl").mkdir()
        (tmp_path / "ompl" / "__init__.py").write_text(
            "raise ImportError('libompl.so.18: cannot open shared object file')\n"
        )
        setup = f"sys.path.insert(0, {str(tmp_path)!r})"
    scenario = _scenario(tmp_path, "peer", planner={"name": "ompl-bitstar"})
    argvs = {
        "--planner": ["plan", "smooth-1", "--planner", "ompl-bitstar", "--runs", "1"],
        "refined twin": ["plan", "smooth-1", "--planner", "ompl-bitstar-refined", "--runs", "1"],
        "planner.name": ["plan", scenario, "--runs", "1"],
        "bench paper": [*_SWEEP[:4], "--planners", "ompl-bitstar", "--out", str(tmp_path / "b")],
        "bench anytime": [
            "bench",
            "anytime",
            "--scenarios",
            "smooth-1",
            "--planners",
            "ompl-fmt",
            "--out",
            str(tmp_path / "a"),
        ],
    }
    code = _OMPL_PROBE.format(setup=setup, argvs=argvs)
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    hint = 'pip install "costaware[peers]"'
    reason = "not installed" if how == "missing" else "cannot be imported: libompl.so.18: cannot open shared object"
    for key in argvs:
        code, err = out[key]
        assert code == 2 and err.count("\n") == 1 and err.startswith("costaware: error: "), (key, err)
        assert "ompl-" in err and hint in err and reason in err and "unknown planner" not in err, (key, err)
    chosen, note = out["default"]
    assert chosen and not [p for p in chosen if p.startswith("ompl-")]
    assert note.count("\n") == 1 and "ompl-bitstar" in note and hint in note
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


# The Python API: every public callable refuses a wrong type for each argument in one line naming it, before
# any work. What the API returns (results, the scenario) is built by it, not by its callers.
RETURNED = {"PlanResult", "ProtocolResult", "Scenario", "SimResult", "ValidationResult"}
CONSTANTS = {"DEFAULT_PLANNER"}


class _Wrong:
    """A value of a type no argument of the API takes."""

    def __repr__(self) -> str:
        return "<wrong>"


@pytest.fixture(scope="module")
def api(tmp_path_factory) -> dict:
    import costaware as ca

    folder = tmp_path_factory.mktemp("api")
    toml = _scenario(folder, "api")
    sc = ca.load_scenario(toml)
    return {"toml": toml, "sc": sc, "result": ca.plan(sc, "b-rrt", runs=1, seed=0), "folder": folder}


def _valid(name: str, api: dict) -> dict:
    sc, result = api["sc"], api["result"]
    return {
        "load_scenario": {"name_or_path": "smooth-1"},
        "plan": {"scenario": sc, "planner": "b-rrt", "runs": 1, "seed": 0},
        "planner_names": {},
        "scenario_sets": {},
        "simulate": {"scenario": sc, "plan": result},
        "record": {"path": api["folder"] / "r.rrd", "scenario": sc, "plan": result},
        "validate": {"scenario": sc, "plan": result, "trials": 1},
        "Perturbation": {},
        "Sensing": {},
    }[name]


def _public():
    import costaware as ca

    return sorted(ca.__all__)


@pytest.mark.parametrize("name", _public())
def test_api_contract_every_argument_is_checked(name, api):
    import inspect

    import costaware as ca

    obj = getattr(ca, name)
    if name in CONSTANTS:
        assert not callable(obj)
        return
    if name in RETURNED:
        assert isinstance(obj, type)
        return
    base = _valid(name, api)  # a new public name needs a row here (and in RETURNED or CONSTANTS otherwise)
    for param in inspect.signature(obj).parameters:
        with pytest.raises((TypeError, ValueError)) as err:
            obj(**{**base, param: _Wrong()})
        message = str(err.value)
        assert "\n" not in message and param in message, (name, param, message)
    assert not (api["folder"] / "r.rrd").exists()


def test_api_refuses_what_it_used_to_misread(api):
    """seed 1.5 is not seed 1; a string is not a number; None is not a scenario; a list is not a mapping."""
    import costaware as ca

    sc, result = api["sc"], api["result"]
    for kwargs, words in (
        ({"seed": 1.5}, ["seed", "integer"]),
        ({"seed": -1}, ["seed", ">= 0"]),
        ({"deadline": "1"}, ["deadline"]),
        ({"params": [1, 2]}, ["params", "mapping"]),
    ):
        with pytest.raises((TypeError, ValueError)) as err:
            ca.plan(sc, "b-rrt", runs=None if "deadline" in kwargs else 1, **kwargs)
        assert all(w in str(err.value) for w in words) and "\n" not in str(err.value), str(err.value)
    with pytest.raises(TypeError, match="load_scenario: name_or_path"):
        ca.load_scenario(None)
    with pytest.raises(TypeError, match="record: sim"):
        ca.record(api["folder"] / "x.rrd", sc, result, sim="abc")
    with pytest.raises(ValueError, match="record: path .*is a directory"):
        ca.record(api["folder"], sc, result)
    assert sorted(p.name for p in api["folder"].iterdir()) == ["api.toml"]  # nothing written, no temporary


def test_api_takes_a_scenario_name_or_path_and_mappings(api):
    """simulate takes the scenario as a TOML path (or a built-in name), and the perturbation as a mapping."""
    import costaware as ca

    run = ca.simulate(api["toml"], api["result"].best.controls, perturbation={"payload_kg": 0.5})
    assert isinstance(run, ca.SimResult) and len(run.time_s) > 1
    with pytest.raises(ValueError, match="simulate: perturbation: unknown field 'payload'"):
        ca.simulate(api["sc"], api["result"], perturbation={"payload": 0.5})
    with pytest.raises(ValueError, match="simulate: perturbation.payload_kg"):
        ca.simulate(api["sc"], api["result"], perturbation={"payload_kg": -1.0})


# The cost-map cache folder comes only from what the user set.
def test_cache_folder_only_from_the_environment(monkeypatch, tmp_path):
    from planner.maps import cache

    for var in ("COSTAWARE_CACHE_DIR", "XDG_CACHE_HOME", "HOME"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(Path, "home", lambda: pytest.fail("the account database's home was consulted"))
    assert cache.cache_dir() is None and cache.cache_entries() == [] and cache.clear_cache() == (0, 0)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache.cache_dir() == tmp_path / "home" / ".cache" / "costaware"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/cache")  # the XDG specification: a relative value is ignored
    assert cache.cache_dir() == tmp_path / "home" / ".cache" / "costaware"
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache.cache_dir() == tmp_path / "xdg" / "costaware"
    monkeypatch.setenv("COSTAWARE_CACHE_DIR", str(tmp_path / "own"))
    assert cache.cache_dir() == tmp_path / "own"


def test_cache_folder_of_another_user_is_not_used(monkeypatch, tmp_path):
    """HOME pointing at another user's folder (sudo without -H): no cache, and the reason names the uid."""
    from planner.maps import cache

    if not hasattr(os, "geteuid"):
        pytest.skip("no user ids on this platform")
    for var in ("COSTAWARE_CACHE_DIR", "XDG_CACHE_HOME"):
        monkeypatch.delenv(var, raising=False)
    (tmp_path / "home").mkdir()
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    owner = (tmp_path / "home").stat().st_uid
    monkeypatch.setattr(os, "geteuid", lambda: owner + 1)  # this process runs as someone else
    folder, why = cache.cache_choice()
    assert folder is None and f"uid {owner}" in why and "HOME" in why
    monkeypatch.setenv("COSTAWARE_CACHE_DIR", str(tmp_path / "home" / "shared"))  # an explicit choice is kept
    assert cache.cache_dir() == tmp_path / "home" / "shared"


def test_no_cache_folder_runs_with_one_warning_line(tmp_path, monkeypatch, capsys):
    """With neither COSTAWARE_CACHE_DIR, XDG_CACHE_HOME nor HOME, a command builds its map without a cache,
    says so in one line and writes nothing; ``cache list`` refuses in one line."""
    import subprocess
    import sys

    scenario = _scenario(tmp_path, "tiny")
    env = {k: v for k, v in os.environ.items() if k not in ("COSTAWARE_CACHE_DIR", "XDG_CACHE_HOME", "HOME")}
    before = _listing(tmp_path)
    argv = [sys.executable, "-m", "sim.app.cli", "scenario", "validate", scenario]
    run = subprocess.run(argv, capture_output=True, text=True, env=env, cwd=tmp_path, timeout=120)
    assert run.returncode == 0 and "ok" in run.stdout, run.stderr
    assert run.stderr.count("\n") == 1 and run.stderr.startswith("costaware: warning: no cost-map cache"), run.stderr
    assert _listing(tmp_path) == before
    for var in ("COSTAWARE_CACHE_DIR", "XDG_CACHE_HOME", "HOME"):
        monkeypatch.delenv(var, raising=False)
    assert main(["cache", "list"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "HOME" in err, err
