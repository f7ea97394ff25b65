"""The costaware distribution as installed: its version, and the files it ships beside the code (the robot
model, the built-in scenarios and their terrain data), found through :mod:`importlib.resources` so that a
wheel or ``pip install .`` reads them from the installed packages, whatever the current folder.

A source checkout (an editable install, or ``PYTHONPATH`` pointing at it) reads the same files where they
sit in the repository.
"""

from __future__ import annotations

import atexit
import contextlib
import importlib.metadata
import tomllib
from importlib.resources import as_file, files
from pathlib import Path

__all__ = ["DISTRIBUTION", "checkout_root", "package_path", "version"]

DISTRIBUTION = "costaware"

_EXTRACTED = contextlib.ExitStack()  # package data copied to temporary files, removed when the process exits
atexit.register(_EXTRACTED.close)


def package_path(package: str, *parts: str) -> Path:
    """The file-system path of ``parts`` inside ``package`` (importlib.resources), existing or not.

    For a package on the file system (a wheel, ``pip install .``, an editable install, a checkout) this is
    the file itself. For one imported from elsewhere (a zip archive) the file is copied to a temporary file
    that lives as long as the process (a folder too on Python >= 3.12; a missing one raises
    FileNotFoundError)."""
    resource = files(package).joinpath(*parts)
    if isinstance(resource, Path):
        return resource
    return _EXTRACTED.enter_context(as_file(resource))


def checkout_root() -> Path:
    """The repository folder holding the imported ``planner`` package (meaningful in a source checkout only:
    in an installed distribution it is site-packages)."""
    return package_path("planner").parent


def version() -> str:
    """The distribution's version: the installed metadata's, else (a checkout on ``PYTHONPATH`` that was
    never installed) the ``[project] version`` of the checkout's pyproject.toml, else ``"unknown"``."""
    try:
        return importlib.metadata.version(DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError:
        pass
    try:
        with open(checkout_root() / "pyproject.toml", "rb") as fh:
            project = tomllib.load(fh).get("project", {})
        if project.get("name") == DISTRIBUTION and isinstance(project.get("version"), str):
            return project["version"]
    except (OSError, tomllib.TOMLDecodeError):
        pass
    return "unknown"
