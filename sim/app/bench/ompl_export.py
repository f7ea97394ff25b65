"""Export a sweep's results for OMPL's benchmark tools (Planner Arena, ``ompl_benchmark_statistics.py``).

Two outputs, written into ``<results dir>/ompl/``:

- ``<experiment>.log``: one OMPL benchmark log per (scenario, budget) experiment, in the text format that
  ``ompl_benchmark_statistics.py`` parses (``OMPL version ...``, ``Experiment ...``, setup/cpuinfo blocks,
  planners, per-run properties, per-run progress);
- ``benchmark.db``: the SQLite database that script would build from those logs: tables ``experiments``,
  ``plannerConfigs``, ``enums``, ``runs`` (one column per run property, spaces replaced by ``_``) and
  ``progress`` (runid, time, best_cost), so Planner Arena can open it directly.

Mapping: an OMPL *experiment* = one scenario at one budget (name ``<scenario>_<budget>``, time limit = the
deadline, run count = trials); a *planner* = ``costaware_<planner>`` plus the reference
``costaware_lattice-astar`` (one run); a *run* = one trial, with properties ``time REAL`` (the budget used,
s), ``solved BOOLEAN``, ``best cost REAL`` (J / T of the best plan, the ranking key), ``cost J REAL``,
``solution length REAL`` (m), ``time to best REAL`` (s), ``protocol runs INTEGER`` (runs started),
``protocol successes INTEGER``, ``protocol cut off INTEGER`` (runs the deadline stopped; finished runs are
the difference), ``seed INTEGER``, ``J sim REAL``, ``tracking rms error REAL``; progress rows are the best
J / T each time it improved (``time REAL``, ``best cost REAL``).
"""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path
from typing import Any

from sim.app.bench.sweep import RESULTS_NAME

__all__ = ["export_ompl", "RUN_PROPERTIES"]

RUN_PROPERTIES = [
    ("time", "REAL"),
    ("solved", "BOOLEAN"),
    ("best cost", "REAL"),
    ("cost J", "REAL"),
    ("solution length", "REAL"),
    ("time to best", "REAL"),
    ("protocol runs", "INTEGER"),
    ("protocol successes", "INTEGER"),
    ("protocol cut off", "INTEGER"),
    ("seed", "INTEGER"),
    ("J sim", "REAL"),
    ("tracking rms error", "REAL"),
]
PROGRESS_PROPERTIES = [("time", "REAL"), ("best cost", "REAL")]


