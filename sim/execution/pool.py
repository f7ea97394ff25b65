"""Where many runs are executed: a pool of spawned worker processes and a loop that keeps a bounded number of
tasks in flight on it, handing each back as it finishes (used by the benchmarks, ``sim.app.bench.common``
re-exports them, and by the validation floor); and the same loop on a Dask cluster.

Keeping only as many tasks in flight as there are workers means an interrupt loses at most those, and a
task starts only when a worker is free to time it.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from itertools import islice
from typing import Any, TypeVar

from planner.util.children import pool_initializer

__all__ = [
    "SCHEDULER_TIMEOUT_S",
    "SchedulerError",
    "as_finished",
    "dask_as_finished",
    "process_pool",
    "scheduler_client",
]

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


SCHEDULER_TIMEOUT_S = 10.0  # how long a Dask scheduler has to answer (connection and handshake)
TIMEOUT_VARIABLE = "COSTAWARE_SCHEDULER_TIMEOUT_S"  # overrides it (a slow network, or a test)


class SchedulerError(ConnectionError):
    """The Dask cluster cannot be used (dask[distributed] missing, a bad address, no scheduler answering);
    the message is one line naming ``--scheduler`` and the address."""


@contextmanager
def scheduler_client(scheduler: Any, what: str, timeout_s: float | None = None) -> Iterator[Any]:
    """A ``distributed.Client`` of ``scheduler`` (an address ``tcp://HOST:PORT``, or a Client, used as it is)
    for the block, closed after it if made here. The scheduler must answer within ``timeout_s`` (default:
    ``$COSTAWARE_SCHEDULER_TIMEOUT_S``, else :data:`SCHEDULER_TIMEOUT_S`): a refused connection, a host that
    does not answer and a listener that accepts and never speaks all raise :class:`SchedulerError` then.
    Callers connect before they write anything, so a cluster that does not answer leaves no file behind.
    ``what`` names the command in the message (``bench paper``)."""
    if timeout_s is None:
        timeout_s = _timeout_s()
    try:
        from distributed import Client
    except ImportError:
        raise SchedulerError(f"{what} --scheduler needs dask[distributed] (pip install 'costaware[bench]')") from None
    if isinstance(scheduler, Client):
        yield scheduler
        return
    flag = f"{what} --scheduler {scheduler}"
    if not isinstance(scheduler, str) or "://" not in scheduler:
        raise SchedulerError(f"{flag}: expected a scheduler address such as tcp://HOST:PORT")
    _probe(scheduler, timeout_s, flag)
    try:
        client = Client(scheduler, timeout=timeout_s)
    except (OSError, ValueError) as exc:
        raise SchedulerError(f"{flag}: {_first_line(exc)}") from None
    try:
        yield client
    finally:
        client.close()


def _timeout_s() -> float:
    text = os.environ.get(TIMEOUT_VARIABLE, "").strip()
    if not text:
        return SCHEDULER_TIMEOUT_S
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not 0 < value < math.inf:
        raise SchedulerError(f"{TIMEOUT_VARIABLE}: expected a time in s (a number > 0), got {text!r}")
    return value


def _probe(address: str, timeout_s: float, flag: str) -> None:
    """Open a connection to ``address`` and read the scheduler's handshake, all within ``timeout_s``
    (``distributed`` itself waits for the handshake without a time limit)."""
    import asyncio

    from distributed.comm import connect

    async def probe() -> None:
        comm = await asyncio.wait_for(connect(address, timeout=timeout_s), timeout_s)
        await comm.close()

    try:
        asyncio.run(probe())
    except TimeoutError:
        raise SchedulerError(f"{flag}: no Dask scheduler answered within {timeout_s:g} s") from None
    except (OSError, ValueError) as exc:  # refused, unknown host, unknown scheme
        reason = _first_line(exc)
        if "Timed out" in reason:
            reason = f"no Dask scheduler answered within {timeout_s:g} s"
        raise SchedulerError(f"{flag}: {reason}") from None


def _first_line(exc: BaseException) -> str:
    return (str(exc).splitlines() or [type(exc).__name__])[0]


def dask_as_finished(
    fn: Callable[[T], R],
    jobs: list[T],
    scheduler: Any,
    what: str,
    lost: Callable[[int, Exception], None] | None = None,
) -> Iterator[tuple[int, R]]:
    """Run ``fn`` on every job on the Dask cluster ``scheduler`` (an address ``tcp://HOST:PORT`` or a
    ``distributed.Client``, as ``bench paper --scheduler``; see :func:`scheduler_client`) and yield
    ``(index, result)`` as each finishes. A job that raised (or whose workers died: ``KilledWorker``) raises
    here, or, given ``lost``, is handed to it as ``(index, exception)`` and the others go on."""
    from distributed import as_completed

    with scheduler_client(scheduler, what) as client:
        futures = [client.submit(fn, job, pure=False) for job in jobs]  # pure=False: every task runs
        index = {f.key: j for j, f in enumerate(futures)}
        for fut in as_completed(futures):
            try:
                result = fut.result()
            except Exception as exc:
                if lost is None:
                    raise
                lost(index[fut.key], exc)
            else:
                yield index[fut.key], result
            fut.release()
