"""docs/recording.md against a written recording: every entity the page documents is logged, with the
archetypes and on the timelines it says, and every logged entity is documented.

The run is small and synthetic (a 20 m x 20 m scenario with both kinds of obstacle, a straight plan with a
made-up tree, CE samples, a protocol and a reference; full-resolution map tiles, which only maps displayed
coarser than 1 m get, forced by a threshold of 0 m), so that one file holds every entity the format has.
The file is read back with Rerun's reader (sim.recording.logs), as users read it.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest
from recording_helpers import three_run_protocol
from scenario_helpers import scenario_dict

from planner.model.result import Tree, result_from_controls
from planner.model.scenario import parse_scenario
from sim.execution.execute import execute
from sim.recording import logs, scene
from sim.recording.record import write_recording

SPEC = Path(__file__).resolve().parents[1] / "docs" / "recording.md"
TIMELINES = {"plan_step", "plan_time", "sim_time"}


def documented() -> dict[str, dict]:
    """{entity path: {"pattern", "archetypes", "timelines"}} from the page's entity tables (rows whose first
    cell is a path in backticks; ``<name>`` in a path stands for one path element)."""
    rows = {}
    # a single run's recording; the ensemble recording's own entities (their section, last on the page) are
    # checked by tests/test_validate.py on an ensemble recording
    for line in SPEC.read_text().split("\n## The ensemble recording")[0].splitlines():
        m = re.match(r"\|\s*`(/[^`]*)`\s*\|([^|]*)\|([^|]*)\|", line)
        if m:
            path, archetypes, timelines = m.groups()
            rows[path] = {
                "pattern": re.compile("^" + re.sub(r"<[^>]+>", "[^/]+", re.escape(path)) + "$"),
                "archetypes": {a.strip() for a in archetypes.split(",")},
                "timelines": {t.strip() for t in timelines.split(",")} - {"static"},
            }
    return rows


@pytest.fixture(scope="module")
def entities(tmp_path_factory) -> dict[str, dict]:
    obstacles = [
        {"type": "circle", "x": 5.0, "y": 5.0, "radius": 1.5},
        {"type": "rectangle", "x": -5.0, "y": 5.0, "width": 3.0, "height": 2.0, "angle": 0.3},
    ]
    sc = parse_scenario(scenario_dict(goal={"x": 0.0, "y": -8.0, "radius": 1.0}, obstacles=obstacles), "spec")
    u = np.zeros(int(round(8.0 / (sc.car.speed * sc.car.ts))))  # straight along +x from (-8, -8) to the goal
    plan = result_from_controls("spec-planner", {}, sc, u, stats={})
    rng = np.random.default_rng(0)
    nodes = rng.uniform(-8.0, 8.0, (6, 3))
    plan.tree = Tree(nodes, np.array([-1, 0, 0, 1, 2, 3]), [np.linspace(nodes[0], n, 4) for n in nodes])
    plan.extras = {"ce_samples": [{"step": 2, "samples": rng.normal(size=(5, 9, 2)), "elites": np.zeros((2, 9, 2))}]}
    rc = sc.objective.running_cost
    sim = execute(sc.world, rc, sc.start, u, sc.car.ts, sc.car.speed, goal=sc.goal, goal_radius=sc.goal_radius)
    summary = {"scenario": sc.name, "success": bool(sim.reached_goal), "J_sim": sim.cost, "tracking": {"rms": 0.0}}
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(scene, "DETAIL_ABOVE_M", 0.0)
        out = write_recording(
            tmp_path_factory.mktemp("spec") / "spec.rrd",
            sc,
            plan=plan,
            protocol=three_run_protocol(plan),
            sim=sim,
            summary=summary,
            params={"planner": "spec-planner", "seed": 1},
            reference=dataclasses.replace(plan, planner="lattice"),
        )
    return {e["entity"]: e for e in logs.show_recording(out)["entities"]}


def _archetypes(components: list[str]) -> set[str]:
    """Archetype names of an entity's components (``Points3D:positions``); AnyValues fields have none."""
    return {c.split(":")[0] if ":" in c else "AnyValues" for c in components}


def test_the_page_documents_entities():
    rows = documented()
    assert len(rows) > 40 and "/world/plan/path" in rows and "/world/reference/<name>/path" in rows
    for path, row in rows.items():
        assert row["timelines"] <= TIMELINES, path


def test_every_documented_entity_is_logged(entities):
    missing = [p for p, row in documented().items() if not any(row["pattern"].match(e) for e in entities)]
    assert not missing, f"documented in {SPEC.name}, not in the recording: {missing}"


def test_every_logged_entity_is_documented_as_logged(entities):
    rows = documented()
    undocumented = [e for e in entities if not any(row["pattern"].match(e) for row in rows.values())]
    assert not undocumented, f"in the recording, not documented in {SPEC.name}: {undocumented}"
    for name, e in entities.items():
        row = next(row for row in rows.values() if row["pattern"].match(name))
        assert set(e["timelines"]) == row["timelines"], (name, sorted(e["timelines"]))
        assert e["static"] or row["timelines"], name  # documented static: logged static
        assert _archetypes(e["components"]) == row["archetypes"], (name, sorted(_archetypes(e["components"])))
