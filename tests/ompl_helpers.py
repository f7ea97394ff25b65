"""Misbehaving child processes for the OMPL peers' watchdog tests (imported by the child, so a module)."""

from __future__ import annotations

import os
import time


def hang_child(conn, *args) -> None:
    """Never answers: the watchdog must kill it."""
    time.sleep(3600)


def exit_child(conn, *args) -> None:
    """Dies at once without a word, like a segfault in OMPL."""
    os._exit(3)


def crash_after_first_solution(conn, payload, planner, deadline_wall, seed, params) -> None:
    """The real solver, which dies right after streaming its first solution (an OMPL crash mid-run)."""
    from planner.planners.ompl.worker import solve

    def send(message) -> None:
        conn.send(message)
        os._exit(9)

    solve(payload, planner, deadline_wall, seed, params, send=send)
    os._exit(9)
