"""The heading-aware reference (planner.methods.hjb, planner.heading): the HJB value of the Dubins car against
closed-form Dubins paths, the compiled sweep against its numpy reference, and feedback plans checked by the
objective."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scenario_helpers import constant_scenario

from planner.heading import _grids, extrapolate, feedback_plan, heading_reference, heading_value
from planner.methods.hjb import bellman_reference, build_scheme, solve_heading_value
from sim.app.cli import main

VALUE = 0.3  # the constant map's cost (per s)


def dubins_to_disk(sc) -> float:
    """Least J of the Dubins car from the start pose to the goal disk on a constant map, no obstacles:
    a turn at the minimum radius onto the line through the goal's centre, then straight to the disk (the
    shortest path to a point with a free final heading is CS; to a disk it stops at the circle)."""
    x, y, th = sc.start
    gx, gy = sc.goal
    rad = sc.car.turn_radius
    best = math.inf
    phis = np.linspace(0.0, 2 * math.pi, 400_001)
    for sgn in (1.0, -1.0):
        px = x + sgn * rad * (np.sin(th + sgn * phis) - math.sin(th))
        py = y - sgn * rad * (np.cos(th + sgn * phis) - math.cos(th))
        miss = np.abs((th + sgn * phis - np.arctan2(gy - py, gx - px) + math.pi) % (2 * math.pi) - math.pi)
        far = np.hypot(gx - px, gy - py) > rad  # the tangent exists
        i = int(np.argmin(np.where(far, miss, np.inf)))
        best = min(best, rad * phis[i] + math.hypot(gx - px[i], gy - py[i]) - sc.goal_radius)
    return (sc.alpha + VALUE) * best / sc.car.speed


@pytest.fixture(scope="module")
def facing(tmp_path_factory):
    """A 24 m constant field, the start facing the goal."""
    return constant_scenario(tmp_path_factory.mktemp("facing"), start=(-9.0, -7.0), goal=(9.0, 6.0), half=12.0)


@pytest.fixture(scope="module")
def away(tmp_path_factory):
    """The same field, the start facing away from the goal: the path begins with a turn-around."""
    start, goal = (-5.0, -3.0), (8.0, 5.0)
    theta = math.atan2(goal[1] - start[1], goal[0] - start[0]) + math.pi * 0.9
    return constant_scenario(tmp_path_factory.mktemp("away"), start=start, goal=goal, theta=theta, half=12.0)


@pytest.mark.parametrize("case", ["facing", "away"])
def test_value_converges_to_the_dubins_path(case, request):
    """V(start) on 0.2 and 0.1 m grids is within 0.5 % and 0.15 % of the closed-form Dubins cost, and the
    feedback plan is feasible, reaches the goal and costs at least the
    optimum (it is a plan) and at most one period's cost above the finest value."""
    sc = request.getfixturevalue(case)
    exact = dubins_to_disk(sc)
    errors = []
    for h in (0.2, 0.1):
        val = heading_value(sc, h)
        assert val.converged
        errors.append(abs(float(val.at(*sc.start)[0]) - exact) / exact)
    assert errors[0] < 5e-3 and errors[1] < 1.5e-3
    u = feedback_plan(sc, val)
    assert u is not None
    m = sc.objective.plan_metrics(np.asarray(sc.start), u)
    assert m.feasible and m.reached_goal
    period = (sc.alpha + VALUE) * sc.car.ts
    assert exact - 1e-9 <= m.cost <= float(val.at(*sc.start)[0]) + period + 2e-3 * exact


def test_the_compiled_sweep_reaches_the_numpy_schemes_fixed_point(tmp_path):
    """At the solver's converged values the numpy Bellman update (Jacobi) changes nothing, and numpy's own
    Jacobi iteration reaches the same values: both compute the same scheme, obstacles, border, viable set
    and goal entry included."""
    sc = constant_scenario(tmp_path, start=(-6.0, -4.0), goal=(6.0, 4.0), half=8.0, obstacles=[(0.0, 0.0, 1.0)])
    h = 0.2
    cost, clearance, extent = _grids(sc, h)
    args = (cost, clearance, extent, h, sc.car.speed, sc.car.max_turn_rate, tuple(sc.goal), sc.goal_radius)
    val = solve_heading_value(*args, tolerance=0.0)
    assert val.converged
    again = bellman_reference(val.values, build_scheme(*args), val.viable)
    finite = np.isfinite(val.values)
    assert np.array_equal(finite, np.isfinite(again))
    assert finite.mean() > 0.5
    np.testing.assert_allclose(again[finite], val.values[finite], rtol=1e-12, atol=1e-12)
    # and numpy's own Jacobi iteration from the start (+inf, 0 in the goal) reaches the same values
    h = 0.4
    cost, clearance, extent = _grids(sc, h)
    args = (cost, clearance, extent, h, sc.car.speed, sc.car.max_turn_rate, tuple(sc.goal), sc.goal_radius)
    scheme = build_scheme(*args)
    solved = solve_heading_value(*args, tolerance=0.0)
    v = np.full((scheme.n_theta, *cost.shape), np.inf)
    v[:, scheme.goal_mask] = 0.0
    for _ in range(1000):
        nxt = bellman_reference(v, scheme, solved.viable)
        if np.array_equal(nxt, v):
            break
        v = nxt
    compiled = solved.values
    assert np.array_equal(np.isfinite(v), np.isfinite(compiled))
    np.testing.assert_allclose(v[np.isfinite(v)], compiled[np.isfinite(v)], rtol=1e-9)


