"""Progress of long work, reported to whoever is listening: the library counts, the application shows.

Long loops (a cost-map build's likelihood evaluations and solver iterations, a lower bound's solves, a
benchmark's or a validation's tasks) open a :func:`task` and count what they complete in it. Nothing is
shown unless the caller installed a :data:`Reporter` with :func:`reporting` (the ``costaware`` command
installs one drawing progress bars on a terminal, :mod:`sim.app.progress`); without one a task costs a
context-variable lookup. The reporter is held in a :class:`~contextvars.ContextVar`, so it is the one of the
calling thread's context: worker processes and threads started by the work see none, and counting what
they finish is the parent's job. A forked computation (:func:`planner.util.interruptible.call_interruptibly`)
sends its counts back to the parent, which shows them with its reporter.

The package itself shows nothing and does not depend on any display library.
"""

from __future__ import annotations

import contextlib
import contextvars
from collections.abc import Iterator
from contextlib import AbstractContextManager
from typing import Protocol

__all__ = ["SILENT", "Reporter", "Task", "current_reporter", "note", "reporting", "task"]


class Task(Protocol):
    """What a reporter hands to the work for one task: :meth:`update` counts ``n`` more steps done,
    :meth:`describe` sets a short status shown after the count (the latest residual, result, stage)."""

    def update(self, n: int = 1) -> None: ...

    def describe(self, text: str) -> None: ...


class Reporter(Protocol):
    """Opens a task: ``reporter(description, total, unit)`` is a context manager yielding a :class:`Task`;
    ``total`` is None when the number of steps is not known in advance. :meth:`note` shows one line of text
    (a finished step's result) without disturbing the tasks shown."""

    def __call__(self, description: str, total: int | None, unit: str) -> AbstractContextManager[Task]: ...

    def note(self, text: str) -> None: ...


class _Silent:
    """The task of no reporter: counts nothing."""

    def update(self, n: int = 1) -> None:
        pass

    def describe(self, text: str) -> None:
        pass


SILENT: Task = _Silent()  # the task that counts nothing (of no reporter, or of work not worth a bar)
_reporter: contextvars.ContextVar[Reporter | None] = contextvars.ContextVar("costaware_progress", default=None)


def current_reporter() -> Reporter | None:
    """The reporter :func:`reporting` installed in this context, or None."""
    return _reporter.get()


@contextlib.contextmanager
def reporting(reporter: Reporter | None) -> Iterator[None]:
    """Report the progress of the work done inside the block to ``reporter`` (None: to nobody)."""
    token = _reporter.set(reporter)
    try:
        yield
    finally:
        _reporter.reset(token)


@contextlib.contextmanager
def task(description: str, total: int | None = None, unit: str = "steps") -> Iterator[Task]:
    """One task of ``total`` steps of ``unit`` (None: not known in advance), counted by the block with
    ``update``; silent without a reporter."""
    reporter = _reporter.get()
    if reporter is None:
        yield SILENT
        return
    with reporter(description, total, unit) as t:
        yield t


def note(text: str) -> None:
    """One line for the reporter to show (a finished step's result); nothing without a reporter."""
    reporter = _reporter.get()
    if reporter is not None:
        reporter.note(text)
