"""`costaware bench perf`: throughput and timing figures, printed as JSON.

Figures are measured, never asserted in tests. Single-threaded numpy (the CE iteration's batch of
50 trajectories x 50 control periods is too small for threads to pay).
"""

from __future__ import annotations

import os
import platform
import tempfile
import time
from typing import Any

import numpy as np

from planner.mapsource import build_costmap
from planner.scenario import builtin_scenarios, load_scenario

__all__ = ["run_perf"]


def _best_time(fn, repeats: int) -> float:
    """Median wall time (s) of ``repeats`` calls."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def rollout_throughput(scenario_name: str, repeats: int) -> dict[str, Any]:
    """Trajectory steps per second of rollout + cost + feasibility, batch 50 x 50 (one CE iteration)."""
    sc = load_scenario(scenario_name)
    obj = sc.objective
    rng = np.random.default_rng(0)
    u = rng.uniform(-sc.car.max_turn_rate, sc.car.max_turn_rate, (50, 50))
    start = np.array(sc.start)
    obj.evaluate(start, u)  # warm caches (distance grid)
    t = _best_time(lambda: obj.evaluate(start, u), repeats)
    return {"scenario": scenario_name, "batch": [50, 50], "seconds_per_batch": t,
            "steps_per_second": 2500 / t, "cost_nodes_per_step": obj.substeps}


def costmap_throughput(scenario_name: str, repeats: int) -> dict[str, Any]:
    cmap = load_scenario(scenario_name).costmap
    pts = np.random.default_rng(1).uniform(-45, 45, (100_000, 2))
    t = _best_time(lambda: cmap(pts), repeats)
    exact_t = _best_time(lambda: cmap.exact(pts[:2000]), max(1, repeats // 5))
    return {"scenario": scenario_name, "bilinear_points_per_second": len(pts) / t,
            "exact_points_per_second": 2000 / exact_t,
            "interpolation_max_error": cmap.interpolation_error(np.random.default_rng(2)),
            "grid_spacing_m": cmap.hx}


def map_build_times() -> list[dict[str, Any]]:
    """GP build time without cache, and load time from a warm cache, for every built-in scenario."""
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        old = os.environ.get("COSTAWARE_CACHE_DIR")
        os.environ["COSTAWARE_CACHE_DIR"] = tmp
        try:
            for name in builtin_scenarios():
                sc = load_scenario(name)
                t0 = time.perf_counter()
                cmap = build_costmap(sc.costmap_spec, sc.workspace.extent)
                t_build = time.perf_counter() - t0
                t0 = time.perf_counter()
                build_costmap(sc.costmap_spec, sc.workspace.extent)
                t_cached = time.perf_counter() - t0
                rows.append({"scenario": name, "build_s": t_build, "cached_load_s": t_cached,
                             "grid": list(cmap.grid.shape)})
        finally:
            if old is None:
                os.environ.pop("COSTAWARE_CACHE_DIR", None)
            else:
                os.environ["COSTAWARE_CACHE_DIR"] = old
    return rows


def run_perf(quick: bool = False) -> dict[str, Any]:
    repeats = 5 if quick else 50
    return {
        "machine": {"python": platform.python_version(), "numpy": np.__version__,
                    "processor": platform.machine(), "cpus": os.cpu_count()},
        "rollout_cost_feasibility": [rollout_throughput(n, repeats)
                                     for n in ("paper-1", "paper-2-obstacles", "smooth-1")],
        "costmap_query": costmap_throughput("paper-1", repeats),
        "costmap_build": map_build_times(),
    }