def _experiments(conn: sqlite3.Connection) -> list[dict[str, Any]]:
    conn.row_factory = sqlite3.Row
    meta = {r["key"]: r["value"] for r in conn.execute("SELECT key, value FROM meta")}
    config = json.loads(meta["config"])
    machine = json.loads(meta.get("machine", "{}"))
    versions = json.loads(meta.get("versions", "{}"))
    scen = {r["scenario"]: dict(r) for r in conn.execute("SELECT * FROM scenarios")}
    trials = {(r["scenario"], r["planner"], r["trial"]): dict(r) for r in conn.execute("SELECT * FROM trials")}
    runs: dict[tuple, list] = {}
    for r in conn.execute("SELECT * FROM runs ORDER BY scenario, planner, trial, k"):
        runs.setdefault((r["scenario"], r["planner"], r["trial"]), []).append(dict(r))
    res = [dict(r) for r in conn.execute("SELECT * FROM results ORDER BY scenario, deadline_s, planner, trial")]
    exps: dict[tuple, dict[str, Any]] = {}
    for r in res:
        ek = (r["scenario"], r["budget"])
        if ek not in exps:
            limit = r["deadline_s"] if r["deadline_s"] is not None else 0.0
            exps[ek] = {
                "name": f"{r['scenario']}_{r['budget']}",
                "timelimit": limit,
                "runcount": config["trials"],
                "hostname": machine.get("hostname", "unknown"),
                "date": meta.get("created", ""),
                "seed": config.get("base_seed", 0),
                "version": versions.get("costaware", "0.0.0"),
                "cpuinfo": machine.get("cpu", ""),
                "setup": (scen.get(r["scenario"], {}).get("toml") or f"scenario {r['scenario']}\n"),
                "planners": {},
            }
        t = trials[(r["scenario"], r["planner"], r["trial"])]
        budget = r["deadline_s"]
        best_end = None
        progress, best = [], None
        for run in runs.get((r["scenario"], r["planner"], r["trial"]), []):
            if run["success"] and (budget is None or run["end_s"] <= budget):
                if best is None or run["mean_cost"] < best:
                    best = run["mean_cost"]
                    progress.append((run["end_s"], run["mean_cost"]))
                    best_end = run["end_s"]
        used = (
            budget
            if budget is not None
            else max((x["end_s"] for x in runs.get((r["scenario"], r["planner"], r["trial"]), [])), default=0.0)
        )
        is_last = budget is None or budget == t["horizon_s"]
        row = [
            used,
            int(r["best_cost"] is not None),
            r["best_mean_cost"],
            r["best_cost"],
            r["best_length"],
            best_end,
            r["n_runs"],
            r["n_success"],
            r["n_unfinished"],
            t["seed"],
            t["J_sim"] if is_last else None,
            t["sim_rms_error_m"] if is_last else None,
        ]
        pl = exps[ek]["planners"].setdefault(
            f"costaware_{r['planner']}",
            {
                "settings": [
                    f"planner = {r['planner']}",
                    f"trials = {config['trials']}",
                    f"budget = {r['budget']}",
                    f"key = {config.get('key', 'mean_cost')}",
                ],
                "runs": [],
                "progress": [],
            },
        )
        pl["runs"].append(row)
        pl["progress"].append(progress)
    for (s, _b), e in exps.items():
        ref = scen.get(s)
        if ref:
            e["planners"]["costaware_lattice-astar"] = {
                "settings": ["planner = lattice-astar", "reference = yes", f"lower bound J = {ref['lower_bound']}"],
                "runs": [
                    [
                        (ref["ref_wall_s"] or 0.0),
                        ref["ref_success"],
                        ref["ref_mean_cost"],
                        ref["ref_cost"],
                        ref["ref_length"],
                        ref["ref_wall_s"],
                        1,
                        ref["ref_success"],
                        0,
                        0,
                        ref["ref_J_sim"],
                        ref["ref_sim_rms_error_m"],
                    ]
                ],
                "progress": [[]],
            }
    conn.row_factory = None
    return list(exps.values())


def _v(x: Any) -> str:
    if x is None:
        return ""
    if isinstance(x, float):
        return repr(x)
    return str(x)


def _write_log(e: dict[str, Any], path: Path) -> None:
    L = [
        f"costaware version {e['version']}",
        f"Experiment {e['name']}",
        f"Running on {e['hostname']}",
        f"Starting at {e['date']}",
        "<<<|",
        e["setup"].rstrip("\n"),
        "|>>>",
        "<<<|",
        e["cpuinfo"],
        "|>>>",
        f"{e['seed']} is the random seed",
        f"{float(e['timelimit'])} seconds per run",
        "0 MB per run",
        f"{e['runcount']} runs per planner",
        "0 seconds spent to collect the data",
        "0 enum types",
        f"{len(e['planners'])} planners",
    ]
    for name, pl in e["planners"].items():
        L += [name, f"{len(pl['settings'])} common properties"] + pl["settings"]
        L += [f"{len(RUN_PROPERTIES)} properties for each run"] + [f"{n} {t}" for n, t in RUN_PROPERTIES]
        L += [f"{len(pl['runs'])} runs"] + ["".join(f"{_v(x)}; " for x in row) for row in pl["runs"]]
        L += [f"{len(PROGRESS_PROPERTIES)} progress properties for each run"]
        L += [f"{n} {t}" for n, t in PROGRESS_PROPERTIES]
        L += [f"{len(pl['progress'])} runs"]
        L += ["".join(f"{_v(t)},{_v(c)},;" for t, c in prog) for prog in pl["progress"]]
        L.append(".")
    path.write_text("\n".join(L) + "\n")


def _col(name: str) -> str:
    return name.replace(" ", "_")


