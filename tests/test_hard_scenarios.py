"""The ``hard`` scenario set: problems where the turning limit binds. Every scenario loads, its cost map builds,
its obstacles leave the start and the goal free, and the lattice A* reference finds a plan the objective
accepts."""

from __future__ import annotations

import numpy as np
import pytest

from planner.methods.budget import Budget
from planner.model.scenario import load_scenario, scenario_sets
from planner.planners import make_planner

HARD = scenario_sets()["hard"]


def test_the_hard_set_has_every_kind_of_problem():
    assert len(HARD) >= 8
    kinds = ("forest", "pocket", "slalom", "corridor", "maze", "behind-wall", "rotated", "terrain")
    assert all(any(kind in name for name in HARD) for kind in kinds)
    forests = [load_scenario(n) for n in HARD if "forest" in n]
    assert (
        max(len(sc.world.obstacles) for sc in forests) >= 150 and min(len(sc.world.obstacles) for sc in forests) >= 40
    )


@pytest.mark.parametrize("name", HARD)
def test_every_hard_scenario_has_a_feasible_lattice_plan(name):
    sc = load_scenario(name)
    start = np.asarray(sc.start)
    assert sc.world.is_free_xy(start[:1], start[1:2])[0]
    assert sc.world.is_free_xy(np.array([sc.goal[0]]), np.array([sc.goal[1]]))[0]
    result = make_planner("lattice-astar").plan(sc, np.random.default_rng(0), Budget(None))
    assert result.success
    m = sc.objective.plan_metrics(start, result.controls)
    assert m.feasible and m.reached_goal and m.cost == pytest.approx(result.cost, rel=1e-9)


def test_the_default_planner_leaves_a_pocket_by_the_lattice_first():
    """The start faces away from the geodesic: the coarse lattice runs first and its plan is the first."""
    sc = load_scenario("hard-pocket")
    r = make_planner("geodesic-refined", lattice_passes="coarse", deep_iterations=0).plan(sc, np.random.default_rng(0))
    assert r.success and r.feasible
    assert abs(r.stats["start_heading_gap_deg"]) > 90.0
    assert r.stats["phases"][0]["phase"] == "lattice coarse"
    assert r.stats["anytime_labels"][0] == "lattice coarse"


def test_a_start_facing_away_with_room_to_turn_tracks_the_geodesic_first():
    """hard-slalom's start faces away from the geodesic too, but the turn towards it is free: no lattice first."""
    from planner.methods.fields import cost_to_go
    from planner.methods.geodesic import descend
    from planner.planners.geodesic import start_heading_gap, turn_is_blocked

    for name, blocked in (("hard-slalom", False), ("hard-pocket", True)):
        sc = load_scenario(name)
        gap = start_heading_gap(descend(cost_to_go(sc, 0.2), sc.start[:2]), sc.start)
        assert abs(gap) > np.pi / 2
        assert turn_is_blocked(sc, gap) is blocked


def test_where_the_relaxation_is_not_drivable_the_lattices_come_before_the_deep_refinement():
    """hard-slalom's refined geodesic stays 0.8 % above the field's start value (every U-turn is wider than the
    geodesic's): the coarse lattice runs before the deep refinement, which takes the cheaper lattice plan first.
    On smooth-1 (0.3 % below it) the deep refinement follows the refinement, as before."""
    sc = load_scenario("hard-slalom")
    r = make_planner("geodesic-refined", lattice_passes="coarse", deep_iterations=20).plan(sc, np.random.default_rng(0))
    assert r.success and r.feasible and r.stats["route_doubtful"]
    order = [p["phase"] for p in r.stats["phases"]]
    assert order[:3] == ["geodesic repaired", "lattice coarse", "lattice coarse refine"]
    assert order[3:] == ["lattice coarse deep refine", "deep refine"]  # the lattice's plan is the cheaper
    smooth = make_planner("geodesic-refined", lattice_passes="none", deep_iterations=20).plan(
        load_scenario("smooth-1"), np.random.default_rng(0)
    )
    assert not smooth.stats["route_doubtful"]
    assert [p["phase"] for p in smooth.stats["phases"]] == ["geodesic", "refine", "deep refine"]


def test_on_a_large_field_the_geodesic_coarsens_and_passes_too_large_for_the_limits_are_left_out():
    """A 400 m field: the geodesic field is coarsened to field_nodes (1e6 nodes: 0.4 m), and the lattice
    passes that the scenario's limits refuse are skipped (named in the stats), not failed."""
    from scenario_helpers import scenario_dict

    from planner.model.scenario import parse_scenario

    data = scenario_dict(
        workspace={"xmin": -200.0, "xmax": 200.0, "ymin": -200.0, "ymax": 200.0},
        start={"x": -190.0, "y": -185.0, "theta": 0.7},
        goal={"x": 185.0, "y": 190.0, "radius": 1.0},
        costmap={"source": "gp-prior", "seed": 4, "length_scale2": 400.0, "site_spacing": 10.0, "resolution": 0.5},
        obstacles=[
            {"type": "circle", "x": -60.0, "y": -50.0, "radius": 12.0},
            {"type": "circle", "x": 40.0, "y": 60.0, "radius": 20.0},
        ],
        limits={"lattice_keys": 1e7, "fmm_nodes": 1e7},
    )
    sc = parse_scenario(data, "large.toml").prepare()
    planner = make_planner("geodesic-refined", deep_iterations=0)
    assert planner.field_spacing(sc) == pytest.approx(0.4)
    r = planner.plan(sc, np.random.default_rng(0))
    assert r.success and r.feasible
    assert r.stats["field_resolution_m"] == pytest.approx(0.4)
    skipped = r.stats["skipped_passes"]
    assert set(skipped) == {"coarse", "fine"}
    assert all("above the limit limits.lattice_keys" in why for why in skipped.values())
    assert [p["phase"] for p in r.stats["phases"]][:2] == ["geodesic", "refine"]
    # a 90 m scenario keeps its 0.2 m field
    assert make_planner("geodesic-refined").field_spacing(load_scenario("smooth-1")) == 0.2
