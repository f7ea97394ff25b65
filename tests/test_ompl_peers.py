"""OMPL peers: a contract over every registered peer (the ``peers`` extra), the watchdog, the heuristic's
admissibility, and the claim behind the anytime benchmark's shortcut (the solution at t does not depend on
the total budget). Skipped without ompl, except the import test."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import numpy as np
import pytest
from scenario_helpers import cut_down

from planner.planners import Budget, make_planner, planner_names
from planner.planners.ompl.peer import OMPL_AVAILABLE, OMPL_PLANNERS, OmplParams, OmplPeer

needs_ompl = pytest.mark.skipif(not OMPL_AVAILABLE, reason="ompl not installed (the peers extra: ompl==2.0.1)")
PEERS = sorted(OMPL_PLANNERS)


@pytest.fixture(scope="module")
def small():
    """paper-1-obstacles cut down to a 29 m trip next to an obstacle (as in the planner contract)."""
    sc = cut_down(
        "paper-1-obstacles",
        "small",
        {"x": -15.0, "y": -25.0, "radius": 1.0},
        {"x": -40.0, "y": -40.0, "theta": 0.785398},
    )
    if OMPL_AVAILABLE:
        OmplPeer.warm_up(sc)
    return sc


def _gone(pid: int, wait_s: float = 5.0) -> bool:
    """True once no process has this pid (the forkserver reaps its children)."""
    end = time.monotonic() + wait_s
    while time.monotonic() < end:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.05)
    return False


def test_module_imports_without_ompl():
    code = (
        "import sys; sys.modules['ompl'] = None\n"
        "import planner.planners as pp\n"
        "from planner.planners.ompl import peer as ompl_peer\n"
        "assert not ompl_peer.OMPL_AVAILABLE\n"
        "assert not [n for n in pp.planner_names() if n.startswith('ompl-')]\n"
        "pp.make_planner('ce-rrt')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr


def test_registered_names_follow_ompl_classes():
    from planner.planners.ompl.convert import PLANNERS

    assert PEERS == sorted(f"ompl-{cls.lower()}" for cls, _ in PLANNERS.values())
    if OMPL_AVAILABLE:
        assert set(PEERS) <= set(planner_names())


@needs_ompl
def test_wheel_has_the_registered_planners_and_lacks_the_documented_ones():
    from ompl import control as oc
    from ompl import geometric as og

    from planner.planners.ompl.convert import PLANNERS

    assert all(hasattr(og, cls) for cls, _ in PLANNERS.values())
    for missing in (
        "AITstar",
        "EITstar",
        "ABITstar",
        "BLITstar",
        "TRRT",
        "LBTRRT",
        "RRTsharp",
        "RRTXstatic",
        "CForest",
        "LazyPRMstar",
        "SST",
    ):
        assert not hasattr(og, missing), missing
    with pytest.raises(TypeError, match="constructor"):
        oc.SST(None)


@needs_ompl
@pytest.mark.parametrize("name", PEERS)
def test_peer_contract(name, small):
    """A budgeted run: feasible, scored by our objective, a best-so-far curve, its child process gone."""
    budget = 2.0
    r = make_planner(name).plan(small, np.random.default_rng(0), Budget(budget))
    assert r.feasible, r.stats
    m = small.objective.plan_metrics(np.array(small.start), r.controls)  # our evaluator, not OMPL's numbers
    assert r.cost == pytest.approx(m.cost, rel=1e-12) and r.success == (
        m.feasible and m.reached_goal and len(r.controls) > 0
    )
    assert _gone(r.stats["child_pid"])
    curve = r.stats["anytime"]
    assert all(t2 >= t1 and j2 < j1 for (t1, j1), (t2, j2) in zip(curve, curve[1:], strict=False))
    if r.success:
        assert curve and curve[-1][1] == pytest.approx(r.cost, rel=1e-12)
        assert curve[-1][0] <= budget + 0.5  # found within the budget (timing noise aside)
    assert r.stats["wall_time_s"] < budget + make_planner(name).params.margin_s + 3.0


@needs_ompl
@pytest.mark.parametrize("name", PEERS)
def test_peer_without_budget_is_reproducible_and_finds_a_plan(name, small):
    """No budget: the work clock stops the run at its first solution, so a seed gives the same plan (and the
    generous wall cap is never what stops it)."""
    cap = 5.0 if name == "ompl-aorrtc" else 60.0  # AORRTC may loop for ever (OMPL 2.0.1): keep its hang short
    r1 = make_planner(name, time_s=cap).plan(small, np.random.default_rng(5))
    r2 = make_planner(name, time_s=cap).plan(small, np.random.default_rng(5))
    if name == "ompl-aorrtc" and "error" in r1.stats:
        pytest.skip(f"AORRTC failed in OMPL: {r1.stats['error']}")
    assert r1.success, r1.stats
    assert np.array_equal(r1.controls, r2.controls)
    assert r1.stats["callbacks"] == r2.stats["callbacks"]


# per planner, a work limit (callbacks) by which it has found solutions on the small scenario
WORK = {
    "ompl-rrtstar": 8000,
    "ompl-informedrrtstar": 8000,
    "ompl-sorrtstar": 8000,
    "ompl-aorrtc": 8000,
    "ompl-bitstar": 60000,
    "ompl-fmt": 240000,
    "ompl-bfmt": 240000,
}


@needs_ompl
@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=pytest.mark.slow) if n in ("ompl-fmt", "ompl-bfmt") else n for n in PEERS]
)
def test_solution_at_t_does_not_depend_on_the_total_budget(name, small):
    """The claim behind ``budget_use = "anytime"``: on the work clock, a run stopped at N reads exactly the
    solutions (work count, J) that a run twice as long reads up to N."""
    if name == "ompl-aorrtc":
        pytest.skip(
            "AORRTC (OMPL 2.0.1) segfaults or loops without checking its termination condition in a "
            "share of runs, so a pair of runs may not both finish"
        )
    n = WORK[name]
    a = make_planner(name, work_limit=n, time_s=120.0).plan(small, np.random.default_rng(2))
    b = make_planner(name, work_limit=2 * n, time_s=120.0).plan(small, np.random.default_rng(2))
    log_a = [(w, j, ok) for _, w, j, ok in a.stats["improvement_log"]]
    log_b = [(w, j, ok) for _, w, j, ok in b.stats["improvement_log"]]
    assert log_a, f"{name}: no solution by {n} callbacks; raise WORK"
    assert log_b[: len(log_a)] == log_a
    assert len(log_b) == len(log_a) or log_b[len(log_a)][0] > n
    if a.success:
        assert a.cost == min(j for _, j, ok in log_a if ok)
    # what the module docstring says each planner asks of the heuristic (instrumented in the child)
    calls = b.stats["callbacks"]
    expect = {
        "ompl-rrtstar": calls["heuristic"] == 0,
        "ompl-informedrrtstar": calls["heuristic_from_start"] > 0,
        "ompl-sorrtstar": calls["heuristic_from_start"] > 0,
        "ompl-bitstar": calls["heuristic_from_start"] > 0 and calls["heuristic_to_goal"] > 0,
        "ompl-fmt": calls["heuristic_to_goal"] > 0,
        "ompl-bfmt": calls["heuristic_to_goal"] > 0,
    }
    assert expect[name], calls


@needs_ompl
def test_watchdog_kills_a_hanging_child(small):
    from ompl_helpers import hang_child

    peer = make_planner("ompl-rrtstar", margin_s=0.5)
    peer._child_target = hang_child
    t0 = time.perf_counter()
    r = peer.plan(small, np.random.default_rng(0), Budget(0.5))
    assert time.perf_counter() - t0 < 5.0
    assert not r.success and "watchdog" in r.stats["error"]
    assert _gone(r.stats["child_pid"])


@needs_ompl
def test_a_child_that_dies_is_a_failed_run(small):
    from ompl_helpers import exit_child

    peer = make_planner("ompl-bitstar")
    peer._child_target = exit_child
    r = peer.plan(small, np.random.default_rng(0), Budget(2.0))
    assert not r.success and "exit code 3" in r.stats["error"]


@needs_ompl
def test_solutions_streamed_before_a_crash_are_kept(small):
    """OMPL's AORRTC segfaults now and then (OMPL 2.0.1): what a run found before it crashed still counts."""
    from ompl_helpers import crash_after_first_solution

    peer = make_planner("ompl-informedrrtstar", time_s=60.0)
    peer._child_target = crash_after_first_solution
    r = peer.plan(small, np.random.default_rng(0))
    assert "exit code 9" in r.stats["error"]
    assert r.success and r.stats["improvements"] == 1


