"""Small scenario builders shared by the tests."""

from __future__ import annotations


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
