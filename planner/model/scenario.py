"""Scenarios: one human-editable TOML file per planning problem, validated on load.

A scenario holds the workspace, start (x, y, theta) and goal (x, y, radius), obstacles, the soft-obstacle
zone (radius r, logistic slope nu), the cost-map source, the objective weights (alpha, beta, w_Phi), the
robot (speed, turn-rate bound, control period), planner defaults and optional size limits. Data files are
referenced by paths relative to the TOML file, which is read by :func:`planner.util.inputs.read_text` (UTF-8,
a BOM allowed, or UTF-16 with one; any line ends). Every key is checked: unknown keys (typos), missing keys,
wrong types, NaN or infinite numbers or numbers beyond +-1e100 (:mod:`planner.util.inputs`), angles beyond a
full turn (``start.theta`` and ``obstacles[i].angle`` are radians in [-2 pi, 2 pi]: 45 is refused, not read as
45 rad), non-positive radii or length scales, negative seeds, unknown planner names, a start or goal outside
the workspace or inside a soft-obstacle zone, a start inside the goal disk (nothing to plan), unusable data
files, and problems larger than a size limit (:mod:`planner.util.sizes`; the ``[limits]`` table raises them)
each raise :class:`ScenarioError`, whose message is one line naming the file, the key and the problem.
The ``[robot]`` table may name the simulated robot's MJCF model and its parts (:mod:`planner.model.robot`):
here the file must exist; the simulator checks its contents and that the plans' wheel speeds fit it
(sim.execution.robot.scenario_robot), before any command plans.

Built-in scenarios live in ``planner/scenarios/<set>/<name>.toml``; sets are the folder names.
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from planner.maps.costmap import CostMap
from planner.maps.sizes import data_shape
from planner.maps.source import build_costmap
from planner.maps.spec import CostMapSpec, MapSourceError
from planner.maps.synthetic import PATTERNS as SURVEY_PATTERNS
from planner.maps.tiled import TiledCostMap, TileSpec, build_tiled_costmap
from planner.model.dubins import DubinsCar
from planner.model.objective import Objective
from planner.model.robot import RobotModelSpec, builtin_robots, robot_model_path
from planner.model.sizes import map_estimates, obstacle_estimates, rollout_estimates, screen_estimates
from planner.model.terrain import TerrainError, TerrainSpec, load_terrain, terrain_estimates
from planner.model.world import CircleObstacle, RectObstacle, Workspace, World
from planner.util import sizes as size_limits
from planner.util.checks import check_type
from planner.util.distribution import package_path
from planner.util.files import input_problem
from planner.util.inputs import TextFileError, number_problem, read_text

__all__ = [
    "Scenario",
    "ScenarioError",
    "builtin_scenarios",
    "file_problem",
    "load_scenario",
    "scenario_sets",
    "DEFAULT_SCENARIO",
]

BUILTIN_DIR = package_path("planner", "scenarios")  # <set>/<name>.toml and their data files (package data)
DEFAULT_SCENARIO = "smooth-1"


class ScenarioError(ValueError):
    """An invalid scenario: ``str(err)`` is ``"<file>: <key>: <problem>"``, one line."""

    def __init__(self, source: str, key: str, problem: str) -> None:
        super().__init__(f"{source}: {key}: {problem}")
        self.source, self.key, self.problem = source, key, problem

    def __reduce__(self):  # picklable: a worker process's error reaches the sweep intact
        return type(self), (self.source, self.key, self.problem)

    @classmethod
    def from_message(cls, message: str, source: str, key: str) -> ScenarioError:
        """An error whose one-line message is already "<source>: <key>: <problem>"."""
        prefix = f"{source}: {key}: "
        return cls(source, key, message[len(prefix) :] if message.startswith(prefix) else message)


@dataclass(frozen=True)
class Scenario:
    """A validated planning problem. Build one with :func:`load_scenario` or :func:`parse_scenario`."""

    name: str
    description: str
    workspace: Workspace
    start: tuple[float, float, float]  # m, m, rad
    goal: tuple[float, float]  # m
    goal_radius: float  # m
    world: World
    car: DubinsCar
    alpha: float
    beta: float
    phi_weight: float
    costmap_spec: CostMapSpec
    planner: dict[str, Any] = field(default_factory=dict)
    source: str = "<memory>"
    raw: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)
    limits: dict[str, float] = field(default_factory=dict)  # the [limits] table given (planner.util.sizes)
    terrain: TerrainSpec | None = None  # the [terrain] table: elevation for the simulated robot (planner.model.terrain)
    robot: RobotModelSpec | None = None  # the [robot] model and its part names (None: models/diffdrive.xml)

    @cached_property
    def costmap(self) -> CostMap:
        """The scenario's cost map, built on first use (and cached on disk); its size is checked first."""
        spec = self.costmap_spec
        self.check_sizes(map_estimates(spec, self.workspace.extent, data_shape(spec)))
        try:
            return build_costmap(spec, self.workspace.extent)
        except MapSourceError as exc:
            raise ScenarioError(self.source, exc.key, str(exc)) from None

    def tiled_costmap(self, tiles: TileSpec | None = None) -> TiledCostMap:
        """The scenario's cost map as a tiled map (:mod:`planner.maps.tiled`: tiles evaluated on first touch,
        a coarse pyramid, full-resolution windows), for fields too large for one node grid; its sizes are
        checked against the scenario's limits first. A bad tile setting is a ScenarioError naming it."""
        try:
            return build_tiled_costmap(
                self.costmap_spec, self.workspace.extent, tiles, limits=self.limits, source=self.source
            )
        except MapSourceError as exc:
            raise ScenarioError(self.source, exc.key, str(exc)) from None
        except size_limits.SizeLimitError as exc:
            raise ScenarioError.from_message(str(exc), self.source, exc.key) from None

    def check_sizes(self, estimates) -> None:
        """Raise :class:`ScenarioError` if an estimate (:mod:`planner.util.sizes`) exceeds this scenario's limits."""
        try:
            size_limits.check(estimates, self.limits, self.source)
        except size_limits.SizeLimitError as exc:
            raise ScenarioError.from_message(str(exc), self.source, exc.key) from None

    @cached_property
    def objective(self) -> Objective:
        return Objective(
            self.costmap, self.world, self.car, self.goal, self.goal_radius, self.alpha, self.beta, self.phi_weight
        )

    def prepare(self) -> Scenario:
        """Build (or load) everything planning reads lazily, the cost map, the objective and the world's
        signed-distance grid, so that none of it is charged to a planner's budget; returns the scenario."""
        self.objective.evaluate(np.array(self.start), np.zeros((1, 2)))
        return self

    @property
    def has_obstacles(self) -> bool:
        return len(self.world.obstacles) > 0

    def to_toml(self) -> str:
        """The scenario as a complete TOML file that :func:`load_scenario` accepts (paths made absolute)."""
        return _dump_toml(self.raw)


