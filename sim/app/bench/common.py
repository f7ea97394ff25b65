"""What the benchmark runners share: a pool of spawned worker processes, a loop that keeps a bounded number
of tasks in flight on it and hands each back as it finishes (both in :mod:`sim.execution.pool`, where the
validation floor uses them too), and a one-line progress bar.

Keeping only as many tasks in flight as there are workers means an interrupt loses at most those, and a
task starts only when a worker is free to time it.
"""

from __future__ import annotations

import sys
import time

from sim.execution.pool import as_finished, process_pool

__all__ = ["Progress", "as_finished", "process_pool"]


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
