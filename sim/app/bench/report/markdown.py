"""The text of ``report.md`` from the tables of :func:`~sim.app.bench.report.tables.load_tables`: the
sweep's command and machine, Tables I-IV, the ordering claims, the MuJoCo check and the reference per
scenario, each with a note on how to read it; the paper's own figures where it has them."""

from __future__ import annotations

import json
from typing import Any

from planner.model.scenario import scenario_sets
from sim.app.bench.report.floor import LOOPS
from sim.app.bench.report.names import SHORT_NAMES, planner_name
from sim.app.bench.report.tables import GROUPS, MIN_TRIALS_FOR_SE, finite

__all__ = ["report_markdown"]


# The paper's Table III (scenarios with obstacles, 600 s): J / T and trajectory length (control steps)
PAPER_TABLE3 = {"b-rrt": (0.0580, 661), "ca-rrt": (0.0443, 753), "ce-rrt": (0.0391, 703), "A*": (0.0354, 622)}


def _f(x: Any, digits: int = 4) -> str:
    return "–" if not finite(x) else f"{x:.{digits}f}"


def _pct(x: float) -> str:
    return "–" if not finite(x) else f"{x * 100:+.1f} %"


def _cost_table(t: dict, budgets: list[str], digits: int) -> list[str]:
    lines = ["| planner | " + " | ".join(budgets) + " |", "|---" * (len(budgets) + 1) + "|"]
    for p, row in t.items():
        cells = []
        for b in budgets:
            c = row[b]
            cells.append(
                (f"{_f(c['mean'], digits)} ± {_f(c['std'], digits)}" if c["n"] else "–") + f" ({c['n']}/{c['of']})"
            )
        lines.append(f"| {planner_name(p)} | " + " | ".join(cells) + " |")
    return lines


def _paired_table(t: dict, budgets: list[str], digits: int) -> list[str]:
    lines = ["| planner | trials | " + " | ".join(budgets) + " |", "|---" * (len(budgets) + 2) + "|"]
    for p, row in t.items():
        cells = [f"{_f(row[b]['mean'], digits)} ± {_f(row[b]['std'], digits)}" if row["n"] else "–" for b in budgets]
        lines.append(f"| {planner_name(p)} | {row['n']}/{row['of']} | " + " | ".join(cells) + " |")
    return lines


def _command(cfg: dict[str, Any]) -> str:

    scen = list(cfg["scenarios"])
    sets = [k for k, v in scenario_sets().items() if sorted(v) == sorted(scen)]
    parts = [
        "costaware bench paper",
        f"--set {sets[0]}" if sets else f"--scenarios {','.join(scen)}",
        f"--planners {','.join(cfg['planners'])}",
    ]
    if cfg.get("deadlines"):
        parts.append(f"--deadlines {','.join(f'{d:g}' for d in cfg['deadlines'])}")
    else:
        parts.append(f"--runs {cfg['runs']}")
    parts += [f"--trials {cfg['trials']}", f"--seed {cfg.get('base_seed', 0)}"]
    if not cfg.get("simulate", True):
        parts.append("--no-sim")
    if not cfg.get("reference", True):
        parts.append("--no-reference")
    return " ".join(parts)


