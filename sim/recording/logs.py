"""Read costaware recordings (``.rrd``) without a display, with ``rerun.chunk.RrdReader``.

Functions behind ``costaware logs list [DIR]`` (:func:`list_recordings`, :func:`format_list`) and
``costaware logs show FILE [--json]`` (:func:`show_recording`, :func:`format_show`), and helper readers
that return the logged data of one entity (:func:`read_scalars`, :func:`read_transforms`,
:func:`read_points`, :func:`read_text`, :func:`read_json`, :func:`read_any_values`,
:func:`read_grid_map`, :func:`read_costmap`, :func:`read_line_strips`, :func:`read_component`); the entity
hierarchy is documented in docs/recording.md.

A file that is missing, not a Rerun recording, or truncated (no footer / manifest) raises
:class:`RecordingReadError`, a ValueError with a one-line message.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from planner.util.files import input_problem

__all__ = [
    "RecordingReadError",
    "format_list",
    "format_show",
    "list_recordings",
    "open_store",
    "read_any_values",
    "read_component",
    "read_costmap",
    "read_grid_map",
    "read_json",
    "read_line_strips",
    "read_points",
    "read_scalars",
    "read_text",
    "read_transforms",
    "show_recording",
]


class RecordingReadError(ValueError):
    """A file that cannot be read as a complete recording; ``str(err)`` is one line naming the file."""


# ------------------------------------------------------------------------------------------- opening
def open_store(path: str | Path):
    """Open ``path`` as a :class:`rerun.chunk.LazyStore` (manifest read, chunks loaded on demand)."""
    import rerun as rr

    path = Path(path)
    problem = input_problem(path)  # a FIFO, a folder, a broken link: said, never opened
    if problem:
        raise RecordingReadError(f"{path}: {problem}")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "no footer" warning: reported as an error below
            reader = rr.chunk.RrdReader(path)
            if not reader.recordings():
                raise RecordingReadError(f"{path}: not a recording (the file holds no recording store)")
            store = reader.store()
    except RecordingReadError:
        raise
    except Exception as exc:  # noqa: BLE001 - the reader raises RuntimeError / ValueError / others
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        msg = msg.replace(f"Failed to read RRD file at {path}: ", "")
        raise RecordingReadError(f"{path}: not a complete Rerun recording ({msg})") from None
    return store


def _chunks(store, entity: str | None = None) -> list:
    stream = store.stream()
    if entity is not None:
        stream = stream.filter(content=_norm(entity))
    try:
        return list(stream.to_chunks())
    except Exception as exc:  # noqa: BLE001 - corrupt chunk payloads
        raise RecordingReadError(f"cannot decode the recording's chunks: {str(exc).splitlines()[0]}") from None


def _norm(entity: str) -> str:
    return "/" + entity.strip("/")


def _store(src) -> Any:
    return open_store(src) if isinstance(src, str | Path) else src


def _time_values(col) -> np.ndarray:
    """An index column as float seconds (durations / timestamps) or int sequence numbers."""
    import pyarrow as pa

    t = col.type
    if pa.types.is_duration(t) or pa.types.is_timestamp(t):
        unit = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}[t.unit]
        return col.cast(pa.int64()).to_numpy(zero_copy_only=False).astype(float) * unit
    return col.to_numpy(zero_copy_only=False)


def _component_rows(src, entity: str, component: str, timeline: str | None):
    """(times or None, list of per-row pyarrow list scalars) of ``component`` on ``entity``, time-sorted."""
    store = _store(src)
    times, rows = [], []
    found = False
    for ch in _chunks(store, entity):
        if ch.entity_path != _norm(entity):
            continue
        rb = ch.to_record_batch()
        if component not in rb.schema.names:
            continue
        found = True
        col = rb.column(component)
        if timeline is not None and not ch.is_static:
            if timeline not in rb.schema.names:
                continue
            times.append(_time_values(rb.column(timeline)))
        elif timeline is not None and ch.is_static:
            continue
        rows.extend(col.to_pylist())
    if not found:
        raise KeyError(f"{entity}: no component {component!r} in the recording")
    if timeline is None:
        return None, rows
    t = np.concatenate(times) if times else np.zeros(0)
    order = np.argsort(t, kind="stable")
    return t[order], [rows[i] for i in order]


# ------------------------------------------------------------------------------------------- readers
def read_scalars(src, entity: str, timeline: str = "sim_time") -> tuple[np.ndarray, np.ndarray]:
    """(times (N,), values (N,) or (N, K)) of a Scalars entity on ``timeline`` (durations in s)."""
    t, rows = _component_rows(src, entity, "Scalars:scalars", timeline)
    vals = np.array([r if r is not None else [np.nan] for r in rows], dtype=float)
    if vals.ndim == 2 and vals.shape[1] == 1:
        vals = vals[:, 0]
    return t, vals


def read_transforms(src, entity: str, timeline: str = "sim_time") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(times (N,), translation (N, 3), yaw (N,)) of a Transform3D entity (yaw from the quaternion)."""
    t, tr = _component_rows(src, entity, "Transform3D:translation", timeline)
    t2, q = _component_rows(src, entity, "Transform3D:quaternion", timeline)
    trans = np.array([r[0] for r in tr], dtype=float)
    quat = np.array([r[0] for r in q], dtype=float)  # x, y, z, w
    x, y, z, w = quat.T
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    if len(t) != len(t2) or not np.array_equal(t, t2):
        raise RecordingReadError(f"{entity}: translation and rotation rows do not match")
    return t, trans, yaw


