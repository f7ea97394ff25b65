"""The one lifetime rule for the processes costaware starts: a child ends when its parent does.

A worker of a process pool, a forked interruptible computation or an OMPL child must not outlive the
command that started it: killed with SIGKILL (by the out-of-memory killer, ``kill -9``, a batch system) the
parent runs no cleanup, and its workers, each holding hundreds of MB, would otherwise go on computing under
PID 1 for as long as their task takes. Every child calls :func:`die_with_parent` first thing (pool workers
through :func:`pool_initializer`).

On Linux the kernel sends the child SIGKILL when the parent dies (``prctl(PR_SET_PDEATHSIG)``), at once,
even while the child sits in a long C call holding the GIL. Elsewhere a daemon thread checks once a second
whether the child has been re-parented, and ends it then (a C call holding the GIL delays that to its end).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import os
import signal
import sys
import threading
import time
from collections.abc import Callable

__all__ = ["die_with_parent", "pool_initializer"]

_PR_SET_PDEATHSIG = 1
_POLL_S = 1.0


def die_with_parent(parent_pid: int | None = None) -> None:
    """Make this process end (SIGKILL) as soon as its parent process ends.

    ``parent_pid``: the pid the parent had when it started this process (default: the current parent); if
    the parent is already gone when this is called, the process ends at once. The death signal is tied to
    the thread that started the process, so a process must be started from a thread that outlives it
    (pools and forks here are started and shut down by one thread)."""
    if parent_pid is None:
        parent_pid = os.getppid()
    if not (sys.platform.startswith("linux") and _set_parent_death_signal()):
        threading.Thread(target=_watch_parent, args=(parent_pid,), name="die-with-parent", daemon=True).start()
    if os.getppid() != parent_pid:  # the parent died before the rule was in place
        os.kill(os.getpid(), signal.SIGKILL)


def _set_parent_death_signal() -> bool:
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent_pid: int) -> None:
    while os.getppid() == parent_pid:
        time.sleep(_POLL_S)
    os.kill(os.getpid(), signal.SIGKILL)


def _init_child(parent_pid: int, then: Callable[[], None] | None) -> None:
    die_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    if then is not None:
        then()


def pool_initializer(then: Callable[[], None] | None = None) -> Callable[[], None]:
    """The ``initializer`` of a worker pool started by this process: :func:`die_with_parent` (with this
    process's pid) and Ctrl-C's default action, then ``then`` (a picklable callable, or None). Picklable,
    for spawned workers. A terminal's Ctrl-C reaches every process of the command: a worker then ends at
    once and silently (no KeyboardInterrupt traceback from a worker importing its task's modules), and its
    parent reports the interrupt in its one line."""
    return functools.partial(_init_child, os.getpid(), then)
