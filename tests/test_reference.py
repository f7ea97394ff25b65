"""The yardstick: fast-marching lower bound (planner.methods.fields) and the lattice A* reference."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scenario_helpers import constant_scenario

from planner.bounds import (
    BOUND_MAX_NODES,
    BOUND_RESOLUTIONS_M,
    bound_resolutions,
    lower_bound,
    lower_bound_estimate,
    reference_report,
)
from planner.methods.budget import Budget
from planner.methods.fields import cost_to_go
from planner.model.scenario import load_scenario
from planner.planners import make_planner, planner_names
from planner.planners.lattice import LatticeAStar, LatticeParams
from sim.app.cli import main

PAPER = [f"paper-{i}{suffix}" for suffix in ("", "-obstacles") for i in range(1, 6)]
COARSE = LatticeParams(heading_bins=32, cell_size=0.25)  # quick lattice for the small scenarios


def _exact_constant_bound(sc, value):
    d = math.hypot(sc.goal[0] - sc.start[0], sc.goal[1] - sc.start[1]) - sc.goal_radius
    return (sc.alpha + value) * d / sc.car.speed


# ---------------------------------------------------------------------------------------------- bound
def test_constant_map_bound_is_the_straight_line(tmp_path):
    sc = constant_scenario(tmp_path)
    exact = _exact_constant_bound(sc, 0.3)
    est, fields = lower_bound_estimate(sc)
    field = fields[0.05]
    assert est.rule == "converged"
    for value in (*est.values, est.chosen):
        assert value == pytest.approx(exact, rel=2e-3)
    assert field.at_xy(np.array(sc.goal[0]), np.array(sc.goal[1])) == 0.0


def test_field_is_zero_in_goal_and_finite_beside_zones(tmp_path):
    sc = constant_scenario(tmp_path, obstacles=[(0.0, 0.0, 3.0)])
    field = cost_to_go(sc, 0.1)
    gx, gy = sc.goal
    assert np.all(field.at_xy(np.array([gx, gx + 0.5]), np.array([gy, gy])) == 0.0)
    # Free points just outside the zone interpolate finite values (zone nodes are filled).
    ang = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    r = 3.0 + sc.world.zone_radius + 1e-3
    vals = field.at_xy(r * np.cos(ang), r * np.sin(ang))
    assert np.all(np.isfinite(vals))


def test_obstacle_bound_uses_first_order_richardson(tmp_path):
    sc = constant_scenario(tmp_path, obstacles=[(0.0, 0.0, 3.0)])
    est, _ = lower_bound_estimate(sc, resolutions=(0.2, 0.1))
    t1, t2 = est.values
    assert est.rule == "richardson-p1"
    assert est.chosen == pytest.approx(2 * t2 - t1)
    # The staircase mask overestimates: the values fall as the grid is refined and stay above the
    # straight line, which the obstacle blocks.
    assert est.check_value >= t1 >= t2 > _exact_constant_bound(sc, 0.3)
    with pytest.raises(ValueError, match="resolutions"):
        lower_bound_estimate(sc, resolutions=(0.1, 0.2))


def test_lower_bound_rejects_non_positive_running_cost(tmp_path):
    sc = constant_scenario(tmp_path, value=0.0, alpha=0.0)
    with pytest.raises(ValueError, match="positive"):
        lower_bound(sc, 0.2)


# ---------------------------------------------------------------------------------------------- lattice
def _check_plan(sc, result):
    obj = sc.objective
    assert result.success and result.feasible
    ev = obj.evaluate(np.array(sc.start), result.controls[None, :])
    assert bool(ev.feasible[0])
    assert float(ev.cost[0]) == pytest.approx(result.cost, rel=1e-12)
    # The plan ends at the first state inside the goal disk.
    inside = ev.goal_distance[0] < sc.goal_radius
    assert inside[-1] and not inside[:-1].any()
    assert np.max(np.abs(result.controls)) <= sc.car.max_turn_rate
    # The search's own J (precomputed primitive shapes) is the objective's J, up to round-off.
    assert result.stats["search_cost"] == pytest.approx(result.cost, rel=1e-9)


def test_constant_map_lattice_within_one_percent(tmp_path):
    sc = constant_scenario(tmp_path)
    result = LatticeAStar(COARSE).plan(sc, np.random.default_rng(0), Budget(None))
    _check_plan(sc, result)
    exact = _exact_constant_bound(sc, 0.3)
    assert exact <= result.cost <= 1.01 * exact


def test_lattice_around_obstacle_is_feasible_and_bounded(tmp_path):
    sc = constant_scenario(tmp_path, obstacles=[(0.0, 0.0, 3.0), (8.0, 9.0, 2.0)], theta=-2.0)
    result = make_planner("lattice-astar", heading_bins=32, cell_size=0.25).plan(
        sc, np.random.default_rng(0), Budget(None)
    )
    _check_plan(sc, result)
    est, _ = lower_bound_estimate(sc, resolutions=(0.2, 0.1))
    assert est.chosen <= min(est.values) <= result.cost
    assert result.cost <= 1.10 * est.chosen  # the forced initial turn (2.7 rad) costs about 6 %


def _pursuit_plan(sc, rng, prefix=30, gain=2.0, max_steps=2000):
    """A random plan: ``prefix`` random turn rates, then pure pursuit of the goal until inside it."""
    car = sc.car
    u_max = car.max_turn_rate
    u = list(rng.uniform(-u_max, u_max, prefix))
    state = car.rollout(np.array(sc.start), np.array(u))[0, -1]
    for _ in range(max_steps):
        if math.hypot(state[0] - sc.goal[0], state[1] - sc.goal[1]) < sc.goal_radius:
            break
        bearing = math.atan2(sc.goal[1] - state[1], sc.goal[0] - state[0])
        err = (bearing - state[2] + math.pi) % (2 * math.pi) - math.pi
        uk = float(np.clip(gain * err, -u_max, u_max))
        u.append(uk)
        state = car.rollout(state, np.array([uk]))[0, -1]
    return np.array(u)


def test_random_feasible_plans_are_above_the_bound(tmp_path):
    rng = np.random.default_rng(3)
    raster = rng.uniform(0.0, 1.0, (41, 41))  # a rugged map: 1 m between independent nodes
    sc = constant_scenario(tmp_path, value=raster)
    est, _ = lower_bound_estimate(sc)
    obj = sc.objective
    costs = []
    for _ in range(10):
        u = _pursuit_plan(sc, rng)
        m = obj.plan_metrics(np.array(sc.start), u)
        if m.feasible and m.reached_goal:
            costs.append(m.cost)
    assert len(costs) >= 5
    assert est.chosen <= min(costs)
    ref = LatticeAStar(COARSE).plan(sc, np.random.default_rng(0))
    _check_plan(sc, ref)
    assert est.chosen <= ref.cost <= min(costs)
    # Features 1 m apart are finer than the 1.28 m turning radius: the car cannot follow the unconstrained
    # geodesic, so here the gap (~3 %) is real, not discretisation.
    assert ref.cost <= 1.05 * est.chosen


def test_lattice_is_deterministic_and_registered(tmp_path):
    assert "lattice-astar" in planner_names()
    sc = constant_scenario(tmp_path, obstacles=[(0.0, 0.0, 3.0)])
    a = LatticeAStar(COARSE).plan(sc, np.random.default_rng(0))
    b = LatticeAStar(COARSE).plan(sc, np.random.default_rng(5))
    assert np.array_equal(a.controls, b.controls) and a.cost == b.cost
    assert a.params["heading_bins"] == 32
    with pytest.raises(ValueError, match="heading_bins"):
        LatticeParams(heading_bins=2)
    with pytest.raises(ValueError, match="durations"):
        LatticeParams(durations=(0,))


def test_lattice_budget_expired_returns_unsuccessful(tmp_path):
    sc = constant_scenario(tmp_path)
    result = LatticeAStar(COARSE).plan(sc, np.random.default_rng(0), Budget(0.0))
    assert not result.success
    assert result.stats["status"] == "budget expired"


def test_free_start_heading_diagnostic(tmp_path):
    # Start facing away from the goal: the heading-free lattice avoids the U-turn, so it is cheaper.
    sc = constant_scenario(tmp_path, theta=math.atan2(-26.0, -32.0))
    planner = LatticeAStar(COARSE)
    field = cost_to_go(sc, COARSE.heuristic_resolution)
    u_fixed, _ = planner.search(sc, field)
    u_free, st = planner.search(sc, field, free_start_heading=True)
    j_fixed = sc.objective.plan_metrics(np.array(sc.start), u_fixed).cost
    start_free = np.array([sc.start[0], sc.start[1], st["start_heading"]])
    j_free = sc.objective.plan_metrics(start_free, u_free).cost
    exact = _exact_constant_bound(sc, 0.3)
    assert exact <= j_free <= 1.01 * exact < j_fixed


def test_reference_report_is_json_ready(tmp_path):
    sc = constant_scenario(tmp_path, obstacles=[(0.0, 0.0, 3.0)])
    quiet = reference_report(sc, quiet=True, lattice_params=COARSE, resolutions=(0.2, 0.1))
    full = reference_report(sc, quiet=False, lattice_params=COARSE, resolutions=(0.2, 0.1), diagnose_heading=False)
    json.dumps(quiet)
    json.dumps(full)
    lb = quiet["lower_bound"]
    assert len(lb["values"]) == 2 and lb["rule"] == "richardson-p1"
    ref = quiet["reference"]
    assert ref["success"] and ref["feasible"]
    assert quiet["gap_percent"] == pytest.approx(100 * (ref["cost"] - lb["chosen"]) / lb["chosen"])
    assert quiet["heading_free"]["cost"] > 0
    assert "controls" not in ref and len(full["reference"]["controls"]) == round(ref["duration_s"] / 0.1)


# ---------------------------------------------------------------------------------------------- paper maps
@pytest.mark.slow
@pytest.mark.parametrize("name", PAPER)
def test_paper_bound_below_reference_and_planners(name):
    sc = load_scenario(name)
    est, _ = lower_bound_estimate(sc)
    ref = LatticeAStar().plan(sc, np.random.default_rng(0), Budget(None))
    _check_plan(sc, ref)
    assert est.chosen <= ref.cost <= 1.01 * est.chosen
    for other in planner_names():
        # the OMPL peers' refined twins refine as ce-rrt-refined does, which is checked here; their runs
        # would add minutes to the suite
        if other == "lattice-astar" or (other.startswith("ompl-") and other.endswith("-refined")):
            continue
        res = make_planner(other).plan(sc, np.random.default_rng(0), Budget(5.0))
        if res.success:  # the estimate is known to its change between the two grids (~7e-5 on paper-1, -2);
            # the anytime planners come within 1e-5 of it (ce-rrt-informed on paper-2 measured 6e-6 above)
            assert est.chosen * (1 - est.relative_change) <= res.cost, other


def test_refinement_gradient_and_acceptance(tmp_path):
    from planner.methods.refine import PenalisedObjective, RefineParams, refine_controls

    def _penalised(u, sc, w_zone, w_goal, margin):
        fun = PenalisedObjective(sc, "grid", w_zone, w_goal, margin, 0.1 * margin)
        value, grad, _ = fun.value_and_grad(np.asarray(u, dtype=float), 1.0)
        return value, grad

    sc = constant_scenario(
        tmp_path, value=np.random.default_rng(4).uniform(0, 1, (41, 41)), obstacles=[(0.0, 0.0, 3.0)]
    )
    u = np.random.default_rng(0).uniform(-0.5, 0.5, 40)
    value, grad = _penalised(u, sc, 0.0, 0.0, 0.005)
    assert value == pytest.approx(sc.objective.plan_metrics(np.array(sc.start), u).cost, rel=1e-12)
    for w_zone, w_goal in ((0.0, 0.0), (1e4, 1e3)):
        _, grad = _penalised(u, sc, w_zone, w_goal, 0.005)
        for i in (0, 17, 39):
            e = np.zeros_like(u)
            e[i] = 1e-6
            fd = (
                _penalised(u + e, sc, w_zone, w_goal, 0.005)[0] - _penalised(u - e, sc, w_zone, w_goal, 0.005)[0]
            ) / 2e-6
            assert grad[i] == pytest.approx(fd, rel=1e-4, abs=1e-6)
    ref = LatticeAStar(COARSE).plan(sc, np.random.default_rng(0))
    out = refine_controls(sc, ref.controls, None, RefineParams(iterations=50))
    if out.improved:
        m = sc.objective.plan_metrics(np.array(sc.start), out.controls)
        assert m.feasible and m.reached_goal and m.cost < ref.cost
    refined = make_planner(
        "lattice-astar-refined",
        heading_bins=32,
        cell_size=0.25,
        heuristic_resolution=0.1,
        refine_iterations=50,
        fine_pass=False,
    )
    res = refined.plan(sc, np.random.default_rng(0))
    assert res.success and res.cost <= ref.cost
    assert res.stats["unrefined_cost"] == pytest.approx(ref.cost)


def test_bound_resolutions_fit_the_field():
    """Every 90 m field keeps the default (0.1, 0.05) m; a 1 km field doubles them until the fine grid fits."""
    assert bound_resolutions((-45.0, 45.0, -45.0, 45.0)) == BOUND_RESOLUTIONS_M
    assert bound_resolutions((-500.0, 500.0, -500.0, 500.0)) == (0.4, 0.2)
    coarse, fine = bound_resolutions((0.0, 3000.0, 0.0, 2000.0))
    assert coarse == 2 * fine and (3000 / fine + 1) * (2000 / fine + 1) <= BOUND_MAX_NODES
    assert lower_bound_estimate.__defaults__[0] is None  # the default follows the field


@pytest.mark.parametrize("name", ["paper-1", "paper-2-obstacles", "hard-maze"])
def test_coarse_bound_within_its_stated_error(name):
    """The estimate at the (0.4, 0.2) m a 1 km field gets, on 90 m fields: within its own stated error of the
    default (0.1, 0.05) m estimate (measured: 0.0014 of 0.0145, 0.008 of 0.199, 0.140 of 0.308)."""
    sc = load_scenario(name)
    fine = lower_bound_estimate(sc, check=False)[0]
    coarse = lower_bound_estimate(sc, (0.4, 0.2), check=False)[0]
    assert coarse.error > 0
    assert abs(coarse.chosen - fine.chosen) <= coarse.error


def test_reference_without_the_lattice(capsys):
    """``--no-lattice`` reports the bound alone; a lattice too large for the limits names the flag."""
    assert main(["reference", "paper-1", "--no-heading", "--no-lattice", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["reference"] is None and rep["gap_percent"] is None and rep["heading_free"] is None
    assert rep["lower_bound"]["chosen"] > 0 and rep["lower_bound"]["error"] > 0
    assert main(["reference", "field-survey", "--no-heading"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "limits.lattice_keys" in err and "--no-lattice" in err
