"""What the benchmark runners share: a pool of spawned worker processes, a loop that keeps a bounded number
of tasks in flight on it and hands each back as it finishes, and a one-line progress bar.

Keeping only as many tasks in flight as there are workers means an interrupt loses at most those, and a
task starts only when a worker is free to time it.
"""

from __future__ import annotations

import multiprocessing as mp
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from itertools import islice
from typing import TypeVar

__all__ = ["Progress", "as_finished", "process_pool"]

T = TypeVar("T")
R = TypeVar("R")


@contextmanager
def process_pool(workers: int, initializer: Callable[[], None] | None = None) -> Iterator[ProcessPoolExecutor]:
    """A pool of ``workers`` spawned processes (nothing inherited but the environment), shut down however the
    block is left: work not yet started is cancelled, work running is waited for."""
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"), initializer=initializer)
    try:
        yield pool
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def as_finished(submit: Callable[[T], Future[R]], jobs: Iterable[T], limit: int) -> Iterator[tuple[T, Future[R]]]:
    """Submit ``jobs`` in order with ``submit``, at most ``limit`` at a time, and yield ``(job, future)`` for
    each as it finishes; ``future.result()`` returns what the task returned or raises what it raised."""
    it = iter(jobs)
    pending: dict[Future[R], T] = {}

    def fill() -> None:
        for job in islice(it, max(limit - len(pending), 0)):
            pending[submit(job)] = job

    fill()
    while pending:
        done, _ = wait(pending, return_when=FIRST_COMPLETED)
        for fut in done:
            yield pending.pop(fut), fut
        fill()


class Progress:
    """A one-line progress bar on stderr with the count of ``unit`` done and an ETA; silent unless stderr is a
    tty. :meth:`step` counts one more done; :meth:`show` shows a count the caller keeps."""

    def __init__(self, total: int, enabled: bool = True, unit: str = "trials") -> None:
        self.total, self.done, self.unit = total, 0, unit
        self.enabled = enabled and sys.stderr.isatty()
        self.t0 = time.perf_counter()

    def step(self, label: str) -> None:
        self.done += 1
        self.show(self.done, label)

    def show(self, done: int, label: str) -> None:
        if not self.enabled:
            return
        el = time.perf_counter() - self.t0
        eta = _hms(el / done * (self.total - done)) if done else "-:--:--"
        bar = "#" * int(30 * done / max(self.total, 1))
        sys.stderr.write(f"\r[{bar:<30}] {done}/{self.total} {self.unit}  {_hms(el)}  eta {eta}  {label[:40]:<40}")
        if done >= self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def _hms(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600:d}:{s // 60 % 60:02d}:{s % 60:02d}"