def _header(tb: dict[str, Any]) -> list[str]:
    cfg, meta = tb["config"], tb["meta"]
    machine = json.loads(meta.get("machine", "{}"))
    versions = json.loads(meta.get("versions", "{}"))
    budget_txt = (
        f"deadlines {', '.join(f'{d:g}' for d in cfg['deadlines'])} s (one trial run to the longest "
        f"deadline serves every shorter one)"
        if cfg.get("deadlines")
        else f"{cfg['runs']} runs per trial"
    )
    task_s = sum((t["wall_s"] or 0.0) for t in tb["trials"])
    wall = meta.get("wall_s_last")
    L = [
        "# Benchmark report (Suh & Oh, Sec. IV-D)",
        "",
        f"- command: `{_command(cfg)}`",
        f"- scenarios: {', '.join(cfg['scenarios'])}",
        f"- planners: {', '.join(cfg['planners'])}",
        f"- {cfg['trials']} trial(s) per (scenario, planner), {budget_txt}; a trial's best = its successful "
        "run with the lowest J / T (eq. 8)",
        f"- machine: {machine.get('hostname')} ({machine.get('cpu')}, {machine.get('cpu_count')} CPUs, load "
        f"average at start {machine.get('loadavg_at_start')}); versions: "
        + ", ".join(f"{k} {v}" for k, v in versions.items()),
        f"- created {meta.get('created')}; wall time of the last `bench paper` call {float(wall):.0f} s"
        if wall
        else f"- created {meta.get('created')}",
        f"- resumed {meta.get('resumed', '0')} time(s); {len(tb['trials'])} trials took {task_s:.0f} s of "
        "worker time in all",
        "",
    ]
    lo = tb.get("loiter", {})
    loiter_txt = ""
    if lo:
        k = sum(v.get("beats_planners", False) for v in lo.values())
        loiter_txt = (
            f": the J-optimal reference route with {LOOPS} loops added has a lower J / T than every "
            f"planner's best trajectory in {k} of {len(lo)} scenarios (reference table)"
        )
    L += [
        "A *trial* is one run of the deadline protocol (Sec. IV-D): the planner restarted with independent "
        "seeds until the deadline; its *best* at deadline t is the successful run with the lowest J / T that "
        "ended by t. J = integral of C dt (cost x s), C = alpha + C_map; J / T is the paper's mean cost. "
        "Costs are on this project's maps (C_map normalised to [0, 1], alpha = 0.1), not the paper's scale: "
        "compare orderings and ratios, not values.",
        "",
        "**J / T has no minimiser.** Over trajectories of free duration, one that detours to the cheapest "
        "reachable spot and circles there before heading for the goal drives J / T towards alpha + min C_map "
        "(the *J / T floor*, 0.1 on most of these maps) as it circles longer, so the J / T of a best run "
        "reflects where its trajectory spends its time" + loiter_txt + ". The lattice reference minimises J (as "
        "a grid A*, the paper's included, minimises an additive cost): **(J/T) / (J/T)_ref compares with the "
        "J / T of the J-optimal path, not with a J / T optimum**, and can fall below 1. A J / T-optimal "
        "reference would need a bound T <= T_max (Dinkelbach's iteration turns min J / T into shortest "
        "paths under C - lambda, whose negative loops where C < lambda are the circling; with the bound, a "
        "time-expanded lattice) and would depend on T_max. J / J_ref and J / lower bound measure the "
        "distance from the optimum of the problem the planners solve, min J.",
        "",
    ]
    return L


