"""`costaware bench perf`: throughput and timing figures, printed as JSON.

Figures are measured, never asserted in tests. Single-threaded (the compiled kernel runs one thread; the
CE iteration's batch of 50 trajectories x 50 control periods is too small for threads to pay). Take
figures you quote on a quiet machine (one benchmark at a time) and note the load average.
"""

from __future__ import annotations

import os
import platform
import tempfile
import time
from typing import Any

import numpy as np

from planner.bounds import reference_estimates, reference_report
from planner.maps.costmap import CostMap
from planner.maps.gp import se_kernel_1d
from planner.maps.readers import read_measurements
from planner.maps.source import build_costmap
from planner.maps.spec import CostMapSpec
from planner.model import kernel
from planner.model.scenario import builtin_scenarios, load_scenario
from planner.planners import make_planner
from planner.planners.cepp import coarse_objective
from planner.util.children import die_with_parent
from planner.util.sizes import DEFAULT_LIMITS
from sim.app.bench.planners_perf import planner_perf
from sim.execution.simulate import simulate
from sim.recording.record import write_recording

__all__ = ["run_perf"]


def _best_time(fn, repeats: int) -> float:
    """Median wall time (s) of ``repeats`` calls."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def _best_of(fn, repeats: int, inner: int) -> float:
    """Best (minimum) over ``repeats`` of the mean wall time (s) of ``inner`` calls: the figure least
    disturbed by other work on a shared machine."""
    fn()
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        best = min(best, (time.perf_counter() - t0) / inner)
    return float(best)


def rollout_throughput(scenario_name: str, repeats: int) -> dict[str, Any]:
    """Trajectory steps (control periods) per second of rollout + cost + feasibility on one core, batch
    50 x 50 (one CE iteration): the compiled kernel (planner.model.kernel) with per-period random controls and with
    piecewise-constant controls (3 segments, as CE samples), at the objective's node spacing and at the CE's
    coarse one, and the numpy reference (Objective.evaluate)."""

    sc = load_scenario(scenario_name)
    obj = sc.objective
    coarse = coarse_objective(obj, 0.1)
    rng = np.random.default_rng(0)
    u_max = sc.car.max_turn_rate
    random_u = rng.uniform(-u_max, u_max, (50, 50))
    piecewise_u = np.repeat(rng.uniform(-u_max, u_max, (50, 3)), [17, 17, 16], axis=1)
    start = np.array(sc.start)
    inner = max(1, repeats // 5)
    out: dict[str, Any] = {"scenario": scenario_name, "batch": [50, 50], "cost_nodes_per_step": obj.substeps}
    for label, u in (("random", random_u), ("piecewise", piecewise_u)):
        for res_label, o in (("", obj), ("_coarse", coarse)):
            t = _best_of(lambda o=o, u=u: kernel.evaluate(o, start, u), repeats, inner)
            out[f"kernel_{label}{res_label}_steps_per_second"] = 2500 / t
    out["coarse_cost_nodes_per_step"] = coarse.substeps
    t = _best_of(lambda: obj.evaluate(start, random_u), max(3, repeats // 5), 1)
    out["numpy_reference_random_steps_per_second"] = 2500 / t
    return out


def costmap_throughput(scenario_name: str, repeats: int) -> dict[str, Any]:
    cmap = load_scenario(scenario_name).costmap
    pts = np.random.default_rng(1).uniform(-45, 45, (100_000, 2))
    t = _best_time(lambda: cmap(pts), repeats)
    exact_t = _best_time(lambda: cmap.exact(pts[:2000]), max(1, repeats // 5))
    return {
        "scenario": scenario_name,
        "bilinear_points_per_second": len(pts) / t,
        "exact_points_per_second": 2000 / exact_t,
        "interpolation_max_error": cmap.interpolation_error(np.random.default_rng(2)),
        "grid_spacing_m": cmap.hx,
    }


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
                rows.append(
                    {"scenario": name, "build_s": t_build, "cached_load_s": t_cached, "grid": list(cmap.grid.shape)}
                )
        finally:
            if old is None:
                os.environ.pop("COSTAWARE_CACHE_DIR", None)
            else:
                os.environ["COSTAWARE_CACHE_DIR"] = old
    return rows


def simulation_speed(scenario_name: str = "smooth-1") -> dict[str, Any]:
    """Real-time factor of the MuJoCo execution of a CE-RRT plan, closed and open loop."""

    sc = load_scenario(scenario_name)
    plan = make_planner("ce-rrt").plan(sc, np.random.default_rng(0))
    out: dict[str, Any] = {"scenario": scenario_name, "plan_duration_s": plan.duration}
    for mode in ("closed", "open"):
        res = simulate(sc, plan.controls, mode=mode)
        out[mode] = {
            "sim_time_s": res.sim_time_s,
            "wall_time_s": res.wall_time_s,
            "real_time_factor": res.real_time_factor,
            "max_position_error_m": res.max_position_error_m,
            "rms_position_error_m": res.rms_position_error_m,
            "reached_goal": res.reached_goal,
        }
        if mode == "closed":
            out["recording"] = recording_cost(sc, plan, res)
    return out


def recording_cost(sc, plan, sim, repeats: int = 5) -> dict[str, Any]:
    """Time to write the run's recording (median of ``repeats``, after one warm-up write), against the
    simulation's wall time: the cost `costaware sim` adds to every run."""

    with tempfile.TemporaryDirectory() as tmp:
        write_recording(os.path.join(tmp, "warm.rrd"), sc, plan=plan, sim=sim)
        t = _best_time(lambda: write_recording(os.path.join(tmp, "run.rrd"), sc, plan=plan, sim=sim), repeats)
        size = os.path.getsize(os.path.join(tmp, "run.rrd"))
    return {
        "write_s": t,
        "sim_wall_s": sim.wall_time_s,
        "fraction_of_sim_wall": t / sim.wall_time_s,
        "size_bytes": size,
    }