# ---------------------------------------------------------------------------------------------- schema
# Each table maps a key to (type, default); default REQUIRED means the key must be present.
REQUIRED = object()
_NUM = (int, float)

SCHEMA: dict[str, dict[str, tuple[Any, Any]]] = {
    "": {"name": (str, REQUIRED), "description": (str, "")},
    "workspace": {
        "xmin": (_NUM, REQUIRED),
        "xmax": (_NUM, REQUIRED),
        "ymin": (_NUM, REQUIRED),
        "ymax": (_NUM, REQUIRED),
    },
    "start": {"x": (_NUM, REQUIRED), "y": (_NUM, REQUIRED), "theta": (_NUM, REQUIRED)},
    "goal": {"x": (_NUM, REQUIRED), "y": (_NUM, REQUIRED), "radius": (_NUM, REQUIRED)},
    "objective": {"alpha": (_NUM, 0.1), "beta": (_NUM, 1.0), "phi_weight": (_NUM, 0.0)},
    "robot": {
        "speed": (_NUM, 2.0),
        "max_turn_rate": (_NUM, math.pi / 2 - 0.01),
        "ts": (_NUM, 0.1),
        "model": (str, None),
        "chassis": (str, None),
        "left_wheel": (str, None),
        "right_wheel": (str, None),
        "casters": (list, None),
        "footprint_radius": (_NUM, None),
    },
    "zone": {"radius": (_NUM, 1.5), "nu": (_NUM, 5.0)},
    "costmap": {
        "source": (str, REQUIRED),
        "resolution": (_NUM, 0.1),
        "normalize": (bool, True),
        "sigma_f2": (_NUM, None),
        "length_scale2": (_NUM, None),
        "noise_var": (_NUM, None),
        "seed": (int, 0),
        "sites": (str, "lattice"),
        "site_spacing": (_NUM, 1.0),
        "n_sites": (int, 1500),
        "restarts": (int, 5),
        "file": (str, None),
        "extent": (list, None),
        "interpolation": (str, "gp"),
        "solver": (str, "auto"),
        "risk_kappa": (_NUM, 0.0),
        "fit": (bool, True),
    },
    "planner": {"name": (str, None), "deadline_s": (_NUM, 10.0), "runs": (int, None), "seed": (int, 0)},
    "terrain": {"file": (str, None), "array": (str, None), "scale": (_NUM, 1.0), "extent": (list, None)},
    "limits": {key: (_NUM, None) for key in size_limits.DEFAULT_LIMITS},
}
OBSTACLE_SCHEMA = {
    "circle": {"type": (str, REQUIRED), "x": (_NUM, REQUIRED), "y": (_NUM, REQUIRED), "radius": (_NUM, REQUIRED)},
    "rectangle": {
        "type": (str, REQUIRED),
        "x": (_NUM, REQUIRED),
        "y": (_NUM, REQUIRED),
        "width": (_NUM, REQUIRED),
        "height": (_NUM, REQUIRED),
        "angle": (_NUM, 0.0),
    },
}
POSITIVE = {
    "goal.radius",
    "robot.speed",
    "robot.max_turn_rate",
    "robot.ts",
    "robot.footprint_radius",
    "zone.radius",
    "zone.nu",
    "costmap.resolution",
    "costmap.sigma_f2",
    "costmap.length_scale2",
    "costmap.site_spacing",
    "costmap.n_sites",
    "planner.deadline_s",
    "planner.runs",
    "terrain.scale",
    *(f"limits.{k}" for k in size_limits.DEFAULT_LIMITS),
}
NON_NEGATIVE = {
    "objective.alpha",
    "objective.beta",
    "objective.phi_weight",
    "costmap.noise_var",
    "costmap.restarts",
    "costmap.seed",
    "planner.seed",
    "costmap.risk_kappa",
}
MAX_ANGLE_RAD = 2 * math.pi  # start.theta and obstacles[i].angle: larger is a typo or degrees, not a heading
PRIOR_DEFAULTS = {"sigma_f2": 1.0, "length_scale2": 5.0, "noise_var": 1e-4}
SOURCES = ("gp-prior", "measurements", "raster", "synthetic-survey")


