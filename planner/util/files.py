"""Atomic output: a file appears under its final name complete, or not at all.

Every file costaware writes (plans, exports, reports, recordings, the map cache) goes through
:func:`atomic_output`: the caller writes a temporary file beside the target, which on success gets the
user's umask (as if made by ``open``) and is renamed onto the target; on any error or Ctrl-C it is removed.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

__all__ = ["AtomicOutput", "atomic_output", "user_mode"]


def user_mode(path: str | Path) -> None:
    """Give ``path`` the permissions ``open`` would have (0666 less the umask): mkstemp creates 0600."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o666 & ~umask)


@dataclass
class AtomicOutput:
    """``tmp``: the temporary file to write (exists, empty); ``path``: the final name, known once the block
    has ended (with ``exclusive``, possibly ``<stem>-1<suffix>`` and so on)."""

    tmp: Path
    path: Path


@contextmanager
def atomic_output(path: str | Path, *, exclusive: bool = False, suffix: str = ".part") -> Iterator[AtomicOutput]:
    """Yield an :class:`AtomicOutput` whose ``tmp`` the block writes; publish it when the block ends.

    ``exclusive=False`` replaces ``path``. ``exclusive=True`` never replaces a file it did not create: the
    file is hard-linked under the name (which fails if the name exists) and on a collision the next free
    name ``<stem>-1``, ``<stem>-2``, ... is taken. Raises OSError (from making the temporary file or from
    publishing it) for the caller to report; ``FileExistsError`` when 1000 names are taken.
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    fd, name = tempfile.mkstemp(dir=folder, prefix=f".{path.name}.", suffix=suffix)
    os.close(fd)
    out = AtomicOutput(Path(name), path)
    try:
        yield out
        user_mode(out.tmp)
        out.path = _publish(out.tmp, path, exclusive)
    finally:
        out.tmp.unlink(missing_ok=True)


def _publish(tmp: Path, path: Path, exclusive: bool) -> Path:
    """Give the finished file ``tmp`` its final name (see :func:`atomic_output`); returns that name."""
    if not exclusive:
        os.replace(tmp, path)
        return path
    for k in range(1000):
        target = path if k == 0 else path.with_name(f"{path.stem}-{k}{path.suffix}")
        try:
            os.link(tmp, target)
        except FileExistsError:
            continue
        except OSError:  # a file system without hard links: claim the name exclusively, then replace it
            try:
                os.close(os.open(target, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
            except FileExistsError:
                continue
            os.replace(tmp, target)
            return target
        return target
    raise FileExistsError(f"{path}: 1000 files of that name exist")
