"""Write the recording of a validation's ensemble (``.rrd``): the worst trial in full, as a single run's
recording holds it (docs/recording.md), and every trial's chassis path overlaid on the map, failures apart
(the section "The ensemble recording" of docs/recording.md). Written whole or not at all."""

from __future__ import annotations

import datetime as _dt
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from planner.model.result import PlanResult
from planner.model.scenario import Scenario
from sim.execution.execute import SimResult
from sim.recording.record import _log_run, write_rrd
from sim.recording.style import ui
from sim.recording.summary import json_text

__all__ = ["ENSEMBLE_Z", "write_ensemble_recording"]

ENSEMBLE_Z = 0.04  # below the plan and the worst trial's path, above the zones
SUCCESS_RGBA = (70, 130, 220, 90)
FAILURE_RGBA = (230, 40, 40, 230)


def write_ensemble_recording(
    path: str | os.PathLike[str],
    scenario: Scenario,
    plan: PlanResult | None,
    worst: SimResult,
    paths: Sequence[np.ndarray],
    failed: Sequence[bool],
    ensemble: Mapping[str, Any],
    summary: Mapping[str, Any] | None = None,
    params: Mapping[str, Any] | None = None,
) -> Path:
    """Write ``path``: the run recording of the worst trial ``worst`` (with ``plan`` and its ``summary``)
    plus ``/world/ensemble/successes`` and ``/world/ensemble/failures`` (each trial's (x, y) path in
    ``paths``; ``failed`` says which) and ``/info/ensemble`` (JSON of ``ensemble``: the validation's
    statistics). Raises :class:`~sim.recording.record.RecordingWriteError` (one line); nothing is left under
    ``path`` then (:func:`~sim.recording.record.write_rrd`)."""
    created = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")

    def log(rec: rr.RecordingStream) -> None:
        _log_ensemble(rec, paths, failed, ensemble)
        _log_run(rec, scenario, plan, None, worst, summary, scenario.objective.running_cost, params, None, created)

    return write_rrd(path, log)


def _log_ensemble(
    rec: rr.RecordingStream, paths: Sequence[np.ndarray], failed: Sequence[bool], ensemble: Mapping[str, Any]
) -> None:
    rec.log("/info/ensemble", json_text(dict(ensemble)), static=True)
    for name, want, rgba in (("successes", False, SUCCESS_RGBA), ("failures", True, FAILURE_RGBA)):
        strips = [
            np.column_stack([np.asarray(p, dtype=float)[:, :2], np.full(len(p), ENSEMBLE_Z)])
            for p, f in zip(paths, failed, strict=True)
            if bool(f) == want and len(p) > 1
        ]
        radius = ui("tree_edge") if not want else ui("sim_path")
        rec.log(f"/world/ensemble/{name}", rr.LineStrips3D(strips, colors=[rgba], radii=[radius]), static=True)
