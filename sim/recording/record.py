"""Write one Rerun recording (``.rrd``) per planning / simulation run, with a layout that reads right.

The file's contents (entities, timelines, views) are documented in docs/recording.md: the modules scene,
timelines, robot and summary log them, blueprint lays them out, and this one writes the file. A recording
appears under its final name only once it is complete and reads back (:func:`planner.util.files.atomic_output`),
so a failure or Ctrl-C never leaves a truncated file there.

Rerun encodes the recording in memory (``RecordingStream.binary_stream``) and this thread writes the bytes
(:func:`write_rrd`): a write that fails (a full disk) raises its OSError here at once. Rerun's own file
sink writes from a thread of its own; on a full disk that thread stopped and ``flush`` then waited for it
for ever, deaf to Ctrl-C and SIGTERM. The bytes are the same encoder's output either way.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import os
import secrets
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import rerun as rr

from planner.model.result import PlanResult
from planner.model.scenario import Scenario
from planner.protocol import ProtocolResult
from planner.util.files import atomic_output, fit_name, output_problem
from sim.execution.execute import RunningCost, SimResult
from sim.recording.blueprint import blueprint
from sim.recording.geometry import layout
from sim.recording.names import slug
from sim.recording.robot import log_robot_info
from sim.recording.scene import log_scene
from sim.recording.summary import json_text, log_inputs, log_legend, log_summary
from sim.recording.timelines import log_planning, log_sim

__all__ = [
    "APPLICATION_ID",
    "FORMAT_VERSION",
    "RecordingWriteError",
    "default_recording_path",
    "write_recording",
    "write_rrd",
]

APPLICATION_ID = "costaware"
FORMAT_VERSION = 2
ENCODE_TIMEOUT_S = 600.0  # rerun's in-memory encoder has this long to hand over the bytes (it takes well under 1 s)
# bytes of a generated recording name: with "-999" (a collision) and atomic_output's temporary name it fits
# the NAME_MAX of every common file system (255; eCryptfs 143)
RECORDING_NAME_BYTES = 128


class RecordingWriteError(ValueError):
    """The recording could not be written (folder missing or unwritable, disk error); one line."""


def default_recording_path(
    scenario_name: str,
    planner: str,
    seed: int,
    logs_dir: str | Path = "logs",
    now: _dt.datetime | None = None,
    suffix: str | None = None,
) -> Path:
    """``<logs_dir>/<scenario>__<planner>__seed<N>__<UTC time>-<suffix>.rrd``.

    The UTC time is ``YYYYmmddTHHMMSS.ffffffZ`` (microseconds) and ``suffix`` six random hex digits (drawn
    when not given), so two runs started together get different names; ``write_recording(...,
    exclusive=True)`` still never replaces an existing file if they collide. A name is at most
    :data:`RECORDING_NAME_BYTES` long, on every file system: a longer scenario name (planner name, seed) is
    cut and ends in ``~`` and 8 hex digits of its hash (:func:`planner.util.files.fit_name`), the same for
    the same name.
    """
    now = now or _dt.datetime.now(_dt.UTC)
    stamp = now.astimezone(_dt.UTC).strftime("%Y%m%dT%H%M%S.%fZ")
    suffix = secrets.token_hex(3) if suffix is None else slug(suffix)[:16]
    tail = f"__{stamp}-{suffix}.rrd"
    rest = f"__{fit_name(slug(planner), 40)}__{fit_name(f'seed{int(seed)}', 24)}{tail}"
    return Path(logs_dir) / f"{fit_name(slug(scenario_name), RECORDING_NAME_BYTES - len(rest))}{rest}"


def write_recording(
    path: str | os.PathLike[str],
    scenario: Scenario,
    plan: PlanResult | None = None,
    protocol: ProtocolResult | None = None,
    sim: SimResult | None = None,
    summary: Mapping[str, Any] | None = None,
    running_cost: RunningCost | None = None,
    params: Mapping[str, Any] | None = None,
    reference: PlanResult | None = None,
    exclusive: bool = False,
) -> Path:
    """Write the recording of one run to ``path`` (its contents: docs/recording.md).

    Args:
        path: the ``.rrd`` file to write; its folder must exist.
        scenario: the scenario that was planned on and executed.
        plan: the plan that was executed (its tree, CE samples in ``extras``, best path).
        protocol: the deadline protocol's result (every run, the best-so-far curve).
        sim: the MuJoCo execution of ``plan``.
        summary: the numbers ``--json`` prints (JSON-able dict).
        running_cost: cost per second at points (N, 2) -> (N,) for the running-cost, J_sim and J_plan series;
            default: the scenario's ``objective.running_cost``.
        params: run parameters (planner, seed, mode, ... as given on the command line), logged as text;
            ``params["planner"]`` and ``params["seed"]`` go into the file's metadata.
        reference: another plan whose path is shown for comparison (e.g. the lattice planner's).
        exclusive: never replace an existing file: if ``path`` exists, write ``<stem>-1.rrd`` (and so on)
            instead (for generated names, see :func:`default_recording_path`); otherwise ``path`` is replaced.

    Returns the final path. Raises :class:`RecordingWriteError` (one line) if the folder is missing or not
    writable, the disk fails or the written file does not read back; no file is left under ``path`` then,
    nor on Ctrl-C.
    """
    if running_cost is None and sim is not None:
        running_cost = scenario.objective.running_cost
    created = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    return write_rrd(
        path,
        lambda rec: _log_run(rec, scenario, plan, protocol, sim, summary, running_cost, params, reference, created),
        exclusive=exclusive,
    )


def write_rrd(path: str | os.PathLike[str], log: Callable[[rr.RecordingStream], None], exclusive: bool = False) -> Path:
    """Write the recording that ``log(rec)`` logs to ``path``, whole or not at all; returns the final path.

    The recording is named after the file's stem, encoded in memory and written here, synced and read back
    (:func:`_verify`). ``exclusive`` as for :func:`write_recording`. Raises :class:`RecordingWriteError`
    (one line) for a missing folder, a failed write (the disk's OSError: a full disk ends the call at once)
    or a file that does not read back; nothing is left under ``path`` then, nor on Ctrl-C.
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    problem = output_problem(path)  # the one output check of every command (planner.util.files)
    if problem:
        raise RecordingWriteError(f"{path}: cannot write the recording: {problem}")
    try:
        with atomic_output(path, exclusive=exclusive) as out:
            rec = rr.RecordingStream(APPLICATION_ID, make_default=False, make_thread_default=False)
            try:
                rec.set_log_tick_enabled(False)  # only the timelines of docs/recording.md
                rec.set_log_time_enabled(False)
                stream = rec.binary_stream()
                rec.send_recording_name(path.stem)
                log(rec)
                data = stream.read(flush=True, flush_timeout_sec=ENCODE_TIMEOUT_S) or b""
            finally:
                with contextlib.suppress(Exception):
                    rec.disconnect()
            with open(out.tmp, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
            del data
            _verify(out.tmp, path)
    except FileExistsError:  # exclusive, and every free name is taken
        raise RecordingWriteError(f"{path}: cannot write the recording: 1000 files of that name exist") from None
    except OSError as exc:  # the folder is not writable, or the disk failed
        raise RecordingWriteError(f"{path}: cannot write the recording in {folder}: {exc.strerror or exc}") from None
    return out.path


def _log_run(
    rec: rr.RecordingStream,
    scenario: Scenario,
    plan: PlanResult | None,
    protocol: ProtocolResult | None,
    sim: SimResult | None,
    summary: Mapping[str, Any] | None,
    running_cost: RunningCost | None,
    params: Mapping[str, Any] | None,
    reference: PlanResult | None,
    created: str,
) -> None:
    """Everything of one run, in the order a reader of the file meets it: metadata and inputs, the static
    scene, the timelines, the summary, and last the layout (which needs the plots' time spans and ranges)."""
    params = dict(params or {})
    rec.log("/info/meta", json_text(_meta(scenario, plan, protocol, sim, summary, params, created)), static=True)
    log_inputs(rec, scenario, plan, params)
    lay = layout(scenario)
    paths = [
        a for a in (plan.states if plan is not None else None, sim.pose if sim is not None else None) if a is not None
    ]
    log_legend(rec, log_scene(rec, scenario, lay, paths))
    log_robot_info(rec, scenario.robot)
    log_planning(rec, plan, protocol, sim, reference)
    ranges = log_sim(rec, scenario, sim, running_cost, lay) if sim is not None else {}
    if summary is not None:
        log_summary(rec, summary)
    sim_end = float(sim.time_s[-1]) if sim is not None and len(sim.time_s) else None
    plan_end = float(protocol.elapsed_s) if protocol is not None else None
    rec.send_blueprint(
        blueprint(
            scenario,
            sim_end_s=sim_end,
            plan_end_s=plan_end,
            ranges=ranges,
            has_plan=plan is not None and plan.tree is not None,
        ),
        make_active=True,
        make_default=True,
    )


def _meta(
    scenario: Scenario,
    plan: PlanResult | None,
    protocol: ProtocolResult | None,
    sim: SimResult | None,
    summary: Mapping[str, Any] | None,
    params: Mapping[str, Any],
    created: str,
) -> dict[str, Any]:
    """The file's metadata (/info/meta): what ``costaware logs list`` shows without reading the rest."""
    return {
        "format": "costaware-recording",
        "format_version": FORMAT_VERSION,
        "scenario": scenario.name,
        "planner": params.get("planner") or (plan.planner if plan is not None else None),
        "seed": params.get("seed"),
        "created_utc": created,
        "result": _result_label(plan, sim, summary),
        "mode": sim.mode if sim is not None else None,
        "has_plan": plan is not None,
        "has_sim": sim is not None,
        "has_protocol": protocol is not None,
    }


def _result_label(plan: PlanResult | None, sim: SimResult | None, summary: Mapping[str, Any] | None) -> str:
    """The run's outcome as far as it went: the simulation's, else the summary's, else the plan's."""
    if sim is not None:
        return "success" if (sim.reached_goal and not sim.collided) else "failure"
    if summary is not None and "success" in summary:
        return "success" if summary["success"] else "failure"
    if plan is not None:
        return "success" if plan.success else "failure"
    return "unknown"


def _verify(tmp: Path, final: Path) -> None:
    """The written file must be a complete recording (footer and manifest present)."""
    try:
        size = tmp.stat().st_size
        store = rr.chunk.RrdReader(tmp).store()
        n = len(store)
    except Exception as exc:  # noqa: BLE001 - the reader raises several types
        raise RecordingWriteError(
            f"{final}: the recording did not read back ({type(exc).__name__}: "
            f"{str(exc).splitlines()[0] if str(exc) else ''}); disk full?"
        ) from None
    if size == 0 or n == 0:
        raise RecordingWriteError(f"{final}: the recording is empty after writing; disk full?")
