"""costaware as an installed package: the wheel holds every file the code reads at run time (the robot model,
the built-in scenarios and their terrain and survey data) and every module, the code finds them through
importlib.resources from an installed location whatever the current folder, and the command answers
``--version`` and runs as ``python -m costaware``.

The wheel is built once (``pip wheel --no-deps``) from a copy of the source tree, so that no ``build/`` folder
is left in the checkout. With setuptools >= 70.1 in the test environment (the test extra) the build needs no
network (``--no-build-isolation``); otherwise pip fetches setuptools into an isolated build environment.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from planner.model.robot import MODELS_DIR, robot_model_path
from planner.model.scenario import BUILTIN_DIR, builtin_scenarios
from planner.util import distribution
from sim.app.cli import main

ROOT = Path(__file__).resolve().parents[1]
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
PACKAGES = ("planner", "sim", "costaware")
# not build inputs: left out of the copy the wheel is built from
NOT_BUILT = (".git", ".venv", "build", "*.egg-info", "__pycache__", ".*_cache", "logs", "docs", "tests", "examples")


def _offline_build() -> bool:
    """Whether this environment's setuptools builds a wheel by itself (bdist_wheel is in setuptools >= 70.1)."""
    try:
        major, minor = (int(p) for p in importlib.metadata.version("setuptools").split(".")[:2])
    except (importlib.metadata.PackageNotFoundError, ValueError):
        return False
    return (major, minor) >= (70, 1)


