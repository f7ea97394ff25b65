"""A deadline-protocol result shared by the recording tests."""

from __future__ import annotations

import math

from planner.model.result import PlanResult
from planner.protocol import ProtocolResult, RunRecord


def three_run_protocol(plan: PlanResult) -> ProtocolResult:
    """Three runs: a success, a failure, a better success (``plan``); the protocol stops at 3.5 s."""
    runs = [
        RunRecord(0, (7, 0), 0.0, 1.0, True, 40.0, 0.8, False),
        RunRecord(1, (7, 1), 1.0, 2.0, False, math.inf, math.inf, False),
        RunRecord(2, (7, 2), 2.0, 3.0, True, 35.0, 0.7, False),
    ]
    return ProtocolResult(
        planner="test-planner",
        trial_seed=7,
        key="cost",
        best=plan,
        best_index=2,
        runs=runs,
        best_so_far=[(1.0, 40.0), (3.0, 35.0)],
        deadline_s=3.5,
        elapsed_s=3.5,
    )
