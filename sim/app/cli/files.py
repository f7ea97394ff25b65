"""The command line's outputs: each is checked before any work (its folder exists and is writable, its name
is not a folder), then written whole or not at all; a problem is one line naming the flag and the path."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from planner.util.files import atomic_output
from sim.app.cli.errors import UsageError

__all__ = ["atomic_write", "check_folder", "check_output", "record"]


def check_output(path: str | Path, flag: str) -> Path:
    """Check, before any work, that ``path`` can be written: not a directory, in an existing writable folder.

    Raises UsageError (one line naming the flag and the path)."""
    path = Path(path)
    if path.is_dir():
        raise UsageError(f"{flag} {path}: is a directory; give a file name")
    if path.exists() and not path.is_file():
        raise UsageError(f"{flag} {path}: exists and is not a regular file")
    folder = path.parent if str(path.parent) else Path(".")
    check_folder(folder, flag, create=False, label=str(path))
    return path


def check_folder(folder: str | Path, flag: str, create: bool = True, label: str | None = None) -> Path:
    """Check that ``folder`` is a writable folder, or (if ``create``) that it can be made (its nearest
    existing parent is a writable folder; it is made when written to). Raises UsageError naming ``flag``
    and ``label`` (default: the folder)."""
    folder = Path(folder)
    flag = f"{flag} {label or folder}"
    if folder.exists() and not folder.is_dir():
        raise UsageError(f"{flag}: {folder} is not a folder")
    probe_in = folder
    if not folder.exists():
        if not create:
            raise UsageError(f"{flag}: the folder {folder} does not exist")
        probe_in = folder.absolute().parent
        while not probe_in.exists():
            probe_in = probe_in.parent
        if not probe_in.is_dir():
            raise UsageError(f"{flag}: cannot create the folder: {probe_in} is not a folder")
    try:  # the real test (permissions, read-only file systems, root): create and remove a file
        fd, probe = tempfile.mkstemp(dir=probe_in, prefix=".costaware-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        what = f"write in the folder {folder}" if probe_in == folder else f"create the folder in {probe_in}"
        raise UsageError(f"{flag}: cannot {what}: {exc.strerror}") from None
    return folder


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