def _typename(t: Any) -> str:
    if t is _NUM:
        return "a number"
    return {str: "a string", bool: "true or false", int: "an integer", list: "an array"}[t]


def _check_table(src: str, prefix: str, table: Any, schema: dict[str, tuple[Any, Any]]) -> dict[str, Any]:
    where = prefix or "top level"
    if not isinstance(table, dict):
        raise ScenarioError(src, prefix, "expected a table")
    for key in table:
        if key not in schema:
            known = ", ".join(sorted(schema))
            raise ScenarioError(
                src, f"{prefix + '.' if prefix else ''}{key}", f"unknown key in {where} (known: {known})"
            )
    out = {}
    for key, (typ, default) in schema.items():
        full = f"{prefix}.{key}" if prefix else key
        if key not in table:
            if default is REQUIRED:
                raise ScenarioError(src, full, "missing required key")
            out[key] = default
            continue
        value = table[key]
        ok = isinstance(value, typ) and not (typ in (_NUM, int) and isinstance(value, bool))
        if not ok:
            raise ScenarioError(src, full, f"expected {_typename(typ)}, got {value!r}")
        if isinstance(value, int) and not -(2**63) <= value < 2**63:
            digits = int(value.bit_length() * math.log10(2)) + 1
            raise ScenarioError(src, full, f"an integer of {digits} digits, beyond the 64-bit integers of TOML")
        if typ is _NUM:
            value = float(value)
            problem = number_problem(value)
            if problem:
                raise ScenarioError(src, full, problem)
        if (full == "start.theta" or prefix.startswith("obstacles[") and key == "angle") and abs(value) > MAX_ANGLE_RAD:
            raise ScenarioError(
                src,
                full,
                f"{value:g} rad is more than a full turn: angles are radians in [-2 pi, 2 pi]"
                + (f" (if {value:g} is in degrees: {math.radians(value):.6g} rad)" if abs(value) <= 360 else ""),
            )
        if full in POSITIVE and value <= 0:
            raise ScenarioError(src, full, f"must be > 0, got {value}")
        if full in NON_NEGATIVE and value < 0:
            raise ScenarioError(src, full, f"must be >= 0, got {value}")
        out[key] = value
    return out


