"""The two ways a command ends early that are not bugs: a bad input (exit code 2) and no plan (exit code 1)."""

from __future__ import annotations

__all__ = ["EXIT_USAGE", "NoPlanError", "UsageError"]

EXIT_USAGE = 2


class UsageError(Exception):
    """A bad command line or input file; the message is one line."""


class NoPlanError(Exception):
    """The planner found nothing to execute (exit 1, not a usage error)."""