def reference_figures(names: list[str]) -> list[dict[str, Any]]:
    """Lower bound, lattice reference J, gap and wall times per scenario; the bound alone where the
    reference lattice exceeds the scenario's limits (a 1 km field)."""

    rows = []
    for name in names:
        sc = load_scenario(name)
        sc.check_sizes(reference_estimates(sc.workspace.extent, lattice=False))
        lattice = not any(
            e.count > {**DEFAULT_LIMITS, **sc.limits}[e.limit] for e in reference_estimates(sc.workspace.extent)
        )
        rep = reference_report(sc, diagnose_heading=False, lattice=lattice)
        ref = rep["reference"] or {}
        rows.append(
            {
                "scenario": name,
                "lower_bound": rep["lower_bound"]["values"],
                "lower_bound_resolutions_m": rep["lower_bound"]["resolutions_m"],
                "lower_bound_chosen": rep["lower_bound"]["chosen"],
                "rule": rep["lower_bound"]["rule"],
                "lower_bound_s": rep["lower_bound"]["wall_time_s"],
                "reference_J": ref.get("cost"),
                "reference_s": ref.get("wall_time_s"),
                "gap_percent": rep["gap_percent"],
            }
        )
    return rows


# ------------------------------------------------------------------------------------ GP at scale
def _gp_survey_job(n: int, folder: str, queue, parent_pid: int) -> None:
    """Child process: one synthetic survey of n measurements, timed through the map source, peak RSS."""
    import resource

    die_with_parent(parent_pid)
    workspace = (-45.0, 45.0, -45.0, 45.0)
    rng = np.random.default_rng(n)
    # the paper's prior (sigma_l^2 = 5 m^2) drawn at 0.25 m as L_y Z L_x^T with 1-D Cholesky factors: the
    # same draw on every machine (an eigendecomposition's eigenvector signs changed with the BLAS threads)
    nodes = np.linspace(-45.0, 45.0, 361)
    chol = np.linalg.cholesky(se_kernel_1d(nodes, nodes, 5.0) + 1e-9 * np.eye(len(nodes)))
    field = CostMap(chol @ rng.standard_normal((len(nodes), len(nodes))) @ chol.T, workspace)
    pts = rng.uniform(-45.0, 45.0, (n, 2))
    data = np.column_stack([pts, field(pts) + 0.1 * rng.standard_normal(n)])
    path = os.path.join(folder, f"survey-{n}.csv")
    np.savetxt(path, data, delimiter=",", header="x,y,value", comments="", fmt="%.6f")
    del data, pts
    t0 = time.perf_counter()
    read_measurements(path)
    t_read = time.perf_counter() - t0
    t0 = time.perf_counter()
    cmap = build_costmap(CostMapSpec(source="measurements", file=path, seed=0), workspace, use_cache=False)
    t_build = time.perf_counter() - t0
    model, h = cmap.model, cmap.model.hyper
    queue.put(
        {
            "measurements": n,
            "csv_mb": os.path.getsize(path) / 1e6,
            "csv_read_s": t_read,
            "fit_and_map_s": t_build,
            "solver": type(model).__name__,
            "hyperparameters": {"sigma_f2": h.sigma_f2, "length_scale2": h.length_scale2, "noise_var": h.noise_var},
            "truth": {"sigma_f2": 1.0, "length_scale2": 5.0, "noise_var": 0.01},
            "cg_iterations": getattr(model, "iterations", None),
            "lattice": [len(model.ux), len(model.uy)] if hasattr(model, "ux") else None,
            "grid": list(cmap.grid.shape),
            "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6,
            "load_average_1_5_15": list(os.getloadavg()),
        }
    )