def parse_scenario(data: dict[str, Any], source: str = "<memory>", base_dir: Path | None = None) -> Scenario:
    """Validate a scenario dictionary (as read from TOML) and build the :class:`Scenario`."""
    src = source
    allowed = set(SCHEMA[""]) | {name for name in SCHEMA if name} | {"obstacles"}
    for key, value in data.items():
        if key not in allowed:
            raise ScenarioError(src, key, f"unknown key at top level (known: {', '.join(sorted(allowed))})")
        if key in SCHEMA and not isinstance(value, dict):
            raise ScenarioError(src, key, "expected a table")
    top = _check_table(src, "", {k: data[k] for k in SCHEMA[""] if k in data}, SCHEMA[""])
    tables = {name: _check_table(src, name, data.get(name, {}), SCHEMA[name]) for name in SCHEMA if name}
    for name in ("workspace", "start", "goal", "costmap"):
        if name not in data:
            raise ScenarioError(src, name, "missing required table")

    ws = tables["workspace"]
    if not (ws["xmax"] > ws["xmin"]):
        raise ScenarioError(src, "workspace.xmax", f"must be > xmin ({ws['xmin']}), got {ws['xmax']}")
    if not (ws["ymax"] > ws["ymin"]):
        raise ScenarioError(src, "workspace.ymax", f"must be > ymin ({ws['ymin']}), got {ws['ymax']}")
    workspace = Workspace(ws["xmin"], ws["xmax"], ws["ymin"], ws["ymax"])

    obstacles = _parse_obstacles(src, data.get("obstacles", []))
    zone = tables["zone"]
    world = World(workspace, tuple(obstacles), zone["radius"], zone["nu"])
    robot = tables["robot"]
    car = DubinsCar(robot["speed"], robot["max_turn_rate"], robot["ts"])
    diagonal = math.hypot(ws["xmax"] - ws["xmin"], ws["ymax"] - ws["ymin"])
    if car.speed * car.ts > diagonal:
        raise ScenarioError(
            src,
            "robot.ts",
            f"one control period moves the robot v t_s = {car.speed * car.ts:.4g} m, "
            f"more than the workspace diagonal ({diagonal:.4g} m): no plan fits; use t_s <= "
            f"{diagonal / car.speed:.4g} s",
        )
    st, gl = tables["start"], tables["goal"]
    for label, x, y in (("start", st["x"], st["y"]), ("goal", gl["x"], gl["y"])):
        if not workspace.contains_xy(np.array(x), np.array(y)):
            raise ScenarioError(src, label, f"({x}, {y}) is outside the workspace {workspace.extent}")
        if not world.inside_xy(np.array(x), np.array(y)):
            raise ScenarioError(
                src,
                label,
                f"({x}, {y}) is within {world.border_margin} m of the workspace border "
                "(free states keep that margin so that the robot's body stays inside)",
            )
        d = float(world.signed_distance_xy(np.array(x), np.array(y)))
        if d <= world.zone_radius:
            raise ScenarioError(
                src,
                label,
                f"({x}, {y}) is inside a soft-obstacle zone (distance {d:.3g} m "
                f"to the nearest obstacle, zone radius {world.zone_radius} m)",
            )

    to_goal = math.hypot(st["x"] - gl["x"], st["y"] - gl["y"])
    if to_goal <= gl["radius"]:  # the goal test (x - gx)^2 + (y - gy)^2 <= r^2 holds at the start already
        raise ScenarioError(
            src,
            "start",
            f"({st['x']:g}, {st['y']:g}) lies inside the goal disk (distance {to_goal:.4g} m <= goal.radius "
            f"{gl['radius']:.4g} m): nothing to plan; move the start or shrink the goal",
        )

    spec = _parse_costmap(src, tables["costmap"], base_dir, data.get("costmap", {}))
    obj = tables["objective"]
    raw = _canonical(data, tables, spec, obstacles)
    limits = {k: v for k, v in tables["limits"].items() if v is not None}
    terrain = _parse_terrain(src, tables["terrain"], base_dir, workspace.extent, limits) if "terrain" in data else None
    if terrain is not None:
        raw["terrain"] = {"file": terrain.file, **({"array": terrain.array} if terrain.array else {})}
        raw["terrain"] |= {"scale": terrain.scale, "extent": list(terrain.extent)}
    robot_model = _parse_robot_model(src, tables["robot"], base_dir)
    raw["robot"] = {k: v for k, v in raw["robot"].items() if v is not None}
    if robot_model is not None and "model" in raw["robot"]:
        raw["robot"]["model"] = robot_model.file
    sc = Scenario(
        name=top["name"],
        description=top["description"],
        workspace=workspace,
        start=(st["x"], st["y"], st["theta"]),
        goal=(gl["x"], gl["y"]),
        goal_radius=gl["radius"],
        world=world,
        car=car,
        alpha=obj["alpha"],
        beta=obj["beta"],
        phi_weight=obj["phi_weight"],
        costmap_spec=spec,
        planner=tables["planner"],
        source=src,
        raw=raw,
        limits=limits,
        terrain=terrain,
        robot=robot_model,
    )
    # sizes the scenario alone implies (the data files' sizes are checked when the map is built)
    sc.check_sizes(
        map_estimates(spec, workspace.extent)
        + rollout_estimates(car.speed, car.ts, workspace.extent)
        + obstacle_estimates(len(obstacles))
    )
    sc.check_sizes(screen_estimates(world))  # counted over the obstacles, once their number is within its limit
    return sc


