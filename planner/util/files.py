"""The paths a user gives, checked before any work, and atomic output: a file appears under its final name
complete, or not at all.

Path checks: :func:`input_problem` says why a path cannot be read as a file (or a folder) and
:func:`output_problem` why a file (or a folder) cannot be written there, each as one phrase or None, without
opening anything (so a FIFO never blocks): the path must be encodable as a file name and hold no NUL byte,
each component at most the file system's NAME_MAX bytes and the whole under PATH_MAX, and then exist as a
readable regular file or folder (input), or be a new or regular file in an existing writable folder, or a
folder that exists or can be made and is writable (output; a probe file is created and removed, the only
test that holds for permissions, read-only file systems and root). :func:`check_input` and
:func:`check_output` raise :class:`PathError` with the phrase after a label naming the argument or flag.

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
import stat
import sys
import tempfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

__all__ = [
    "AtomicOutput",
    "FolderBusyError",
    "PathError",
    "append_lines",
    "atomic_output",
    "check_input",
    "check_output",
    "fit_name",
    "input_problem",
    "name_max",
    "output_problem",
    "folder_lock",
    "read_lines",
    "user_mode",
]

NAME_MAX, PATH_MAX = 255, 4096  # bytes, when the file system does not say (Linux's values)
TEMP_EXTRA = 10  # bytes atomic_output's temporary name adds to the final name besides its suffix: 2 dots, 8 random
FOLDER_ROOM = NAME_MAX + 1  # bytes kept free under PATH_MAX below an output folder, for the files written in it


class PathError(ValueError):
    """A path that cannot be used as asked; ``str(err)`` is one line, "<label> <path>: <problem>"."""


def _existing(path: Path) -> Path:
    """The nearest existing folder at or above ``path`` (absolute), for asking the file system its limits."""
    for p in (path, *path.parents):
        try:
            if stat.S_ISDIR(os.stat(p).st_mode):
                return p
        except (OSError, ValueError):
            continue
    return Path(os.sep)


def _pathconf(folder: Path, name: str, default: int) -> int:
    try:
        value = os.pathconf(folder, name)
    except (OSError, ValueError, AttributeError):
        return default
    return value if value and value > 0 else default


def name_max(folder: str | Path) -> int:
    """The longest file name (bytes) the file system holding ``folder`` (or its nearest existing parent)
    allows."""
    return _pathconf(_existing(Path(folder).absolute()), "PC_NAME_MAX", NAME_MAX)


def _form_problem(path: str | os.PathLike, room: int = 0) -> str | None:
    """What is wrong with ``path`` as a name before the file system is asked about the file: empty, not
    encodable, a NUL byte, a component over NAME_MAX bytes, the whole (plus ``room`` bytes) over PATH_MAX."""
    text = os.fspath(path)
    if isinstance(text, str):
        if not text:
            return "an empty path"
        try:
            raw = os.fsencode(text)
        except UnicodeEncodeError as exc:
            return f"cannot be a file name in the {sys.getfilesystemencoding()} encoding ({exc.reason})"
    else:
        raw = text
    if b"\0" in raw:
        return "contains a NUL byte"
    anchor = _existing(Path(os.fsdecode(raw)).absolute())
    longest = _pathconf(anchor, "PC_NAME_MAX", NAME_MAX)
    for part in raw.split(os.fsencode(os.sep)):
        if len(part) > longest:
            return (
                f"a name in it is {len(part)} bytes long ({os.fsdecode(part)[:24]}...); "
                f"the file system allows {longest}"
            )
    limit = _pathconf(anchor, "PC_PATH_MAX", PATH_MAX) - 1 - room
    if len(raw) > limit:
        return f"the path is {len(raw)} bytes long; at most {limit} can be used here"
    return None


def input_problem(path: str | os.PathLike, folder: bool = False) -> str | None:
    """Why ``path`` cannot be read as a regular file (``folder``: as a folder), one phrase, or None. Only
    ``stat`` and ``access`` are called: a FIFO or a device is reported, never opened."""
    problem = _form_problem(path)
    if problem:
        return problem
    what = "folder" if folder else "file"
    try:
        st = os.stat(path)
    except FileNotFoundError:
        try:
            if stat.S_ISLNK(os.lstat(path).st_mode):
                return f"a broken symbolic link (to {os.readlink(os.fspath(path))})"
        except OSError:
            pass
        return f"no such {what}"
    except NotADirectoryError:
        return f"no such {what} (a component of the path is not a folder)"
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            return "a loop of symbolic links"
        return f"cannot be examined: {exc.strerror}"
    if folder:
        if not stat.S_ISDIR(st.st_mode):
            return "not a folder"
        if not os.access(path, os.R_OK | os.X_OK):
            return "not readable (permission denied)"
        return None
    if stat.S_ISDIR(st.st_mode):
        return "a directory, not a file"
    if not stat.S_ISREG(st.st_mode):
        return f"{'a FIFO' if stat.S_ISFIFO(st.st_mode) else 'a special file'}, not a regular file"
    if not os.access(path, os.R_OK):
        return "not readable (permission denied)"
    return None


def _probe(folder: Path) -> str | None:
    """Create and remove a file in ``folder``: None if that works, else the reason."""
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".costaware-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        return exc.strerror or str(exc)
    return None


def _kind(path: Path) -> int | None:
    """The ``st_mode`` of ``path`` (symbolic links followed), None if nothing is there."""
    try:
        return os.stat(path).st_mode
    except (FileNotFoundError, NotADirectoryError):
        return None


def output_problem(path: str | os.PathLike, folder: bool = False, create: bool = True) -> str | None:
    """Why ``path`` cannot be written as a file (``folder``: used as a folder to write files in), one
    phrase, or None. A file: its name is not a folder nor an existing special file, and its folder exists and
    is writable. A folder: it exists and is writable, or (``create``) its nearest existing parent is a
    writable folder (it is made when written to). Nothing is left behind."""
    problem = _form_problem(path, FOLDER_ROOM if folder else 0)
    if problem:
        return problem
    path = Path(path)
    try:
        mode = _kind(path)
        if not folder:
            if mode is not None and stat.S_ISDIR(mode):
                return "is a directory; give a file name"
            if mode is not None and not stat.S_ISREG(mode):
                return "exists and is not a regular file"
            parent = path.parent if str(path.parent) else Path(".")
            parent_mode = _kind(parent)
            if parent_mode is None:
                return f"the folder {parent} does not exist"
            if not stat.S_ISDIR(parent_mode):
                return f"{parent} is not a folder"
            reason = _probe(parent)
            return f"cannot write in the folder {parent}: {reason}" if reason else None
        if mode is not None:
            if not stat.S_ISDIR(mode):
                return f"{path} is not a folder"
            reason = _probe(path)
            return f"cannot write in the folder {path}: {reason}" if reason else None
        if not create:
            return f"the folder {path} does not exist"
        above = path.absolute().parent
        while _kind(above) is None:
            above = above.parent
        if not stat.S_ISDIR(_kind(above) or 0):
            return f"cannot create the folder: {above} is not a folder"
        reason = _probe(above)
        return f"cannot create the folder in {above}: {reason}" if reason else None
    except OSError as exc:  # e.g. a folder on the way that may not be searched
        return f"cannot be examined: {exc.strerror}"


def check_input(path: str | os.PathLike, label: str, folder: bool = False) -> Path:
    """``path`` as a Path if :func:`input_problem` finds nothing; else :class:`PathError` "<label> <path>: ..."."""
    problem = input_problem(path, folder)
    if problem:
        raise PathError(f"{label} {os.fsdecode(path)}: {problem}" if label else f"{os.fsdecode(path)}: {problem}")
    return Path(path)


def check_output(path: str | os.PathLike, label: str, folder: bool = False, create: bool = True) -> Path:
    """``path`` as a Path if :func:`output_problem` finds nothing; else :class:`PathError` "<label> <path>: ..."."""
    problem = output_problem(path, folder, create)
    if problem:
        raise PathError(f"{label} {os.fsdecode(path)}: {problem}" if label else f"{os.fsdecode(path)}: {problem}")
    return Path(path)


def fit_name(text: str, max_bytes: int) -> str:
    """``text`` unchanged if its UTF-8 form fits in ``max_bytes``, else its longest prefix that leaves room
    for ``~`` and 8 hex digits of its SHA-256 (the same text always gives the same name; two long texts
    that share the prefix still differ)."""
    import hashlib

    raw = text.encode("utf-8", "surrogateescape")
    if len(raw) <= max_bytes:
        return text
    digest = hashlib.sha256(raw).hexdigest()[:8]
    head = raw[: max(0, max_bytes - 9)].decode("utf-8", "ignore")
    return f"{head}~{digest}"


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
    # the temporary name is the final one plus TEMP_EXTRA bytes; shortened so that any name that fits fits
    stem = fit_name(path.name, name_max(folder) - TEMP_EXTRA - len(suffix.encode()))
    fd, name = tempfile.mkstemp(dir=folder, prefix=f".{stem}.", suffix=suffix)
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