def _table3_lines(t3: dict, label: str, paper_way: bool) -> list[str]:
    if paper_way:
        title = f"## Table III: the best trajectory per scenario at the longest deadline, scenarios {label}"
        how = (
            "Per scenario the best (lowest J / T) trajectory over all trials at the longest deadline (those "
            "of Fig. 1 / Fig. 3), then the mean over scenarios; ratios per scenario, then averaged. "
            "Length in m and in control steps of t_s (the paper's unit)."
        )
    else:
        title = f"### Table III-mean: every trial at the longest deadline, scenarios {label}"
        how = (
            "The mean over every trial with a success at the longest deadline (as Table II's last column); "
            "ratios: per scenario the mean over its trials, then averaged over scenarios."
        )
    L = [
        title,
        "",
        "| planner | scenarios | J / T | J | length (m) | length (steps) | (J/T) / (J/T)_ref | "
        "J / J_ref | J / lower bound |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for p, v in t3.items():
        count = f"{v.get('scenarios', 0)}/{v.get('of', 0)}"
        if not v.get("n"):
            L.append(f"| {planner_name(p)} | {count} | – | – | – | – | – | – | – |")
            continue
        L.append(
            f"| {planner_name(p)} | {count} | {_f(v.get('mean_cost'))} | {_f(v.get('cost'), 2)} "
            f"| {_f(v.get('length'), 1)} | {_f(v.get('steps'), 0)} | {_f(v.get('JT_over_ref'), 3)} "
            f"| {_f(v.get('J_over_ref'), 3)} | {_f(v.get('J_over_bound'), 3)} |"
        )
    L += ["", how + " (J/T) / (J/T)_ref divides by the J / T of the J-optimal lattice path (see above)."]
    if paper_way and label == "with obstacles":
        pa = PAPER_TABLE3
        L.append(
            "The paper's Table III (600 s, its own cost scale): (J/T) / (J/T)_A* = "
            + ", ".join(f"{pa[p][0] / pa['A*'][0]:.3f} ({planner_name(p)})" for p in ("b-rrt", "ca-rrt", "ce-rrt"))
            + "; lengths "
            + ", ".join(f"{pa[p][1]}" for p in ("b-rrt", "ca-rrt", "ce-rrt", "A*"))
            + " steps (B-RRT, CA-RRT, proposed, A*)."
        )
    return L + [""]


def _table4_lines(t4: dict, label: str, last: str | None, paper: bool) -> list[str]:
    names = sorted({s for row in t4.values() for s in row if s != "all"})
    if not names:
        return []
    cols = names + ["all"]
    trials = {r["trials"] for row in t4.values() for s, r in row.items() if s != "all"}
    when = f"before the longest deadline ({last})" if last != "all" else "of every trial (a fixed number of runs)"
    L = [
        f"## Table IV: runs {when}, scenarios {label}" + ("" if paper else " (not in the paper)"),
        "",
        "| planner | | " + " | ".join(cols) + " |",
        "|---" * (len(cols) + 2) + "|",
    ]
    for p, row in t4.items():
        for i, (what, key) in enumerate(
            (
                ("finished runs", "finished"),
                ("successes", "successes"),
                ("cut off", "cut_off"),
                ("success rate", "success_rate"),
            )
        ):
            cells = []
            for s in cols:
                if s not in row:
                    cells.append("–")
                elif key == "success_rate":
                    cells.append("–" if not finite(row[s][key]) else f"{row[s][key] * 100:.0f} %")
                else:
                    cells.append(str(row[s][key]))
            L.append(f"| {planner_name(p) if i == 0 else ''} | {what} | " + " | ".join(cells) + " |")
    per = f"{min(trials)}" if len(trials) == 1 else f"{min(trials)}–{max(trials)}"
    L += [
        "",
        f"Sums over {per} trials per scenario. A run is *finished* when it returned before the deadline "
        "(success or failure); the run still going at the deadline is *cut off*, one per trial and deadline, "
        "and is neither. Success rate = successes / finished runs.",
    ]
    if paper:
        L.append(
            "The paper (600 s, 10 trials, with obstacles): CA-RRT 321 of 492 runs succeeded (65 %), CEPP 4 "
            "of 358 (1 %), the proposed 117 of 124 (94 %)."
        )
    return L + [""]


def _ordering_lines(od: dict, budgets: list[str], planners: list[str], label: str) -> list[str]:
    claims = od["claims"]
    if not claims:
        return []
    shown = [p for p in ("b-rrt", "ca-rrt", "cepp", "ce-rrt") if p in planners] + [
        p for p in planners if p not in ("b-rrt", "ca-rrt", "cepp", "ce-rrt")
    ]

    def claim_txt(c) -> str:
        return " < ".join([SHORT_NAMES.get(c[0][0], c[0][0])] + [SHORT_NAMES.get(hi, hi) for _, hi in c])

    L = [f"### Scenarios {label}", ""]
    for col, what, digits in (("best_mean_cost", "J / T", 4), ("min_cost", "J", 2)):
        summ = od["summary"][col]
        L.append(
            f"**{what}**: "
            + "; ".join(
                f"{claim_txt(s['claim'])} holds in {s['holds']} of {s['evaluated']} (scenario, deadline) cells"
                for s in summ
            )
            + "."
        )
        L.append("")
        L += [
            "| deadline | scenario | "
            + " | ".join(SHORT_NAMES.get(p, p) for p in shown)
            + " | "
            + " | ".join(claim_txt(c) for c in claims)
            + " |",
            "|---" * (2 + len(shown) + len(claims)) + "|",
        ]
        for b in budgets:
            for s, cell in od["cells"][col][b].items():
                vals = [
                    f"{_f(cell['planners'][p]['mean'], digits)} ({cell['planners'][p]['n']}/"
                    f"{cell['planners'][p]['of']})"
                    for p in shown
                ]
                verdicts = []
                for v in cell["claims"]:
                    if v is None:
                        verdicts.append("n/a")
                        continue
                    ms = ", ".join(
                        f"{_pct(m['rel'])}" + (f" ({m['z']:.1f} se)" if finite(m["z"]) else "") for m in v["margins"]
                    )
                    verdicts.append(f"{'yes' if v['holds'] else '**no**'}: {ms}")
                L.append(f"| {b} | {s} | " + " | ".join(vals) + " | " + " | ".join(verdicts) + " |")
        L.append("")
    return L


def report_markdown(tb: dict[str, Any], figures: list[str]) -> str:
    budgets = tb["budgets"]
    last = budgets[-1] if budgets else None
    L = _header(tb)
    for (gname, _g, label), num in zip(GROUPS, ("I", "II"), strict=True):
        t = tb[f"table_best_mean_cost_{gname}"]
        if not any(c["of"] for row in t.values() for c in row.values()):
            continue
        L += [f"## Table {num}: average best J / T, scenarios {label}", ""]
        L += _cost_table(t, budgets, 4)
        L += [
            "",
            "J / T (cost units per s), mean ± 1 std over the trials with a success by the deadline; "
            "(n/N): trials covered of all trials of the group.",
            "",
            f"### Table {num}-paired: the same trials at every deadline",
            "",
        ]
        L += _paired_table(tb[f"table_best_mean_cost_{gname}_paired"], budgets, 4)
        L += [
            "",
            "Only the trials with a success by every deadline (each planner its own; trials: how many).",
            "",
            f"### Table {num}b: average J of the same best runs (cost units x s), scenarios {label}",
            "",
        ]
        L += _cost_table(tb[f"table_best_cost_{gname}"], budgets, 2)
        L += ["", f"### Table {num}b-paired", ""]
        L += _paired_table(tb[f"table_best_cost_{gname}_paired"], budgets, 2)
        L.append("")
    for gname, _g, label in reversed(GROUPS):
        if not any(v.get("n") for v in tb[f"table3_{gname}"].values()):
            continue
        L += _table3_lines(tb[f"table3_{gname}"], label, True)
        L += _table3_lines(tb[f"table3_mean_{gname}"], label, False)
    for gname, _g, label in reversed(GROUPS):
        L += _table4_lines(tb[f"table4_{gname}"], label, last, paper=gname == "obstacles")
    orders = [_ordering_lines(tb[f"ordering_{g}"], budgets, tb["planners"], label) for g, _n, label in GROUPS]
    if any(orders):
        L += [
            "## Ordering per scenario: CE-RRT < CA-RRT < B-RRT (and CE-RRT < CEPP without obstacles)",
            "",
            "Per deadline and scenario: each planner's mean best value (trials with a success / all trials), "
            "and whether the claim holds. Each metric takes its own best run: J / T the run with the lowest "
            "J / T (as Tables I–II), J the run with the lowest J. Margins: (higher − lower) / higher for each "
            "step of the claim, and that difference in standard errors of the difference of the two means "
            f"(se; shown when both cover at least {MIN_TRIALS_FOR_SE} trials). n/a: a planner has no success "
            "there.",
            "",
        ]
        for lines in orders:
            L += lines
    mj = tb["mujoco"]
    if mj:
        L += [
            "## MuJoCo closed loop: every trial's best plan executed",
            "",
            "| planner | plans | J_sim / J_plan | RMS tracking error (m) | max error (m) | reached goal | collisions |",
            "|---|---|---|---|---|---|---|",
        ]
        for p, v in mj.items():
            L.append(
                f"| {planner_name(p)} | {v['n']} | {_f(v['J_sim_over_J_plan'], 4)} | {_f(v['rms_error_m'], 4)} | "
                f"{_f(v['max_error_m'], 4)} | {v['reached_goal'] * 100:.0f} % | {v['collisions']} |"
            )
        L.append("")
    sc = tb["scenarios"]
    if sc:
        L += [
            "## Reference per scenario",
            "",
            "| scenario | lower bound J | rule | lattice J | lattice J / T | "
            f"J / T, {LOOPS} loops added | loop limit | J / T floor | length (m) | gap % | wall s |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for s, v in sorted(sc.items()):
            lo = tb["loiter"].get(s, {})
            L.append(
                f"| {s} | {_f(v['lower_bound'], 3)} | {v['lower_bound_rule']} | {_f(v['ref_cost'], 3)} | "
                f"{_f(v['ref_mean_cost'])} | {_f(lo.get('mean_cost_loops'))} | {_f(lo.get('mean_cost_limit'))} "
                f"| {_f(tb['jt_floor'].get(s))} | {_f(v['ref_length'], 1)} | {_f(v['ref_gap_percent'], 2)} | "
                f"{_f((v['ref_wall_s'] or 0) + (v['bound_wall_s'] or 0), 1)} |"
            )
        loop_s = next((lo["loop_s"] for lo in tb["loiter"].values()), None)
        L += [
            "",
            "Lower bound: fast marching on the eikonal equation (no turning limit), a bound on every "
            "planner's J. Gap: lattice J over the bound. Loops added: the lattice plan with "
            f"{LOOPS} closed circles" + (f" of {loop_s:.1f} s" if loop_s else "") + " inserted where a circle "
            "costs least on its route (still feasible, still ending in the goal disk); loop limit: its J / T "
            "with ever more loops. J / T floor: alpha + min C_map over the free space, below every feasible "
            "trajectory's J / T. Each loop raises J; where a loop's mean cost is below the plan's J / T, it lowers "
            "J / T.",
            "",
        ]
    if figures:
        L += ["## Figures", ""] + [f"![{f}]({f})" for f in figures]
    return "\n".join(L) + "\n"