ROBOT_MODEL_KEYS = ("model", "chassis", "left_wheel", "right_wheel", "casters", "footprint_radius")


def _parse_robot_model(src: str, rt: dict[str, Any], base_dir: Path | None) -> RobotModelSpec | None:
    """The robot model the [robot] table names (None when it names none of its keys: the default robot); the
    file must exist and be readable here, its MJCF is checked by the simulator (sim.execution.robot)."""
    if all(rt[k] is None for k in ROBOT_MODEL_KEYS):
        return None
    try:
        path = robot_model_path(rt["model"], base_dir)
    except KeyError:
        raise ScenarioError(
            src,
            "robot.model",
            f"no built-in robot {rt['model']!r} (built-in: {', '.join(builtin_robots())}); "
            "a model file's name ends in .xml",
        ) from None
    problem = file_problem(path)
    if problem:
        raise ScenarioError(src, "robot.model", f"{path}: {problem}")
    casters = rt["casters"]
    if casters is not None:
        if not all(isinstance(c, str) and c for c in casters):
            raise ScenarioError(src, "robot.casters", f"expected an array of geom names, got {casters!r}")
        casters = tuple(casters)
    names = {k: rt[k] for k in ("chassis", "left_wheel", "right_wheel") if rt[k] is not None}
    for key, value in names.items():
        if not value.strip():
            raise ScenarioError(src, f"robot.{key}", "expected a name in the model, got an empty string")
    return RobotModelSpec(file=str(path), casters=casters, footprint_radius_m=rt["footprint_radius"], **names)