def read_points(src, entity: str, timeline: str | None = "sim_time") -> tuple[np.ndarray | None, list[np.ndarray]]:
    """(times or None, list of (K_i, 2 or 3) position arrays) of a Points2D/3D entity."""
    store = _store(src)
    comp = _first_component(store, entity, ("Points3D:positions", "Points2D:positions"))
    t, rows = _component_rows(store, entity, comp, timeline)
    return t, [np.array(r, dtype=float) for r in rows]


def read_line_strips(src, entity: str, timeline: str | None = None) -> tuple[np.ndarray | None, list[list]]:
    """(times or None, per row a list of (L, 3) strips) of a LineStrips3D/2D entity (static if no timeline)."""
    store = _store(src)
    comp = _first_component(store, entity, ("LineStrips3D:strips", "LineStrips2D:strips"))
    t, rows = _component_rows(store, entity, comp, timeline)
    return t, [[np.array(s, dtype=float) for s in (r or [])] for r in rows]


def read_text(src, entity: str) -> str:
    """The static TextDocument text of ``entity``."""
    _, rows = _component_rows(src, entity, "TextDocument:text", None)
    return rows[-1][0]


def read_json(src, entity: str) -> Any:
    """A static JSON TextDocument (e.g. /info/meta, /info/summary) parsed."""
    return json.loads(read_text(src, entity))


def read_any_values(src, entity: str) -> dict[str, Any]:
    """Static AnyValues of ``entity``: {name: value (scalar or list)}."""
    store = _store(src)
    out: dict[str, Any] = {}
    for ch in _chunks(store, entity):
        if ch.entity_path != _norm(entity) or not ch.is_static:
            continue
        rb = ch.to_record_batch()
        for f in rb.schema:
            meta = f.metadata or {}
            if meta.get(b"rerun:kind") != b"data" or meta.get(b"rerun:archetype"):
                continue
            val = rb.column(f.name).to_pylist()[-1]
            out[f.name.split(":")[-1]] = val[0] if isinstance(val, list) and len(val) == 1 else val
    return out


def read_grid_map(src, entity: str = "/world/costmap") -> dict[str, Any]:
    """The static GridMap: {"width", "height", "cell_size", "translation", "data" (height, width) array}."""
    store = _store(src)
    _, data = _component_rows(store, entity, "GridMap:data", None)
    _, fmt = _component_rows(store, entity, "GridMap:format", None)
    _, cell = _component_rows(store, entity, "GridMap:cell_size", None)
    _, trans = _component_rows(store, entity, "GridMap:translation", None)
    f = fmt[-1][0]
    blob = data[-1][0]
    # rerun ChannelDatatype codes
    codes = {
        6: np.uint8,
        7: np.int8,
        8: np.uint16,
        9: np.int16,
        10: np.uint32,
        11: np.int32,
        12: np.uint64,
        13: np.int64,
        33: np.float16,
        34: np.float32,
        35: np.float64,
    }
    np_type = codes.get(f.get("channel_datatype") or 6, np.uint8)
    arr = np.frombuffer(bytes(blob), dtype=np_type).reshape(int(f["height"]), int(f["width"]))
    return {
        "width": int(f["width"]),
        "height": int(f["height"]),
        "cell_size": float(cell[-1][0]),
        "translation": list(trans[-1][0]),
        "data": arr,
        "format": f,
    }