def _write_db(exps: list[dict[str, Any]], path: Path) -> None:
    if path.exists():
        path.unlink()
    conn = sqlite3.connect(str(path))
    c = conn.cursor()
    c.executescript("""CREATE TABLE experiments (id INTEGER PRIMARY KEY AUTOINCREMENT, name VARCHAR(512),
        totaltime REAL, timelimit REAL, memorylimit REAL, runcount INTEGER, version VARCHAR(128),
        hostname VARCHAR(1024), cpuinfo TEXT, date DATETIME, seed VARCHAR(24), setup TEXT);
        CREATE TABLE plannerConfigs (id INTEGER PRIMARY KEY AUTOINCREMENT, name VARCHAR(512) NOT NULL,
        settings TEXT);
        CREATE TABLE enums (name VARCHAR(512), value INTEGER, description TEXT, PRIMARY KEY (name, value));
        CREATE TABLE runs (id INTEGER PRIMARY KEY AUTOINCREMENT, experimentid INTEGER, plannerid INTEGER,
        FOREIGN KEY (experimentid) REFERENCES experiments(id) ON DELETE CASCADE,
        FOREIGN KEY (plannerid) REFERENCES plannerConfigs(id) ON DELETE CASCADE);
        CREATE TABLE progress (runid INTEGER, time REAL, PRIMARY KEY (runid, time),
        FOREIGN KEY (runid) REFERENCES runs(id) ON DELETE CASCADE);""")
    for n, t in RUN_PROPERTIES:
        c.execute(f"ALTER TABLE runs ADD {_col(n)} {t}")
    c.execute("ALTER TABLE progress ADD best_cost REAL")
    cols = ["experimentid", "plannerid"] + [_col(n) for n, _ in RUN_PROPERTIES]
    for e in exps:
        c.execute(
            "INSERT INTO experiments (name, totaltime, timelimit, memorylimit, runcount, version, hostname, "
            "cpuinfo, date, seed, setup) VALUES (?,?,?,?,?,?,?,?,?,?,?)",
            (
                e["name"],
                0.0,
                float(e["timelimit"]),
                0.0,
                e["runcount"],
                f"costaware {e['version']}",
                e["hostname"],
                e["cpuinfo"],
                e["date"],
                str(e["seed"]),
                e["setup"],
            ),
        )
        eid = c.lastrowid
        for name, pl in e["planners"].items():
            settings = "".join(s + "\n;" for s in pl["settings"])
            row = c.execute("SELECT id FROM plannerConfigs WHERE name=? AND settings=?", (name, settings)).fetchone()
            if row is None:
                c.execute("INSERT INTO plannerConfigs VALUES (?,?,?)", (None, name, settings))
                pid = c.lastrowid
            else:
                pid = row[0]
            for vals, prog in zip(pl["runs"], pl["progress"], strict=True):
                c.execute(
                    f"INSERT INTO runs ({','.join(cols)}) VALUES ({','.join('?' * len(cols))})", [eid, pid] + list(vals)
                )
                rid = c.lastrowid
                for t, v in dict(prog).items():  # one row per distinct time
                    c.execute("INSERT INTO progress (runid, time, best_cost) VALUES (?,?,?)", (rid, t, v))
    conn.commit()
    conn.close()


def export_ompl(results_dir: str | Path) -> dict[str, Any]:
    """Write ``ompl/<experiment>.log`` files and ``ompl/benchmark.db`` for a sweep; return their paths."""
    d = Path(results_dir)
    src = d / RESULTS_NAME
    if not src.exists():
        raise FileNotFoundError(f"ompl export: no results file {src}")
    conn = sqlite3.connect(str(src))
    try:
        exps = _experiments(conn)
    finally:
        conn.close()
    out = d / "ompl"
    out.mkdir(exist_ok=True)
    logs = []
    for e in exps:
        p = out / f"{e['name']}.log"
        _write_log(e, p)
        logs.append(str(p))
    db = out / "benchmark.db"
    _write_db(exps, db)
    return {"logs": logs, "database": str(db), "experiments": len(exps)}
