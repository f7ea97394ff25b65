"""Atomic output: a file appears under its final name complete, or not at all.

Every file costaware writes (plans, exports, reports, recordings, the map cache) goes through
:func:`atomic_output`: the caller writes a temporary file beside the target, which on success gets the
user's umask (as if made by ``open``) and is renamed onto the target; on any error or Ctrl-C it is removed.
A file that grows line by line (a campaign's ``results.jsonl``) is appended to by :func:`append_lines`,
which adds whole lines or nothing and cuts a line left torn by a killed writer before it appends. A folder
that a long command fills (a sweep's, a validation's) is held by :func:`folder_lock` for that command alone.
"""

from __future__ import annotations

import errno
import os
import tempfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

__all__ = ["AtomicOutput", "FolderBusyError", "append_lines", "atomic_output", "folder_lock", "read_lines", "user_mode"]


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
    name ``<stem>-1``, ``<stem>-2``, ... is taken. Raises OSError (from making the temporary file, writing
    it or publishing it; one that names no file is given ``path``) for the caller to report;
    ``FileExistsError`` when 1000 names are taken.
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
    except OSError as exc:
        raise _naming(exc, path) from None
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


def append_lines(path: str | Path, lines: Iterable[str]) -> None:
    """Append ``lines`` (each without its newline) to ``path`` as whole lines, or none of them.

    A last line without its newline (a writer killed mid-line, a disk that filled) is cut first, so that a
    resumed campaign neither loses the next line to it nor reads it. The lines go out in one write, are
    synced to disk, and a failed write (ENOSPC, EFBIG, ...) is cut back before its OSError is raised.
    """
    data = "".join(f"{line}\n" for line in lines).encode()
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_APPEND, 0o666)
    try:
        end = _whole_lines_end(fd)
        if end != os.fstat(fd).st_size:
            os.ftruncate(fd, end)
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view) :]
            os.fsync(fd)
        except BaseException as exc:
            os.ftruncate(fd, end)
            if isinstance(exc, OSError):
                raise _naming(exc, path) from None
            raise
    finally:
        os.close(fd)


def _naming(exc: OSError, path: str | Path) -> OSError:
    """``exc``, or the same error naming ``path`` if it names no file (a failed ``write`` names none)."""
    if exc.filename is not None or exc.errno is None:
        return exc
    return type(exc)(exc.errno, exc.strerror, str(path))


def read_lines(path: str | Path) -> list[str]:
    """The whole lines of ``path`` (an :func:`append_lines` file; none if it does not exist): a torn last
    line is not one of them."""
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        return []
    return data[: data.rfind(b"\n") + 1].decode().splitlines()


def _whole_lines_end(fd: int, block: int = 1 << 16) -> int:
    """The size of the file ``fd`` up to and including its last newline (0 if it has none)."""
    end = os.fstat(fd).st_size
    while end > 0:
        start = max(0, end - block)
        at = os.pread(fd, end - start, start).rfind(b"\n")
        if at >= 0:
            return start + at + 1
        end = start
    return 0


class FolderBusyError(OSError):
    """Another process holds the folder (:func:`folder_lock`); the message is one line naming it."""


@contextmanager
def folder_lock(folder: str | Path, what: str = "command") -> Iterator[Path]:
    """Hold ``folder`` (made if needed) for this process for the block: a second costaware process that asks
    for it meanwhile is refused at once with :class:`FolderBusyError` ("another ``what`` is writing
    FOLDER"), before it writes anything, instead of mixing its files with the first one's.

    An advisory ``flock`` on the folder itself (no lock file is left behind); the kernel releases it when
    the holder ends, however it ends. On a file system without such locks the block runs unlocked.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    try:
        import fcntl
    except ImportError:  # not POSIX
        yield folder
        return
    fd = os.open(folder, os.O_RDONLY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise FolderBusyError(
                    exc.errno, f"another {what} is writing {folder}; wait for it to end or choose another folder"
                ) from None
        yield folder
    finally:
        os.close(fd)