def read_costmap(src, entity: str = "/world/costmap") -> dict[str, Any]:
    """The cost map as the planner sees it: {"grid" (ny, nx) C_map with grid[iy, ix] and iy = 0 at y_min,
    "extent" (xmin, xmax, ymin, ymax) of the nodes in m, "value_range" (min, max), "hx", "hy" (m)}.

    Reads both layouts: format 2 (F32 cells, rows top-down, C_map itself or normalised to [0, 1]) and format 1
    (U8 cells scaled over the value range, rows bottom-up).
    """
    store = _store(src)
    g = read_grid_map(store, entity)
    av = read_any_values(store, entity)
    lo, hi = float(av["value_min"]), float(av["value_max"])
    data = g["data"].astype(float)
    if av.get("rows") == "top_down":
        data = data[::-1]
    if g["data"].dtype == np.uint8:
        grid = lo + data / 255.0 * (hi - lo)
    elif av.get("display") == "normalised":
        grid = lo + data * (hi - lo)
    else:
        grid = data
    return {
        "grid": grid,
        "extent": tuple(float(v) for v in av["extent"]),
        "value_range": (lo, hi),
        "hx": float(av["hx"]),
        "hy": float(av["hy"]),
    }


def read_component(src, entity: str, component: str, timeline: str | None = None) -> tuple[np.ndarray | None, list]:
    """(times or None, rows) of one component (e.g. ``"Cylinders3D:radii"``) of ``entity``; each row is the
    list of that row's values. ``timeline`` None: every row, static or not; else the rows on that timeline."""
    return _component_rows(src, entity, component, timeline)


def _first_component(store, entity: str, names: tuple[str, ...]) -> str:
    for ch in _chunks(store, entity):
        if ch.entity_path == _norm(entity):
            cols = ch.to_record_batch().schema.names
            for n in names:
                if n in cols:
                    return n
    raise KeyError(f"{entity}: none of {', '.join(names)} in the recording")


# ------------------------------------------------------------------------------------------- show / list
def _entity_table(store) -> tuple[list[dict[str, Any]], dict[str, list[float]]]:
    ents: dict[str, dict[str, Any]] = {}
    ranges: dict[str, list[float]] = {}
    for ch in _chunks(store):
        path = ch.entity_path
        if path.startswith("/__properties"):
            continue
        e = ents.setdefault(path, {"entity": path, "static": False, "rows": 0, "components": [], "timelines": {}})
        rb = ch.to_record_batch()
        for f in rb.schema:
            meta = f.metadata or {}
            if meta.get(b"rerun:kind") == b"data" and f.name not in e["components"]:
                e["components"].append(f.name)
        if ch.is_static:
            e["static"] = True
            continue
        e["rows"] += ch.num_rows
        for tl in ch.timeline_names:
            if tl not in rb.schema.names or ch.num_rows == 0:
                continue
            tv = _time_values(rb.column(tl))
            lo, hi = float(np.min(tv)), float(np.max(tv))
            for rng in (e["timelines"].setdefault(tl, [lo, hi]), ranges.setdefault(tl, [lo, hi])):
                rng[0], rng[1] = min(rng[0], lo), max(rng[1], hi)
    return sorted(ents.values(), key=lambda d: d["entity"]), ranges


def _safe_json(store, entity: str) -> Any:
    try:
        return read_json(store, entity)
    except (KeyError, ValueError, IndexError, TypeError):
        return None


def show_recording(path: str | Path) -> dict[str, Any]:
    """What ``costaware logs show FILE --json`` prints.

    Returns {"path", "size_bytes", "blueprint" (a default layout is stored), "meta" (the /info/meta dict
    or None), "summary" (the /info/summary dict or None), "timelines" {name: [min, max]} (s for sim_time
    and plan_time, steps for plan_step),
    "entities" [{"entity", "static", "rows", "components", "timelines"}]}.
    Raises :class:`RecordingReadError` for a missing, foreign or truncated file.
    """
    import rerun as rr

    path = Path(path)
    store = open_store(path)
    entities, ranges = _entity_table(store)
    has_blueprint = bool(rr.chunk.RrdReader(path).blueprints())
    return {
        "path": str(path),
        "size_bytes": path.stat().st_size,
        "blueprint": has_blueprint,
        "meta": _safe_json(store, "/info/meta"),
        "summary": _safe_json(store, "/info/summary"),
        "timelines": ranges,
        "entities": entities,
    }