def _parse_terrain(
    src: str, tt: dict[str, Any], base_dir: Path | None, ws_extent: tuple[float, float, float, float], limits
) -> TerrainSpec:
    """The [terrain] table: the elevation raster checked (file, shape, values, extent covering the workspace)."""
    if tt["file"] is None:
        raise ScenarioError(src, "terrain.file", "missing required key (a .npy raster or a .npz)")
    path = Path(tt["file"])
    if not path.is_absolute():
        path = (base_dir or Path.cwd()) / path
    problem = file_problem(path)
    if problem:
        raise ScenarioError(src, "terrain.file", f"{path}: {problem}")
    extent = tt["extent"]
    if extent is None:
        extent = ws_extent
    else:
        extent = _extent(src, "terrain.extent", extent)
        tol = 1e-9 * max(1.0, *(abs(e) for e in ws_extent))
        if not (
            extent[0] <= ws_extent[0] + tol
            and extent[1] >= ws_extent[1] - tol
            and extent[2] <= ws_extent[2] + tol
            and extent[3] >= ws_extent[3] - tol
        ):
            raise ScenarioError(src, "terrain.extent", f"{list(extent)} does not cover the workspace {list(ws_extent)}")
    spec = TerrainSpec(file=str(path.resolve()), extent=tuple(extent), scale=tt["scale"], array=tt["array"])
    try:
        size_limits.check(terrain_estimates(spec), limits, src)
    except size_limits.SizeLimitError as exc:
        raise ScenarioError.from_message(str(exc), src, exc.key) from None
    try:
        load_terrain(spec)
    except TerrainError as exc:
        raise ScenarioError(src, exc.key, str(exc)) from None
    return spec


def _extent(src: str, key: str, extent: list) -> tuple[float, float, float, float]:
    """An ``extent`` array: 4 finite numbers within the input range, xmin < xmax and ymin < ymax."""
    if len(extent) != 4 or not all(
        isinstance(e, _NUM) and not isinstance(e, bool) and number_problem(float(e)) is None for e in extent
    ):
        raise ScenarioError(src, key, "expected 4 finite numbers [xmin, xmax, ymin, ymax] (|x| <= 1e100)")
    if not (extent[1] > extent[0] and extent[3] > extent[2]):
        raise ScenarioError(src, key, f"expected xmin < xmax and ymin < ymax, got {extent}")
    return tuple(float(e) for e in extent)


def _parse_obstacles(src: str, items: Any) -> list[CircleObstacle | RectObstacle]:
    if not isinstance(items, list):
        raise ScenarioError(src, "obstacles", "expected an array of tables ([[obstacles]])")
    out: list[CircleObstacle | RectObstacle] = []
    for i, item in enumerate(items):
        key = f"obstacles[{i}]"
        if not isinstance(item, dict):
            raise ScenarioError(src, key, "expected a table")
        kind = item.get("type")
        if kind not in OBSTACLE_SCHEMA:
            raise ScenarioError(src, f"{key}.type", f'expected "circle" or "rectangle", got {kind!r}')
        ob = _check_table(src, key, item, OBSTACLE_SCHEMA[kind])
        for dim in ("radius", "width", "height"):
            if dim in ob and ob[dim] <= 0:
                raise ScenarioError(src, f"{key}.{dim}", f"must be > 0, got {ob[dim]}")
        if kind == "circle":
            out.append(CircleObstacle(ob["x"], ob["y"], ob["radius"]))
        else:
            out.append(RectObstacle(ob["x"], ob["y"], ob["width"] / 2, ob["height"] / 2, ob["angle"]))
    return out