@needs_ompl
def test_heuristic_is_admissible_on_random_edges(small):
    """h(a, b) <= the edge cost for random collision-free edges (both fields and the margin), and the
    fields add information over c_min x distance / v. (An edge through a zone may cost less than h: the
    fields measure paths in the free space; such an edge is invalid and never part of a solution.)"""
    from ompl import base as ob

    from planner.methods.fields import cost_to_come, cost_to_go

    p = OmplParams()
    sc = small
    to_go, to_come = cost_to_go(sc, p.heuristic_resolution_m), cost_to_come(sc, p.heuristic_resolution_m)
    obj = sc.objective
    v = sc.car.speed
    space = ob.DubinsStateSpace(v / sc.car.max_turn_rate)
    c_min = float(obj.alpha + sc.costmap.grid.min())
    rng = np.random.default_rng(0)
    s1, s2, tmp = space.allocState(), space.allocState(), space.allocState()
    gain, n = 0, 0
    while n < 300:
        a, b = rng.uniform(-44, 44, 2), rng.uniform(-44, 44, 2)
        if not sc.world.is_free_xy(np.array([a[0], b[0]]), np.array([a[1], b[1]])).all():
            continue
        s1.setX(a[0]), s1.setY(a[1]), s1.setYaw(rng.uniform(-np.pi, np.pi))
        s2.setX(b[0]), s2.setY(b[1]), s2.setYaw(rng.uniform(-np.pi, np.pi))
        d = space.distance(s1, s2)
        f = np.linspace(0, 1, max(2, int(d / 0.02)))
        pts = np.array([(space.interpolate(s1, s2, float(x), tmp), tmp.getX(), tmp.getY())[1:] for x in f])
        if not sc.world.is_free_xy(pts[:, 0], pts[:, 1]).all():
            continue
        cost = np.trapezoid(obj.running_cost_xy(pts[:, 0], pts[:, 1]), dx=d / (len(f) - 1)) / v
        euclid = c_min * np.hypot(*(a - b)) / v
        fmm = (1 - p.heuristic_margin) * max(abs(to_go.at(*a) - to_go.at(*b)), abs(to_come.at(*a) - to_come.at(*b)))
        assert max(euclid, fmm) <= cost, (a, b)
        gain += fmm > euclid
        n += 1
    assert gain > n // 2