def _meta_from_name(path: Path) -> dict[str, Any]:
    parts = path.stem.split("__")
    out: dict[str, Any] = {}
    if len(parts) == 4 and parts[2].startswith("seed"):
        out = {"scenario": parts[0], "planner": parts[1], "created_utc": parts[3].split("-")[0]}
        try:
            out["seed"] = int(parts[2][4:])
        except ValueError:
            pass
    return out


def list_recordings(directory: str | Path = "logs") -> list[dict[str, Any]]:
    """Every ``*.rrd`` in ``directory`` (not recursive), newest first by file time.

    Each row: {"path", "file", "scenario", "planner", "seed", "created_utc", "result", "size_bytes", "error"};
    the metadata comes from the file's /info/meta (falling back to the file name); ``error`` is None, or the
    one-line reason the file is not a readable recording (such files are listed, not skipped). Raises
    :class:`RecordingReadError` if ``directory`` is not a folder.
    """
    directory = Path(directory)
    problem = input_problem(directory, folder=True)
    if problem:
        raise RecordingReadError(f"{directory}: {problem}")
    files = [p for p in directory.glob("*.rrd") if p.is_file() and not p.name.startswith(".")]
    files.sort(key=lambda p: (p.stat().st_mtime, p.name), reverse=True)
    rows = []
    for p in files:
        row: dict[str, Any] = {
            "path": str(p),
            "file": p.name,
            "scenario": None,
            "planner": None,
            "seed": None,
            "created_utc": None,
            "result": None,
            "size_bytes": p.stat().st_size,
            "error": None,
        }
        row.update(_meta_from_name(p))
        try:
            store = open_store(p)
            meta = _safe_json(store, "/info/meta") or {}
            for k in ("scenario", "planner", "seed", "created_utc", "result"):
                if meta.get(k) is not None:
                    row[k] = meta[k]
            _chunks(store)  # decode every chunk: a file damaged mid-way is reported, not listed as fine
        except RecordingReadError as exc:
            row["error"] = f"{p}: {exc}" if str(p) not in str(exc) else str(exc)
        rows.append(row)
    return rows


def _size(n: int) -> str:
    return f"{n / 1e6:.1f} MB" if n >= 1e5 else f"{n / 1e3:.0f} kB"


def format_list(rows: list[dict[str, Any]]) -> str:
    """The table ``costaware logs list`` prints."""
    if not rows:
        return "no recordings"
    lines = [f"{'scenario':<18} {'planner':<12} {'seed':>5} {'date (UTC)':<20} {'result':<8} {'size':>8}  file"]
    for r in rows:
        result = "BROKEN" if r["error"] else (r["result"] or "?")
        seed = "" if r["seed"] is None else str(r["seed"])
        lines.append(
            f"{r['scenario'] or '?':<18} {r['planner'] or '?':<12} {seed:>5} {r['created_utc'] or '?':<20} "
            f"{result:<8} {_size(r['size_bytes']):>8}  {r['file']}"
        )
    return "\n".join(lines)


def format_show(info: dict[str, Any]) -> str:
    """The text ``costaware logs show FILE`` prints."""
    meta = info.get("meta") or {}
    lines = [
        f"{info['path']}: {_size(info['size_bytes'])}, scenario {meta.get('scenario', '?')}, planner "
        f"{meta.get('planner', '?')}, seed {meta.get('seed', '?')}, {meta.get('created_utc', '?')}, "
        f"result {meta.get('result', '?')}"
    ]
    for tl, (lo, hi) in sorted(info["timelines"].items()):
        lines.append(f"timeline {tl}: {lo:g} .. {hi:g}")
    lines.append("entities:")
    for e in info["entities"]:
        when = (
            "static"
            if e["static"] and not e["rows"]
            else ", ".join(f"{tl} {lo:g}..{hi:g}" for tl, (lo, hi) in e["timelines"].items())
        )
        rows = f"{e['rows']} rows" if e["rows"] else ""
        comps = ", ".join(dict.fromkeys(c.split(":")[0] for c in e["components"]))
        lines.append(f"  {e['entity']:<40} {comps:<24} {rows:>11}  {when}")
    if info.get("summary") is not None:
        lines.append("summary:")
        lines.append(json.dumps(info["summary"], indent=2))
    return "\n".join(lines)
