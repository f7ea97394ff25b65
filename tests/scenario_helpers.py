"""Small scenario builders shared by the tests."""

from __future__ import annotations

import math

import numpy as np

from planner.model.scenario import parse_scenario


def scenario_dict(**overrides) -> dict:
    """A valid scenario dictionary (as TOML would give) on a GP-prior map; tables can be overridden."""
    data = {
        "name": "test",
        "workspace": {"xmin": -10.0, "xmax": 10.0, "ymin": -10.0, "ymax": 10.0},
        "start": {"x": -8.0, "y": -8.0, "theta": 0.0},
        "goal": {"x": 8.0, "y": 8.0, "radius": 1.0},
        "costmap": {"source": "gp-prior", "seed": 3, "length_scale2": 5.0},
        "obstacles": [{"type": "circle", "x": 0.0, "y": 0.0, "radius": 2.0}],
    }
    for key, value in overrides.items():
        if value is None:
            data.pop(key, None)
        else:
            data[key] = value
    return data


def cut_down(builtin: str, name: str, goal: dict, start: dict | None = None):
    """A built-in scenario with another start and goal (a short trip, quick for every planner)."""
    from planner.model.scenario import load_scenario, parse_scenario

    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in load_scenario(builtin).raw.items()}
    data["name"] = name
    data["goal"] = goal
    if start is not None:
        data["start"] = start
    return parse_scenario(data, name)


def constant_scenario(
    tmp_path, value=0.3, start=(-15.0, -12.0), goal=(17.0, 14.0), theta=None, obstacles=(), half=20.0, alpha=0.1
):
    """A scenario on a constant raster map C_map = ``value`` (bilinear, not normalised), circular obstacles
    (x, y, r), the start heading towards the goal unless ``theta`` is given."""
    grid = np.full((41, 41), value) if np.isscalar(value) else value
    path = tmp_path / "constant.npy"
    np.save(path, grid)
    if theta is None:
        theta = math.atan2(goal[1] - start[1], goal[0] - start[0])
    data = {
        "name": "constant",
        "workspace": {"xmin": -half, "xmax": half, "ymin": -half, "ymax": half},
        "start": {"x": start[0], "y": start[1], "theta": theta},
        "goal": {"x": goal[0], "y": goal[1], "radius": 1.0},
        "costmap": {"source": "raster", "file": str(path), "interpolation": "bilinear", "normalize": False},
        "objective": {"alpha": alpha},
        "obstacles": [{"type": "circle", "x": x, "y": y, "radius": r} for x, y, r in obstacles],
    }
    return parse_scenario(data, "test", tmp_path)