def _parse_costmap(src: str, cm: dict[str, Any], base_dir: Path | None, given: dict[str, Any]) -> CostMapSpec:
    source = cm["source"]
    if source not in SOURCES:
        expected = ", ".join(f'"{s}"' for s in SOURCES[:-1]) + f' or "{SOURCES[-1]}"'
        raise ScenarioError(src, "costmap.source", f"expected {expected}, got {source!r}")
    hyper_keys = ("sigma_f2", "length_scale2", "noise_var")
    given_hyper = [k for k in hyper_keys if cm[k] is not None]
    drawn = source in ("gp-prior", "synthetic-survey")  # the field is a prior draw: its hyperparameters are known
    if drawn:
        for k in hyper_keys:
            if cm[k] is None:
                cm[k] = PRIOR_DEFAULTS[k]
    if source == "gp-prior" and cm["sites"] not in ("lattice", "random"):
        raise ScenarioError(src, "costmap.sites", f'expected "lattice" or "random", got {cm["sites"]!r}')
    if source == "synthetic-survey":
        if "sites" not in given:
            cm["sites"] = "lawnmower"
        if cm["sites"] not in SURVEY_PATTERNS:
            expected = " or ".join(f'"{p}"' for p in SURVEY_PATTERNS)
            raise ScenarioError(src, "costmap.sites", f"expected {expected}, got {cm['sites']!r}")
        if "site_spacing" not in given:  # flight lines one length scale apart
            cm["site_spacing"] = math.sqrt(cm["length_scale2"])
    elif "fit" in given:
        raise ScenarioError(src, "costmap.fit", 'only used by source "synthetic-survey"')
    if not drawn and given_hyper and len(given_hyper) != 3:
        missing = [k for k in hyper_keys if cm[k] is None]
        raise ScenarioError(
            src,
            f"costmap.{missing[0]}",
            "give all of sigma_f2, length_scale2 and noise_var, or none of them to learn them from the data",
        )
    if drawn:
        for k in ("file", "extent"):
            if k in given:
                raise ScenarioError(src, f"costmap.{k}", f'not used by source "{source}"')
    else:
        if cm["file"] is None:
            raise ScenarioError(src, "costmap.file", f'source "{source}" needs a data file')
        path = Path(cm["file"])
        if not path.is_absolute():
            path = (base_dir or Path.cwd()) / path
        problem = file_problem(path)
        if problem:
            raise ScenarioError(src, "costmap.file", f"{path}: {problem}")
        cm["file"] = str(path.resolve())
    if cm["interpolation"] not in ("gp", "bilinear"):
        raise ScenarioError(src, "costmap.interpolation", f'expected "gp" or "bilinear", got {cm["interpolation"]!r}')
    if cm["solver"] not in ("auto", "exact", "scalable"):
        raise ScenarioError(src, "costmap.solver", f'expected "auto", "exact" or "scalable", got {cm["solver"]!r}')
    if "solver" in given and source not in ("measurements", "synthetic-survey"):
        raise ScenarioError(
            src, "costmap.solver", f'only used by sources "measurements" and "synthetic-survey", not "{source}"'
        )
    if cm["risk_kappa"] > 0 and source == "raster" and cm["interpolation"] == "bilinear":
        raise ScenarioError(
            src,
            "costmap.risk_kappa",
            "needs a GP posterior; a raster used as-is "
            '(interpolation = "bilinear") has none (use interpolation = "gp")',
        )
    extent = cm["extent"]
    if extent is not None:
        extent = _extent(src, "costmap.extent", extent)
    return CostMapSpec(
        source=source,
        resolution=cm["resolution"],
        normalize=cm["normalize"],
        sigma_f2=cm["sigma_f2"],
        length_scale2=cm["length_scale2"],
        noise_var=cm["noise_var"],
        seed=cm["seed"],
        sites=cm["sites"],
        site_spacing=cm["site_spacing"],
        n_sites=cm["n_sites"],
        restarts=cm["restarts"],
        file=cm["file"],
        extent=extent,
        interpolation=cm["interpolation"],
        solver=cm["solver"],
        risk_kappa=cm["risk_kappa"],
        fit=cm["fit"],
    )