def gp_scaling(sizes: tuple[int, ...]) -> list[dict[str, Any]]:
    """Scalable GP: a survey of each size (CSV, one draw of the paper's prior over the 90 m workspace, noise
    sd 0.1) read, hyperparameters fitted and the 901 x 901 map built by ``build_costmap`` (wall time),
    each size in a fresh child process so that its peak resident memory is its own."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in sizes:
            queue = ctx.Queue()
            proc = ctx.Process(target=_gp_survey_job, args=(n, tmp, queue, os.getpid()))
            proc.start()
            row = queue.get()
            proc.join()
            rows.append(row)
            os.remove(os.path.join(tmp, f"survey-{n}.csv"))
    return rows


def run_perf(quick: bool = False) -> dict[str, Any]:

    repeats = 5 if quick else 50
    names = list(builtin_scenarios())
    t0 = time.perf_counter()

    kernel.warm_up()
    kernel_load_s = time.perf_counter() - t0
    return {
        "machine": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "processor": platform.machine(),
            "cpus": os.cpu_count(),
            "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        },
        "kernel": {"numba": kernel.numba.__version__, "import_and_warm_up_s": kernel_load_s},
        "rollout_cost_feasibility": [
            rollout_throughput(n, repeats) for n in ("paper-1", "paper-2-obstacles", "smooth-1")
        ],
        "costmap_query": costmap_throughput("paper-1", repeats),
        "costmap_build": map_build_times(),
        "planners": planner_perf(quick),
        "simulation": simulation_speed(),
        "reference": reference_figures(["smooth-1"] if quick else names),
        "gp_at_scale": gp_scaling((20_000,) if quick else (100_000, 1_000_000)),
    }


if __name__ == "__main__":  # python -m sim.app.bench.perf --gp 100000 1000000: the GP figures only
    import argparse
    import json

    ap = argparse.ArgumentParser(description="GP-at-scale figures of `costaware bench perf`, as JSON")
    ap.add_argument("--gp", type=int, nargs="+", required=True, help="survey sizes (measurements)")
    print(json.dumps(gp_scaling(tuple(ap.parse_args().gp)), indent=2))
