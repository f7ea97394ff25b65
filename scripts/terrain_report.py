"""The terrain scenarios' results: plans made on survey maps, scored on the true slope; the risk term.

    python scripts/terrain_report.py [--planner NAME] [--kappas 0 1 2 4] [--figure docs/terrain.png]
                                     [--json results.json]

Every plan is one run of the planner (``run_until(..., runs=1)``, no deadline, seed 0), so the numbers
are reproducible on one machine. J_true is the plan's J on ``terrain-slope`` (the true slope raster);
the reference is the plan made on that raster directly. For the sparse survey (500 measurements) the
risk-aware maps mean + kappa sd are planned for each kappa, and each path is described by its J_true,
its length, the mean posterior standard deviation along it (normalised like the mean map) and the mean
distance from its nodes to the nearest measurement.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from planner.maps.gp import std_on_grid
from planner.maps.readers import read_measurements
from planner.model.objective import Objective
from planner.model.scenario import load_scenario, parse_scenario
from planner.protocol import run_until


def _plan(sc, planner: str):
    t0 = time.perf_counter()
    res = run_until(planner, sc, 0, runs=1).best
    if res is None:
        raise SystemExit(f"{sc.name}: {planner} found no plan")
    return res, time.perf_counter() - t0


def _variant(base, kappa: float):
    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.raw.items()}
    data["costmap"]["risk_kappa"] = float(kappa)
    data["name"] = f"{base.name}-kappa{kappa:g}"
    return parse_scenario(data, data["name"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--planner", default="lattice-astar-refined")
    ap.add_argument("--kappas", type=float, nargs="+", default=[0.0, 1.0, 2.0, 4.0])
    ap.add_argument("--figure", default="docs/terrain.png")
    ap.add_argument("--json", help="also write the numbers to this JSON file")
    args = ap.parse_args()

    truth = load_scenario("terrain-slope")
    true_obj: Objective = truth.objective
    start = np.array(truth.start)
    rows = []
    paths = {}

    def record(label: str, sc, extra: dict | None = None) -> None:
        res, wall = _plan(sc, args.planner)
        j_true = true_obj.plan_metrics(start, res.controls).cost
        paths[label] = res.states[:, :2]
        rows.append(
            {
                "map": label,
                "J_own_map": res.cost,
                "J_true": j_true,
                "length_m": res.length,
                "plan_s": wall,
                **(extra or {}),
            }
        )
        print(
            f"{label:<28} J(own map) {res.cost:8.3f}  J_true {j_true:8.3f}  length {res.length:6.1f} m  ({wall:.1f} s)",
            flush=True,
        )

    record("true slope raster", truth)
    record("survey 50 000 (scalable GP)", load_scenario("terrain-survey"))
    sparse = load_scenario("terrain-sparse")
    data = read_measurements(sparse.costmap_spec.file)
    tree = cKDTree(data[:, :2])
    gp = sparse.costmap.model  # the exact GP of the 500 measurements
    cm = sparse.costmap
    sd_grid = cm.scale * std_on_grid(gp, cm.xs, cm.ys)  # posterior sd in normalised units of the mean map
    for kappa in args.kappas:
        sc = sparse if kappa == 0 else _variant(sparse, kappa)
        record(f"survey 500, kappa {kappa:g}", sc)
        xy = paths[f"survey 500, kappa {kappa:g}"]
        from planner.maps.costmap import CostMap

        sd_along = CostMap(sd_grid, cm.extent)(xy)
        rows[-1] |= {
            "kappa": kappa,
            "mean_sd_along": float(sd_along.mean()),
            "mean_distance_to_data_m": float(tree.query(xy)[0].mean()),
        }
    ref = rows[0]["J_true"]
    for r in rows:
        r["J_true_over_reference"] = r["J_true"] / ref
    print()
    print(
        "| map planned on | J on own map | J on true slope | / plan on true slope | length (m) | "
        "mean sd along path | mean distance to data (m) |"
    )
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        sd = f"{r['mean_sd_along']:.3f}" if "mean_sd_along" in r else ""
        dist = f"{r['mean_distance_to_data_m']:.2f}" if "mean_distance_to_data_m" in r else ""
        print(
            f"| {r['map']} | {r['J_own_map']:.2f} | {r['J_true']:.2f} | {r['J_true_over_reference']:.3f} | "
            f"{r['length_m']:.1f} | {sd} | {dist} |"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    if args.figure:
        _figure(args.figure, truth, load_scenario("terrain-survey"), sparse, data, sd_grid, paths, args.kappas)


def _figure(path: str, truth, survey, sparse, data, sd_grid, paths, kappas) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ext = truth.costmap.extent
    fig, axes = plt.subplots(1, 3, figsize=(13.5, 4.6), constrained_layout=True)
    panels = [
        (truth.costmap.grid, "true slope (normalised) and plans", "magma"),
        (survey.costmap.grid, "GP of the 50 000-point survey", "magma"),
        (sd_grid, "500-point track survey: sd, risk-aware plans", "Greys"),
    ]
    for ax, (img, title, cmap) in zip(axes, panels, strict=True):
        im = ax.imshow(img, origin="lower", extent=ext, cmap=cmap, interpolation="nearest")
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("x (m)")
        fig.colorbar(im, ax=ax, shrink=0.8)
    axes[0].set_ylabel("y (m)")
    styles = {
        "true slope raster": ("c", "plan on the true slope"),
        "survey 50 000 (scalable GP)": ("w", "plan on the 50 000-point GP"),
        "survey 500, kappa 0": ("lime", "plan on the 500-point GP (kappa 0)"),
    }
    for label, (color, text) in styles.items():
        xy = paths[label]
        axes[0].plot(xy[:, 0], xy[:, 1], color=color, lw=1.4, label=text)
    axes[0].legend(loc="lower right", fontsize=7)
    xy = paths["survey 50 000 (scalable GP)"]
    axes[1].plot(xy[:, 0], xy[:, 1], color="w", lw=1.4)
    axes[2].plot(data[:, 0], data[:, 1], ".", color="0.6", ms=1.5)
    colors = ["#00e5ff", "#76ff03", "#ff9100", "#ff1744", "#d500f9", "#ffea00"][: len(kappas)]
    for kappa, color in zip(kappas, colors, strict=True):
        xy = paths[f"survey 500, kappa {kappa:g}"]
        axes[2].plot(xy[:, 0], xy[:, 1], color=color, lw=1.4, label=f"kappa {kappa:g}")
    axes[2].legend(loc="lower right", fontsize=7)
    for ax in axes:
        ax.plot(*truth.start[:2], "o", color="w", mec="k")
        ax.plot(*truth.goal, "*", color="w", mec="k", ms=11)
    import io

    from PIL import Image  # matplotlib's own dependency

    buf = io.BytesIO()
    fig.savefig(buf, dpi=72)
    image = Image.open(buf).convert("RGB")
    image.quantize(colors=256, method=Image.Quantize.FASTOCTREE).save(path, optimize=True)  # a small PNG
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