@pytest.fixture(scope="session")
def wheel(tmp_path_factory) -> Path:
    """The project's wheel, built once from a copy of the source tree."""
    base = tmp_path_factory.mktemp("wheel")
    src = base / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(*NOT_BUILT))
    isolation = ["--no-build-isolation"] if _offline_build() else []
    cmd = [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", *isolation, "-w", str(base / "dist"), str(src)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=base)
    assert done.returncode == 0, done.stderr[-3000:]
    (found,) = (base / "dist").glob("*.whl")
    return found


@pytest.fixture(scope="session")
def site(wheel, tmp_path_factory) -> Path:
    """The wheel unpacked as pip would install it: a folder to put on ``sys.path``."""
    folder = tmp_path_factory.mktemp("site")
    with zipfile.ZipFile(wheel) as zf:
        zf.extractall(folder)
    return folder


def _run_from(site: Path, cwd: Path, *args: str) -> subprocess.CompletedProcess:
    """Python with only ``site`` added to its path (not this checkout), in ``cwd``."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"} | {"PYTHONPATH": str(site)}
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=300, cwd=cwd, env=env)


def _source_files(folder: Path) -> set[Path]:
    return {p for p in folder.rglob("*") if p.is_file() and "__pycache__" not in p.parts}


def test_wheel_holds_the_code_and_its_data(wheel):
    """Every file of the three packages (the modules, the built-in scenarios and the terrain and survey arrays
    they name) and every file of models/ (as costaware/models/) is in the wheel, and nothing lands outside the
    three packages and the metadata (no top-level ``models/`` in site-packages)."""
    names = set(zipfile.ZipFile(wheel).namelist())
    shipped = {p.relative_to(ROOT).as_posix() for top in PACKAGES for p in _source_files(ROOT / top)}
    shipped |= {f"costaware/{p.relative_to(ROOT).as_posix()}" for p in _source_files(ROOT / "models")}
    data = [n for n in shipped if not n.endswith(".py")]
    assert {"costaware/models/diffdrive.xml", "planner/scenarios/terrain/slope.npy"} <= set(data)
    assert len([n for n in data if n.endswith(".toml")]) == len(builtin_scenarios())
    assert shipped - names == set()
    dist_info = f"{PROJECT['name']}-{PROJECT['version']}.dist-info/"
    assert {n.split("/")[0] for n in names} == {*PACKAGES, dist_info.rstrip("/")}
    entry_points = zipfile.ZipFile(wheel).read(dist_info + "entry_points.txt").decode()
    assert "costaware = sim.app.cli:main" in entry_points


_INSTALLED_CHECK = """
import json, sys
import mujoco
import planner, sim.execution.arena as arena
from planner.model.robot import MODELS_DIR, robot_model_path
from planner.model.scenario import builtin_scenarios, load_scenario
from planner.util.distribution import version

model = mujoco.MjModel.from_xml_path(str(robot_model_path(None)))
scenarios = {name: load_scenario(name) for name in builtin_scenarios()}
print(json.dumps({
    "planner": planner.__file__,
    "robot": str(MODELS_DIR / "diffdrive.xml"),
    "accessor": str(robot_model_path(None)),
    "heavy": str(robot_model_path("heavy")),
    "nbody": model.nbody,
    "wheel_radius_m": arena.nominal_robot_params().wheel_radius_m,
    "scenarios": {name: str(sc.terrain.file) if sc.terrain else None for name, sc in scenarios.items()},
    "version": version(),
}))
"""


def test_installed_package_reads_its_data_from_any_folder(site, tmp_path):
    """Unpacked from the wheel and run from an unrelated folder, the code loads the robot model with MuJoCo and
    every built-in scenario (terrain rasters and surveys included) from the installed packages, never from
    this checkout, and reports the wheel's version."""
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    done = _run_from(site, elsewhere, "-c", _INSTALLED_CHECK)
    assert done.returncode == 0, done.stderr[-3000:]
    got = json.loads(done.stdout)
    assert Path(got["planner"]).is_relative_to(site)
    assert got["robot"] == got["accessor"] == str(site / "costaware" / "models" / "diffdrive.xml")
    assert got["heavy"] == str(site / "costaware" / "models" / "heavy.xml")
    assert got["nbody"] >= 4 and got["wheel_radius_m"] == pytest.approx(0.065)
    assert list(got["scenarios"]) == list(builtin_scenarios())
    terrains = [Path(f) for f in got["scenarios"].values() if f is not None]
    assert terrains and all(f.is_relative_to(site / "planner" / "scenarios") for f in terrains)
    assert got["version"] == PROJECT["version"]
    assert list(elsewhere.iterdir()) == []  # loading writes nothing into the current folder


def test_installed_command_answers_version_and_help(site, tmp_path):
    """``python -m costaware --version`` prints the distribution's name and version; ``--help`` the usage."""
    version = _run_from(site, tmp_path, "-m", "costaware", "--version")
    assert (version.returncode, version.stdout, version.stderr) == (0, f"costaware {PROJECT['version']}\n", "")
    helped = _run_from(site, tmp_path, "-m", "costaware", "--help")
    assert helped.returncode == 0 and helped.stdout.startswith("usage: costaware ") and "--version" in helped.stdout


def test_source_checkout_reads_the_root_models_folder():
    """In the checkout (PYTHONPATH or an editable install) the robot model is the repository's models/ file."""
    assert robot_model_path(None) == MODELS_DIR / "diffdrive.xml" == ROOT / "models" / "diffdrive.xml"
    assert BUILTIN_DIR == ROOT / "planner" / "scenarios"


def test_version_flag(capsys):
    """``costaware --version``: one line, the distribution and its version, exit code 0."""
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out == f"costaware {distribution.version()}\n"


def test_version_of_a_checkout_never_installed(monkeypatch):
    """Without installed metadata the version is the checkout's pyproject.toml's; without that, "unknown"."""

    def not_installed(name: str) -> str:
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(importlib.metadata, "version", not_installed)
    assert distribution.version() == PROJECT["version"]
    monkeypatch.setattr(distribution, "checkout_root", lambda: ROOT / "no-such-folder")
    assert distribution.version() == "unknown"


def test_package_path_of_a_zipped_package(tmp_path, monkeypatch):
    """A package imported from a zip archive: its data file is copied to a real file MuJoCo could open."""
    archive = tmp_path / "zipped.zip"
    with zipfile.ZipFile(archive, "w") as zf:
        zf.writestr("zpkg_data/__init__.py", "")
        zf.writestr("zpkg_data/robot.xml", "<mujoco/>")
    monkeypatch.syspath_prepend(str(archive))
    try:
        path = distribution.package_path("zpkg_data", "robot.xml")
        assert isinstance(path, Path) and path.is_file() and path.read_text() == "<mujoco/>"
    finally:
        sys.modules.pop("zpkg_data", None)
