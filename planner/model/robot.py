"""Which robot a scenario drives: the MJCF model file and the names of its parts (the ``[robot]`` table).

The planner plans for a Dubins car and never reads the robot's model; the simulator (sim.execution.robot)
reads and checks it. This module only names the model: a :class:`RobotModelSpec` holds the absolute path of
the MJCF file, the chassis body, the two wheel hinge joints, the caster geoms and an optional footprint
radius. :func:`robot_model_path` is the one place where a model name or path becomes a file: a value ending
in ``.xml`` is a path (relative to the scenario file's folder), any other value a built-in model of
``models/`` (:func:`builtin_robots`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from planner.util.distribution import checkout_root, package_path

__all__ = ["DEFAULT_ROBOT", "MODELS_DIR", "RobotModelSpec", "builtin_robots", "models_dir", "robot_model_path"]


def models_dir() -> Path:
    """The built-in robot models' folder: ``costaware/models`` of an installed distribution (a wheel,
    ``pip install .``: the repository's ``models/`` folder is shipped as that package's data), else
    ``models/`` at the root of the source checkout imported (an editable install, ``PYTHONPATH``)."""
    installed = package_path("costaware", "models")
    if (installed / "diffdrive.xml").is_file():
        return installed
    return checkout_root() / "models"


MODELS_DIR = models_dir()
DEFAULT_ROBOT = "diffdrive"  # models/diffdrive.xml, the robot of every scenario without [robot] model


@dataclass(frozen=True)
class RobotModelSpec:
    """A differential-drive robot model (docs/simulation.md "Your own robot").

    Attributes:
        file: absolute path of the MJCF file.
        chassis: the chassis body (a free body directly in the worldbody).
        left_wheel, right_wheel: the two driven wheel hinge joints (left at +y of the chassis).
        casters: geoms made compliant on a terrain (None: every collision geom whose name starts with
            ``caster``).
        footprint_radius_m: the collision footprint radius (m) for clearance checks; None derives it from
            the collision geoms (a value given may not be smaller than theirs).
    """

    file: str
    chassis: str = "chassis"
    left_wheel: str = "wheel_left"
    right_wheel: str = "wheel_right"
    casters: tuple[str, ...] | None = None
    footprint_radius_m: float | None = None

    @property
    def name(self) -> str:
        """The model's name as a user would say it: the file name without ``.xml``."""
        return Path(self.file).stem

    @classmethod
    def default(cls) -> RobotModelSpec:
        """The built-in robot (models/diffdrive.xml) with its own part names."""
        return cls(file=str(robot_model_path(None)))


def builtin_robots() -> dict[str, Path]:
    """Every built-in robot model: its name and its MJCF file under ``models/``."""
    return {p.stem: p for p in sorted(MODELS_DIR.glob("*.xml"))}


def robot_model_path(model: str | None, base_dir: str | os.PathLike[str] | None = None) -> Path:
    """The MJCF file a ``[robot] model`` value names: None -> the default robot; a value ending in ``.xml``
    -> that path, relative to ``base_dir`` (the scenario file's folder; the working directory if None);
    any other value -> the built-in model of that name. Raises ``KeyError`` for an unknown built-in name.
    Nothing is opened."""
    if model is None:
        model = DEFAULT_ROBOT
    if model.lower().endswith(".xml"):
        path = Path(model).expanduser()
        if not path.is_absolute():
            path = Path(base_dir if base_dir is not None else Path.cwd()) / path
        return path.absolute()
    builtins = builtin_robots()
    if model not in builtins:
        raise KeyError(model)
    return builtins[model]
