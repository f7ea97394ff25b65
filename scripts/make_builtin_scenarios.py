"""Regenerate the built-in scenario TOML files (planner/scenarios/{paper,smooth}/).

Run once by hand; the TOML files are the source of truth and are committed. Obstacle layouts are drawn
with a fixed seed in a band around the start-goal segment, so the direct route is blocked, and kept at
least one zone diameter plus 2 m apart so that passages between obstacles exist.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parents[1] / "planner" / "scenarios"
ZONE = 1.5
PAPER_ENDS = [
    ((-40, -40, math.pi / 4), (40, 40)),
    ((-40, 40, -math.pi / 4), (40, -40)),
    ((-40, -5, 0.0), (40, 5)),
    ((-10, -40, math.pi / 2), (10, 40)),
    ((40, -40, 3 * math.pi / 4), (-40, 40)),
]
SMOOTH_ENDS = [((-40, -40, math.pi / 4), (40, 40)), ((-40, 0, 0.0), (40, 0)), ((-35, 35, -math.pi / 4), (35, -35))]


def layout(rng, start, goal, n, rectangles):
    s, g = np.array(start[:2], float), np.array(goal[:2], float)
    axis = (g - s) / np.linalg.norm(g - s)
    normal = np.array([-axis[1], axis[0]])
    length = np.linalg.norm(g - s)
    obs = []
    tries = 0
    while len(obs) < n and tries < 10000:
        tries += 1
        c = s + axis * rng.uniform(0.2, 0.8) * length + normal * rng.uniform(-18, 18)
        rect = rectangles and rng.random() < 0.4
        if rect:
            w, h = rng.uniform(6, 16), rng.uniform(3, 8)
            reach = math.hypot(w, h) / 2
            ob = {
                "type": "rectangle",
                "x": round(float(c[0]), 2),
                "y": round(float(c[1]), 2),
                "width": round(float(w), 2),
                "height": round(float(h), 2),
                "angle": round(float(rng.uniform(0, math.pi)), 3),
            }
        else:
            reach = rng.uniform(3.5, 8)
            ob = {
                "type": "circle",
                "x": round(float(c[0]), 2),
                "y": round(float(c[1]), 2),
                "radius": round(float(reach), 2),
            }
        if np.any(np.abs(c) > 45 - reach - 2 * ZONE - 1):
            continue
        if min(np.linalg.norm(c - s), np.linalg.norm(c - g)) < reach + ZONE + 6:
            continue
        if any(np.linalg.norm(c - np.array([o["x"], o["y"]])) < reach + o["_reach"] + 2 * ZONE + 2 for o in obs):
            continue
        ob["_reach"] = reach
        obs.append(ob)
    return obs


def write(path, name, description, start, goal, cm, obstacles):
    lines = [
        f'name = "{name}"',
        f'description = "{description}"',
        "",
        "[workspace]",
        "xmin = -45.0",
        "xmax = 45.0",
        "ymin = -45.0",
        "ymax = 45.0",
        "",
        "[start]",
        f"x = {float(start[0])}",
        f"y = {float(start[1])}",
        f"theta = {round(start[2], 6)}",
        "",
        "[goal]",
        f"x = {float(goal[0])}",
        f"y = {float(goal[1])}",
        "radius = 1.0",
        "",
        "[objective]",
        "alpha = 0.1",
        "beta = 1.0",
        "phi_weight = 0.0",
        "",
        "[robot]",
        "speed = 2.0",
        f"max_turn_rate = {math.pi / 2 - 0.01!r}",
        "ts = 0.1",
        "",
        "[zone]",
        f"radius = {ZONE}",
        "nu = 5.0",
        "",
        "[costmap]",
        'source = "gp-prior"',
        "sigma_f2 = 1.0",
        f"length_scale2 = {cm['l2']}",
        "noise_var = 0.0001",
        f"seed = {cm['seed']}",
        "site_spacing = 1.0",
        "resolution = 0.1",
        "",
        "[planner]",
        "deadline_s = 10.0",
        "",
    ]
    for o in obstacles:
        lines.append("[[obstacles]]")
        lines += [
            f"{k} = {v!r}" if not isinstance(v, str) else f'{k} = "{v}"' for k, v in o.items() if not k.startswith("_")
        ]
        lines.append("")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines))


def main() -> None:
    for k, (start, goal) in enumerate(PAPER_ENDS, start=1):
        cm = {"l2": 5.0, "seed": 100 + k}
        desc = f"Paper map {k}: GP prior draw, sigma_f^2 = 1, sigma_l^2 = 5 m^2 (Suh & Oh Sec. IV-D)"
        write(OUT / "paper" / f"paper-{k}.toml", f"paper-{k}", desc + ", no obstacles", start, goal, cm, [])
        obs = layout(np.random.default_rng(200 + k), start, goal, 7, rectangles=k % 2 == 0)
        write(
            OUT / "paper" / f"paper-{k}-obstacles.toml",
            f"paper-{k}-obstacles",
            desc + f", {len(obs)} obstacles",
            start,
            goal,
            cm,
            obs,
        )
    for k, (start, goal) in enumerate(SMOOTH_ENDS, start=1):
        cm = {"l2": 64.0, "seed": 300 + k}
        obs = layout(np.random.default_rng(400 + k), start, goal, 5, rectangles=False)
        write(
            OUT / "smooth" / f"smooth-{k}.toml",
            f"smooth-{k}",
            f"Smooth map {k}: GP prior draw, sigma_l = 8 m, {len(obs)} circular obstacles",
            start,
            goal,
            cm,
            obs,
        )


if __name__ == "__main__":
    main()