def test_two_solves_agree_bit_for_bit(facing):
    a, b = heading_value(facing, 0.2), heading_value(facing, 0.2)
    assert np.array_equal(a.values, b.values) and a.sweeps == b.sweeps


def test_obstacle_value_lies_between_the_bound_and_the_plan(tmp_path):
    """With an obstacle in the way, the finest V(start) is at least the heading-free bound (less both
    schemes' resolution errors, 0.5 %) and at most the feedback plan's J, which the objective checks and
    which is within 2 % of the bound."""
    from planner.bounds import lower_bound_estimate

    sc = constant_scenario(tmp_path, start=(-8.0, 0.5), goal=(8.0, 0.0), half=11.0, obstacles=[(0.0, 0.0, 2.0)])
    ref = heading_reference(sc, (0.2, 0.1))
    est, _ = lower_bound_estimate(sc)
    assert ref.plan_feasible and ref.plan_controls is not None
    m = sc.objective.plan_metrics(np.asarray(sc.start), ref.plan_controls)
    assert m.feasible and m.reached_goal and m.cost == pytest.approx(ref.plan_cost)
    assert est.chosen * (1 - 5e-3) <= ref.values[-1] <= ref.plan_cost <= est.chosen * 1.02


def test_extrapolation():
    # exact first-order sequence: the limit is recovered and the order observed
    vals = (10.0 + 0.4, 10.0 + 0.2, 10.0 + 0.1)
    limit, error, order = extrapolate(vals)
    assert limit == pytest.approx(10.0) and error == pytest.approx(0.1) and order == pytest.approx(1.0)
    # not monotone: the finest value, the last change its error
    limit, error, order = extrapolate((10.0, 10.2, 10.1))
    assert order is None and limit == 10.1 and error == pytest.approx(0.1)
    assert extrapolate((10.2, 10.1)) == (10.1, pytest.approx(0.1), None)


def test_reference_cli_reports_both_references(tmp_path, capsys):
    sc_path = tmp_path / "small.toml"
    sc_path.write_text(
        "\n".join(
            [
                'name = "small"',
                "[workspace]",
                "xmin = -8.0",
                "xmax = 8.0",
                "ymin = -8.0",
                "ymax = 8.0",
                "[start]",
                "x = -6.0",
                "y = -5.0",
                "theta = 3.0",
                "[goal]",
                "x = 6.0",
                "y = 5.0",
                "radius = 1.0",
                "[costmap]",
                'source = "gp-prior"',
                "length_scale2 = 5.0",
                "seed = 3",
                "[[obstacles]]",
                'type = "circle"',
                "x = 0.0",
                "y = 0.0",
                "radius = 1.5",
            ]
        )
    )
    assert main(["reference", str(sc_path), "--heading", "0.4,0.2", "--json", "--quiet"]) == 0
    rep = json.loads(capsys.readouterr().out)
    hd, lb = rep["heading_aware"], rep["lower_bound"]
    assert lb["kind"] == "estimate" and lb["error"] >= 0
    assert hd["resolutions_m"] == [0.4, 0.2] and len(hd["values"]) == 2 and hd["plan_feasible"]
    assert abs(hd["values"][-1] / hd["plan_cost"] - 1) < 0.02  # coarse grids: V may lie on either side
    assert main(["reference", str(sc_path), "--heading", "0.4", "--json", "--quiet"]) == 0  # one grid: strict JSON
    one = json.loads(capsys.readouterr().out, parse_constant=lambda c: pytest.fail(f"not JSON: {c}"))
    assert one["heading_aware"]["error"] is None
    assert main(["reference", str(sc_path), "--heading", "0.2,0.4"]) == 2
    assert "--heading" in capsys.readouterr().err