def _canonical(data, tables, spec: CostMapSpec, obstacles) -> dict[str, Any]:
    """The complete scenario with every default filled in, for :meth:`Scenario.to_toml`."""
    out: dict[str, Any] = {"name": data["name"], "description": data.get("description", "")}
    for name in ("workspace", "start", "goal", "objective", "robot", "zone"):
        out[name] = dict(tables[name])
    cm = {k: v for k, v in tables["costmap"].items() if v is not None}
    cm["file"] = spec.file
    if spec.extent is not None:
        cm["extent"] = list(spec.extent)
    if spec.source == "gp-prior":
        for k in ("file", "extent", "restarts", "interpolation"):
            cm.pop(k, None)
        if spec.sites == "lattice":
            cm.pop("n_sites", None)
        else:
            cm.pop("site_spacing", None)
    elif spec.source == "synthetic-survey":
        for k in ("file", "extent", "interpolation"):
            cm.pop(k, None)
    else:
        for k in ("sites", "site_spacing", "n_sites"):
            cm.pop(k, None)
        if spec.source == "measurements":
            cm.pop("interpolation", None)
            cm.pop("extent", None)
        elif spec.interpolation == "bilinear":
            cm.pop("risk_kappa", None)
    if spec.source not in ("measurements", "synthetic-survey"):
        cm.pop("solver", None)
    if spec.source != "synthetic-survey":
        cm.pop("fit", None)
    out["costmap"] = {k: v for k, v in cm.items() if v is not None}
    out["planner"] = {k: v for k, v in tables["planner"].items() if v is not None}
    limits = {k: v for k, v in tables["limits"].items() if v is not None}
    if limits:
        out["limits"] = limits
    obs = []
    for o in obstacles:
        if isinstance(o, CircleObstacle):
            obs.append({"type": "circle", "x": o.cx, "y": o.cy, "radius": o.radius})
        else:
            obs.append(
                {
                    "type": "rectangle",
                    "x": o.cx,
                    "y": o.cy,
                    "width": 2 * o.half_x,
                    "height": 2 * o.half_y,
                    "angle": o.angle,
                }
            )
    out["obstacles"] = obs
    return out


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as TOML")


def _dump_toml(raw: dict[str, Any]) -> str:
    lines = [f"name = {_toml_value(raw['name'])}", f"description = {_toml_value(raw['description'])}", ""]
    for name, table in raw.items():
        if isinstance(table, dict):
            lines.append(f"[{name}]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in table.items()]
            lines.append("")
    for ob in raw.get("obstacles", []):
        lines.append("[[obstacles]]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in ob.items()]
        lines.append("")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------- loading
def builtin_scenarios() -> dict[str, Path]:
    """Every built-in scenario name and its file, in set order then name order."""
    return {p.stem: p for p in sorted(BUILTIN_DIR.glob("*/*.toml"), key=lambda p: (p.parent.name, p.stem))}


def scenario_sets() -> dict[str, list[str]]:
    """Built-in sets (folder names) and their scenario names."""
    sets: dict[str, list[str]] = {}
    for name, path in builtin_scenarios().items():
        sets.setdefault(path.parent.name, []).append(name)
    return sets


def file_problem(path: str | os.PathLike[str]) -> str | None:
    """Why ``path`` cannot be read as a data file (one phrase), or None if it is a readable regular file
    (:func:`planner.util.files.input_problem`: nothing is opened, so a FIFO never blocks)."""
    return input_problem(path)


def load_scenario(name_or_path: str | os.PathLike[str]) -> Scenario:
    """Load a built-in scenario by name, or a scenario TOML file by path; raises :class:`ScenarioError`."""
    check_type(
        name_or_path, "load_scenario: name_or_path", (str, os.PathLike), "a built-in scenario name or a TOML path"
    )
    builtins = builtin_scenarios()
    text_name = str(name_or_path)
    path = Path(name_or_path)
    if text_name in builtins and not os.path.lexists(path):
        path = builtins[text_name]
    elif not os.path.lexists(path):
        problem = input_problem(path)  # a name too long or not encodable is said as such
        raise ScenarioError(
            text_name,
            "scenario",
            problem
            if problem and not problem.startswith("no such")
            else f"no such file and no built-in scenario of that name (built-in: {', '.join(builtins)})",
        )
    src = str(path) if text_name not in builtins else f"{text_name} ({path.name})"
    problem = file_problem(path)
    if problem:
        raise ScenarioError(src, "file", problem)
    try:
        data = tomllib.loads(read_text(path))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(src, "toml", f"malformed TOML: {exc}") from None
    except TextFileError as exc:
        raise ScenarioError(src, "file", str(exc)) from None
    except OSError as exc:
        raise ScenarioError(src, "file", f"cannot read: {exc.strerror or exc}") from None
    return parse_scenario(data, src, path.parent)