def test_cost_to_come_is_a_lower_bound_and_meets_the_cost_to_go(small):
    """T_start at the goal disk and T_goal at the start are the same geodesic, from both ends."""
    from planner.methods.fields import cost_to_come, cost_to_go

    to_go, to_come = cost_to_go(small, 0.2), cost_to_come(small, 0.2)
    gx, gy = small.goal
    a = np.linspace(0, 2 * np.pi, 720)
    ring = to_come.at_xy(gx + small.goal_radius * np.cos(a), gy + small.goal_radius * np.sin(a))
    t_go = float(to_go.at(small.start[0], small.start[1]))
    assert 0.95 * t_go <= min(ring) <= 1.005 * t_go  # measured: 1.2 % below (the start is a point source)
    assert to_come.at(small.start[0], small.start[1]) == 0.0


def test_scalar_field_lookup_matches_the_array_one():
    from planner.methods.fields import CostToGo

    rng = np.random.default_rng(0)
    v = rng.random((40, 50))
    v[3, 4] = np.inf
    f = CostToGo(v, (0.0, 4.9, 0.0, 3.9), 0.1, 0.0)
    xs, ys = rng.uniform(-1, 6, 500), rng.uniform(-1, 5, 500)
    assert np.array_equal(
        f.at_xy(xs, ys), [f.at(float(x), float(y)) for x, y in zip(xs, ys, strict=True)], equal_nan=True
    )


