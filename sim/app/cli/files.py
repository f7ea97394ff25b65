"""The command line's files: every path a user gives is checked before any work
(:mod:`planner.util.files`: the name's encoding and length, a readable regular file or folder for an
input; for an output, not a folder, in an existing writable folder, or a folder that exists or can be
made), then outputs are written whole or not at all; a problem is one line naming the flag and the path."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from planner.util import files
from planner.util.files import PathError, atomic_output
from sim.app.cli.errors import UsageError

__all__ = ["atomic_write", "check_folder", "check_input", "check_output", "record"]


def check_output(path: str | os.PathLike, flag: str) -> Path:
    """Check, before any work, that the file ``path`` can be written (:func:`planner.util.files.check_output`).
    Raises UsageError (one line naming the flag and the path)."""
    try:
        return files.check_output(path, flag)
    except PathError as exc:
        raise UsageError(str(exc)) from None


def check_folder(folder: str | os.PathLike, flag: str, create: bool = True) -> Path:
    """Check, before any work, that files can be written in ``folder``: it is a writable folder, or (if
    ``create``) it can be made (it is made when written to). Raises UsageError naming ``flag``."""
    try:
        return files.check_output(folder, flag, folder=True, create=create)
    except PathError as exc:
        raise UsageError(str(exc)) from None


def check_input(path: str | os.PathLike, flag: str = "", folder: bool = False) -> Path:
    """Check that ``path`` can be read as a regular file (``folder``: a folder) without opening it (a FIFO
    never blocks). Raises UsageError naming ``flag`` (if any) and the path."""
    try:
        return files.check_input(path, flag, folder)
    except PathError as exc:
        raise UsageError(str(exc)) from None


def atomic_write(path: str | Path, write: Callable[[Any], None], mode: str = "w", flag: str = "--out") -> Path:
    """Write a file through ``write(fh)`` (:func:`planner.util.files.atomic_output`: a temporary file beside
    it, renamed when complete, with the user's umask). A failure or Ctrl-C leaves no file under the final
    name and no temporary file. Raises UsageError if the path or its folder is unusable."""
    path = check_output(path, flag)
    started = False
    try:
        with atomic_output(path) as out:
            started = True
            with open(out.tmp, mode) as fh:
                write(fh)
    except OSError as exc:
        if not started:  # the temporary file could not be made
            folder = path.parent if str(path.parent) else Path(".")
            raise UsageError(f"{flag} {path}: cannot write in {folder}: {exc.strerror}") from None
        raise UsageError(f"{flag} {path}: cannot write: {exc.strerror}") from None
    return path


def record(path: str | Path, scenario, **kwargs) -> Path:
    """Write a Rerun recording (:func:`sim.recording.record.write_recording`); returns the path written.
    A failure to write it is the user's problem to fix (a bad path, a full disk): a UsageError."""
    from sim.recording.record import RecordingWriteError, write_recording

    try:
        return write_recording(path, scenario, **kwargs)
    except RecordingWriteError as exc:
        raise UsageError(str(exc)) from None
    except (OSError, RuntimeError) as exc:  # e.g. a full disk stops rerun's file writer (nothing is left)
        reason = getattr(exc, "strerror", None) or (str(exc).splitlines() or [type(exc).__name__])[0]
        raise UsageError(f"{path}: cannot write the recording: {reason} (disk full?)") from None
