"""A real Dask cluster on the loopback for the ``--scheduler`` tests: ``dask scheduler`` and one ``dask worker``
(one thread, no nanny), each its own process, as a user starts them; the worker runs in a folder of its own,
so a task that reads a file by a path relative to the test's folder fails there as it would on another
machine. A plugin of the test suite (tests/conftest.py): one cluster per session, for the tests that ask.

Skips (with the reason) where dask[distributed] (the bench extra) is not installed.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator

import pytest

START_TIMEOUT_S = 120  # for the scheduler to write its address and the worker to join it (a loaded machine)


def _dask(*args: str, cwd, log) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "dask", *args],
        cwd=cwd,
        stdin=subprocess.DEVNULL,
        stdout=log,
        stderr=subprocess.STDOUT,
        env={**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"},
        start_new_session=True,  # ended with its children, by its group, at the end of the session
    )


def _end(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def _address(info, proc: subprocess.Popen, deadline: float) -> str | None:
    """The address in the scheduler file ``info`` once it is there whole, or None if the scheduler exits or
    the deadline (monotonic s) passes first."""
    while proc.poll() is None and time.monotonic() < deadline:
        try:
            return json.loads(info.read_text())["address"]
        except (OSError, ValueError, KeyError):
            time.sleep(0.2)
    return None


@pytest.fixture(scope="session")
def dask_scheduler(tmp_path_factory) -> Iterator[str]:
    """The address ``tcp://127.0.0.1:PORT`` of a scheduler with one single-threaded worker joined."""
    pytest.importorskip("distributed", reason="dask[distributed] not installed (the bench extra)")
    from distributed import Client

    folder = tmp_path_factory.mktemp("dask")
    (folder / "worker").mkdir()
    info = folder / "scheduler.json"
    procs: list[subprocess.Popen] = []
    with (folder / "scheduler.log").open("w") as slog, (folder / "worker.log").open("w") as wlog:
        try:
            procs.append(
                _dask(
                    "scheduler",
                    "--host",
                    "127.0.0.1",
                    "--port",
                    "0",
                    "--no-dashboard",
                    "--scheduler-file",
                    str(info),
                    cwd=folder,
                    log=slog,
                )
            )
            address = _address(info, procs[0], time.monotonic() + START_TIMEOUT_S)
            if address is None:
                pytest.fail(f"dask scheduler wrote no address in {START_TIMEOUT_S} s: {folder / 'scheduler.log'}")
            assert address.startswith("tcp://127.0.0.1:"), address
            procs.append(
                _dask(
                    "worker",
                    address,
                    "--nthreads",
                    "1",
                    "--no-nanny",
                    "--no-dashboard",
                    "--host",
                    "127.0.0.1",
                    "--local-directory",
                    str(folder / "worker"),
                    cwd=folder / "worker",
                    log=wlog,
                )
            )
            with Client(address, timeout=START_TIMEOUT_S) as client:
                client.wait_for_workers(1, timeout=START_TIMEOUT_S)
            yield address
        finally:
            for proc in reversed(procs):
                _end(proc)