def test_params_are_validated():
    with pytest.raises(ValueError, match="heuristic"):
        OmplParams(heuristic="manhattan")
    with pytest.raises(ValueError, match="heuristic_margin"):
        OmplParams(heuristic_margin=1.0)
    with pytest.raises(ValueError, match="goal_samples"):
        OmplParams(goal_samples=0)


def test_refined_params_are_validated():
    from planner.planners.ompl.peer import OmplRefinedParams

    assert OmplRefinedParams().simplify and not OmplParams().simplify
    for bad in ({"solve_fraction": 0.0}, {"solve_fraction": 1.5}, {"range_m": -1.0}, {"batch_samples": 0}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            OmplRefinedParams(**bad)


def test_every_peer_has_a_refined_twin_that_schedules_and_the_broken_flag():
    from planner.planners.base import broken_reason, budget_use
    from planner.planners.ompl.convert import BROKEN
    from planner.planners.ompl.peer import OMPL_REFINED_PLANNERS

    assert sorted(OMPL_REFINED_PLANNERS) == sorted(f"{n}-refined" for n in PEERS)
    for name in PEERS:
        if not OMPL_AVAILABLE:
            break
        refined = make_planner(f"{name}-refined")
        assert budget_use(refined) == "schedules" and budget_use(make_planner(name)) == "anytime"
        assert broken_reason(name) == broken_reason(f"{name}-refined") == BROKEN.get(name)
    assert "ompl-aorrtc" in BROKEN and "crashed" in BROKEN["ompl-aorrtc"]


def test_bench_default_list_leaves_out_broken_planners_and_the_table_does_not_rank_them():
    from planner.planners.base import broken_reason
    from sim.app.bench.anytime import DEFAULT_PLANNERS, _table, summarize

    assert "ompl-aorrtc" not in DEFAULT_PLANNERS and "ompl-bitstar" in DEFAULT_PLANNERS
    assert not [n for n in DEFAULT_PLANNERS if broken_reason(n)]
    rows = [
        {"scenario": "s", "planner": p, "seed": 0, "budget_s": 1.0, "cost": c, "ratio": c / 9.0, "route": None}
        | {"load_avg_1min": None}
        for p, c in (("ompl-aorrtc", 9.5), ("ompl-bitstar", 10.0))
    ]
    text = _table(summarize(rows), {"s": {"lower_bound": 9.0}}, rows, [])
    assert "| ompl-aorrtc | broken |" in text and "ompl-aorrtc (broken)" in text
    assert "**1.111" in text and "**1.0556" not in text  # the cheaper broken peer is not the row's best


@needs_ompl
def test_compiled_edges_follow_ompl_and_agree_with_the_numpy_checks(small):
    """The compiled Dubins states match OMPL's interpolate; validity and cost match the numpy path on
    the same states; a certified free edge is free at a 5 mm spacing in the real world."""
    from ompl import base as ob

    from planner.model import kernel
    from planner.planners.ompl import edges

    sc = small
    rho = sc.car.speed / sc.car.max_turn_rate
    space = ob.DubinsStateSpace(rho)
    s1, s2, tmp = space.allocState(), space.allocState(), space.allocState()
    circ, rect = kernel.obstacle_arrays(sc.world)
    grown = sc.world.with_clearance(0.025)
    kp = sc.objective.kernel_problem
    rng = np.random.default_rng(1)
    n_free = n_blocked = 0
    for _ in range(300):
        a = rng.uniform(-30, -5, 2)
        b = a + rng.uniform(-8, 8, 2)
        ta, tb = rng.uniform(-np.pi, np.pi, 2)
        s1.setX(a[0]), s1.setY(a[1]), s1.setYaw(ta)
        s2.setX(b[0]), s2.setY(b[1]), s2.setYaw(tb)
        xs, ys, length = edges.edge_points(a[0], a[1], ta, b[0], b[1], tb, rho, 0.05)
        assert length == pytest.approx(space.distance(s1, s2), rel=1e-12, abs=1e-12)
        for i in (0, len(xs) // 3, len(xs) - 1):
            space.interpolate(s1, s2, i / (len(xs) - 1), tmp)
            assert (tmp.getX(), tmp.getY()) == pytest.approx((xs[i], ys[i]), abs=1e-9)
        free, _, _ = edges.edge_free(
            a[0], a[1], ta, b[0], b[1], tb, rho, 0.05, circ, rect, grown.zone_radius, *grown.free_extent
        )
        assert free == bool(grown.is_free_xy(xs, ys).all())
        if free:
            fx, fy, _ = edges.edge_points(a[0], a[1], ta, b[0], b[1], tb, rho, 0.005)
            assert sc.world.is_free_xy(fx, fy).all()
        n_free += free
        n_blocked += not free
        cost, _ = edges.edge_cost(a[0], a[1], ta, b[0], b[1], tb, rho, 1.0, *kp.args())
        cx, cy, _ = edges.edge_points(a[0], a[1], ta, b[0], b[1], tb, rho, 1.0)
        ref = np.trapezoid(sc.objective.running_cost_xy(cx, cy), dx=length / (len(cx) - 1)) / sc.car.speed
        assert cost == pytest.approx(ref, rel=1e-9)
    assert n_free > 50 and n_blocked > 50  # both outcomes exercised


def _refined_stats_hold(r) -> None:
    """The refined peer's stats: conversion losses and callback rates consistent with the counts, and the
    refined plan no worse than the best converted path."""
    st = r.stats
    conv = st["conversion"]
    assert conv["solutions"] == st["improvements"] and conv["infeasible"] == st["infeasible_after_conversion"]
    assert conv["converted_j"] == st["converted_cost"]
    if "callback_rates" not in st:  # the child ended before solving (e.g. no time left after its setup)
        assert not r.success and st.get("error")
        return
    calls, spent, rates = st["callbacks"], st["callback_s"], st["callback_rates"]
    assert rates["validity_per_s"] == pytest.approx((calls["state_valid"] + calls["motion_valid"]) / spent["validity"])
    if calls["motion_cost"]:
        assert rates["cost_per_s"] == pytest.approx(calls["motion_cost"] / spent["cost"])
    if r.success:
        assert st["converted_cost"] == min(j for _, _, j, ok in st["improvement_log"] if ok)
        assert r.cost <= st["converted_cost"]


# the refined peers that are expected to work (a broken one is only built: test_every_peer_has_a_refined_twin...)
WORKING_REFINED = [f"{n}-refined" for n in PEERS if n != "ompl-aorrtc"]


@needs_ompl
@pytest.mark.parametrize("name", WORKING_REFINED)
def test_refined_peer_under_a_budget(name, small):
    """Simplified in the child, converted, refined within the budget: a feasible plan scored by our
    objective, no worse than its conversion, within the budget, its child gone. (Whether a loaded machine
    finds a plan in 2 s is not asserted here; the run without a budget below is.)"""
    budget = 2.0
    r = make_planner(name).plan(small, np.random.default_rng(0), Budget(budget))
    m = small.objective.plan_metrics(np.array(small.start), r.controls)
    assert r.feasible and r.cost == pytest.approx(m.cost, rel=1e-12)
    assert r.success == (m.feasible and m.reached_goal and len(r.controls) > 0)
    assert r.stats["wall_time_s"] < budget + make_planner(name).params.margin_s + 1.0
    assert _gone(r.stats["child_pid"])
    _refined_stats_hold(r)


@needs_ompl
@pytest.mark.parametrize("name", ["ompl-rrtstar-refined", "ompl-bitstar-refined"])
def test_refined_peer_without_budget_finds_a_plan(name, small):
    """No budget: the work clock ends the solve at its first solution, the simplification runs to its end
    and the refinement to its iteration limits: a plan no worse than the best converted path (the
    simplified one among them), itself no worse than the unsimplified one; reproducible per seed. (Every
    refined twin's run without a budget is in tests/test_planners.py's contract, bit for bit.)"""
    cap = 60.0
    r = make_planner(name, time_s=cap).plan(small, np.random.default_rng(5))
    assert r.success, r.stats
    assert r.cost <= r.stats["converted_cost"] <= r.stats["unsimplified_cost"]
    assert "simplify_s" in r.stats and r.stats["dubins_fallbacks"] == 0
    _refined_stats_hold(r)
    if name == "ompl-rrtstar-refined":
        again = make_planner(name, time_s=cap).plan(small, np.random.default_rng(5))
        assert np.array_equal(r.controls, again.controls)
