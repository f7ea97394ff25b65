"""What pyproject.toml cannot say: the repository's root ``models/`` folder (the robot's MJCF) ships in the
wheel as the data package ``costaware.models``; every other package is found under its own folder."""

from setuptools import find_namespace_packages, setup

setup(
    packages=[*find_namespace_packages(include=["planner*", "sim*", "costaware*"]), "costaware.models"],
    package_dir={"costaware.models": "models"},
)
