"""What the benchmark runners share: a pool of spawned worker processes and a loop that keeps a bounded
number of tasks in flight on it and hands each back as it finishes (both in :mod:`sim.execution.pool`, where
the validation floor uses them too). Their progress is counted in this process as each task comes back
(:mod:`planner.util.progress`; the command draws it, :mod:`sim.app.progress`).

Keeping only as many tasks in flight as there are workers means an interrupt loses at most those, and a
task starts only when a worker is free to time it.
"""

from __future__ import annotations

from sim.execution.pool import as_finished, process_pool

__all__ = ["as_finished", "process_pool"]
