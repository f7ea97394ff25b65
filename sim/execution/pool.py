"""Where many runs are executed: a pool of spawned worker processes and a loop that keeps a bounded number of
tasks in flight on it, handing each back as it finishes (used by the benchmarks, ``sim.app.bench.common``
re-exports them, and by the validation floor); and the same loop on a Dask cluster.

Keeping only as many tasks in flight as there are workers means an interrupt loses at most those, and a
task starts only when a worker is free to time it.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from itertools import islice
from typing import Any, TypeVar

from planner.util.children import pool_initializer

__all__ = ["as_finished", "dask_as_finished", "process_pool"]

T = TypeVar("T")
R = TypeVar("R")


@contextmanager
def process_pool(workers: int, initializer: Callable[[], None] | None = None) -> Iterator[ProcessPoolExecutor]:
    """A pool of ``workers`` spawned processes (nothing inherited but the environment), shut down however the
    block is left: work not yet started is cancelled, work running is waited for. The workers end with this
    process, even when it is killed (:mod:`planner.util.children`); ``initializer`` then runs in each."""
    pool = ProcessPoolExecutor(
        max_workers=workers, mp_context=mp.get_context("spawn"), initializer=pool_initializer(initializer)
    )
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


def dask_as_finished(fn: Callable[[T], R], jobs: list[T], scheduler: Any, what: str) -> Iterator[tuple[int, R]]:
    """Run ``fn`` on every job on the Dask cluster ``scheduler`` (an address ``tcp://HOST:PORT`` or a
    ``distributed.Client``, as ``bench paper --scheduler``) and yield ``(index, result)`` as each finishes."""
    try:
        from distributed import Client, as_completed
    except ImportError as exc:
        raise RuntimeError(f"{what} --scheduler needs dask[distributed] (pip install 'costaware[bench]')") from exc
    client = scheduler if isinstance(scheduler, Client) else Client(scheduler)
    try:
        futures = [client.submit(fn, job, pure=False) for job in jobs]  # pure=False: every task runs
        index = {f.key: j for j, f in enumerate(futures)}
        for fut in as_completed(futures):
            yield index[fut.key], fut.result()
            fut.release()
    finally:
        if client is not scheduler:
            client.close()
