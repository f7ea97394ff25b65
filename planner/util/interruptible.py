"""Long numerical calls that Ctrl-C can stop within a fraction of a second.

Python acts on SIGINT only between bytecodes of the main thread, and several of our long calls sit in one C
function for many seconds while holding the GIL (``skfmm.travel_time``, LAPACK's eigensolvers and Cholesky
factorisations through scipy: a watchdog thread does not run for their whole duration). Such a call is
run by :func:`call_interruptibly` in a forked child process: the parent waits in a read of a pipe, which a
signal interrupts, so a KeyboardInterrupt reaches it at once; it then kills the child and re-raises. The
child only computes and sends its result back (pickled); it writes no files, so an interrupt leaves nothing
half-written; and it ends with the parent, even one killed with SIGKILL (:mod:`planner.util.children`).
When the parent reports progress (:mod:`planner.util.progress`), the child's counts come back through the
same pipe, ahead of the result, and the parent shows them with its reporter.

Used only where the work is large (the callers decide by size), on the main thread of a POSIX system; else
the function is simply called.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager
from typing import IO, Any, TypeVar

from planner.util import progress
from planner.util.children import die_with_parent

__all__ = ["call_interruptibly"]

T = TypeVar("T")


def _can_fork() -> bool:
    return hasattr(os, "fork") and threading.current_thread() is threading.main_thread()


def call_interruptibly(fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
    """``fn(*args, **kwargs)``, computed in a forked child so that Ctrl-C acts at once.

    The result (and any exception ``fn`` raises) must be picklable; exceptions keep their type, arguments
    and attributes. The result streams through a pipe (no second copy in the child). Falls back to a plain
    call where fork is unavailable or off the main thread (where Ctrl-C is not delivered anyway).
    """
    if not _can_fork():
        return fn(*args, **kwargs)
    r, w = os.pipe()
    parent = os.getpid()
    pid = os.fork()
    if pid == 0:  # the child: compute, send, exit without running the parent's cleanup handlers
        status = 1
        try:
            die_with_parent(parent)  # a parent killed with SIGKILL takes the computation with it
            signal.signal(signal.SIGINT, signal.SIG_DFL)  # a terminal's Ctrl-C ends the child at once
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            os.close(r)
            with os.fdopen(w, "wb", buffering=1 << 20) as out:
                forward = _Forwarder(out) if progress.current_reporter() is not None else None
                try:
                    with progress.reporting(forward):
                        message: tuple = ("ok", fn(*args, **kwargs))
                except BaseException as exc:  # noqa: BLE001 - every failure goes back to the parent
                    message = ("raise", type(exc), exc.args, dict(getattr(exc, "__dict__", {})))
                pickle.dump(message, out, protocol=pickle.HIGHEST_PROTOCOL)
            status = 0
        finally:
            os._exit(status)
    os.close(w)
    shown = _Replay(progress.current_reporter())
    try:
        with os.fdopen(r, "rb", buffering=1 << 20) as inp, shown:
            try:
                # blocked in read(): a SIGINT interrupts the system call and raises KeyboardInterrupt here
                message = pickle.load(inp)
                while message[0] == "progress":
                    shown.replay(message[1:])
                    message = pickle.load(inp)
            except (EOFError, pickle.UnpicklingError):
                message = None
    except BaseException:  # Ctrl-C (or anything else): stop the child before passing it on
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        os.waitpid(pid, 0)
        raise
    _, status = os.waitpid(pid, 0)
    if message is None:
        if os.WIFSIGNALED(status):
            sig = os.WTERMSIG(status)
            if sig == signal.SIGINT:
                raise KeyboardInterrupt
            raise MemoryError(f"the computation's process was killed by signal {sig} (out of memory?)")
        raise RuntimeError(f"the computation's process exited with status {os.WEXITSTATUS(status)} and no result")
    if message[0] == "ok":
        return message[1]
    _, cls, exc_args, attrs = message
    exc = cls.__new__(cls, *exc_args)
    exc.args = exc_args
    exc.__dict__.update(attrs)
    raise exc


class _Forwarder:
    """The child's reporter: each progress event goes to the parent through the pipe, at once."""

    def __init__(self, out: IO[bytes]) -> None:
        self.out, self.count = out, 0

    def _send(self, *event: Any) -> None:
        pickle.dump(("progress", *event), self.out, protocol=pickle.HIGHEST_PROTOCOL)
        self.out.flush()

    @contextlib.contextmanager
    def __call__(self, description: str, total: int | None, unit: str) -> Iterator[progress.Task]:
        self.count += 1
        ident = self.count
        self._send("open", ident, description, total, unit)
        try:
            yield _ForwardedTask(self, ident)
        finally:
            self._send("close", ident)

    def note(self, text: str) -> None:
        self._send("note", text)


class _ForwardedTask:
    def __init__(self, forwarder: _Forwarder, ident: int) -> None:
        self.forwarder, self.ident = forwarder, ident

    def update(self, n: int = 1) -> None:
        self.forwarder._send("update", self.ident, n)

    def describe(self, text: str) -> None:
        self.forwarder._send("describe", self.ident, text)


class _Replay:
    """The parent's side: the child's progress events shown with the parent's reporter; the tasks still
    open when the child ends (or fails, or is interrupted) are closed on leaving."""

    def __init__(self, reporter: progress.Reporter | None) -> None:
        self.reporter = reporter
        self.open: dict[int, tuple[AbstractContextManager[progress.Task], progress.Task]] = {}

    def replay(self, event: tuple) -> None:
        if self.reporter is None:
            return
        kind, *rest = event
        if kind == "open":
            ident, description, total, unit = rest
            cm = self.reporter(description, total, unit)
            self.open[ident] = (cm, cm.__enter__())
        elif kind == "note":
            self.reporter.note(rest[0])
        elif rest[0] in self.open:
            cm, t = self.open[rest[0]]
            if kind == "update":
                t.update(rest[1])
            elif kind == "describe":
                t.describe(rest[1])
            elif kind == "close":
                del self.open[rest[0]]
                cm.__exit__(None, None, None)

    def __enter__(self) -> _Replay:
        return self

    def __exit__(self, *exc: object) -> None:
        for cm, _t in reversed(list(self.open.values())):
            cm.__exit__(None, None, None)
        self.open.clear()
