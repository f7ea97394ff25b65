"""The open list of a best-first search: a compiled binary min-heap of (f, id, goal) entries in arrays.

Entries are ordered by f, then id, then the goal flag, the order of Python tuples; ids are unique, so the
order of the pops is fully determined by the entries and does not depend on the heap's implementation
(``heapq`` over tuples pops the same sequence). Held in three arrays instead of millions of Python
tuples, the list costs nothing to free when a search ends, and a search stopped by its budget returns at
once; :func:`pop_batch` and :func:`push` run compiled.
"""

from __future__ import annotations

import numpy as np

from planner.model.kernel import jit

__all__ = ["OpenList", "warm_up"]


@jit
def _less(f, ids, goal, i, j):
    if f[i] != f[j]:
        return f[i] < f[j]
    if ids[i] != ids[j]:
        return ids[i] < ids[j]
    return goal[i] < goal[j]


@jit
def _sift_up(f, ids, goal, i):
    while i > 0:
        parent = (i - 1) >> 1
        if not _less(f, ids, goal, i, parent):
            break
        f[i], f[parent] = f[parent], f[i]
        ids[i], ids[parent] = ids[parent], ids[i]
        goal[i], goal[parent] = goal[parent], goal[i]
        i = parent


@jit
def _sift_down(f, ids, goal, i, size):
    while True:
        left = 2 * i + 1
        if left >= size:
            break
        child = left
        if left + 1 < size and _less(f, ids, goal, left + 1, left):
            child = left + 1
        if not _less(f, ids, goal, child, i):
            break
        f[i], f[child] = f[child], f[i]
        ids[i], ids[child] = ids[child], ids[i]
        goal[i], goal[child] = goal[child], goal[i]
        i = child


@jit
def _push(f, ids, goal, size, values, new_ids, is_goal):
    """Push the entries with a finite value; returns the new size (the arrays have room for all)."""
    for n in range(values.shape[0]):
        if np.isfinite(values[n]):
            f[size], ids[size], goal[size] = values[n], new_ids[n], is_goal
            _sift_up(f, ids, goal, size)
            size += 1
    return size


@jit
def _pop_batch(f, ids, goal, size, best_id, node_key, batch_size, out):
    """Pop up to ``batch_size`` current (not superseded) non-goal entries into ``out``, stopping at a goal
    entry on top. Returns (the count popped into ``out``, the goal id when a goal entry is on top and
    nothing was popped, else -1, the new size). A popped entry is current when ``best_id`` of its node's
    key is still that node."""
    count = 0
    goal_id = -1
    while size > 0 and count < batch_size:
        if goal[0]:
            if count == 0:
                goal_id = ids[0]
            break
        nid = ids[0]
        size -= 1
        f[0], ids[0], goal[0] = f[size], ids[size], goal[size]
        _sift_down(f, ids, goal, 0, size)
        if best_id[node_key[nid]] == nid:
            out[count] = nid
            count += 1
    return count, goal_id, size


class OpenList:
    """A min-heap of (f, node id, goal flag), grown by doubling."""

    def __init__(self, capacity: int = 1024) -> None:
        self.f = np.empty(capacity)
        self.ids = np.empty(capacity, dtype=np.int64)
        self.goal = np.empty(capacity, dtype=np.bool_)
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def push(self, values: np.ndarray, ids: np.ndarray, goal: bool = False) -> None:
        """Push (values[n], ids[n], goal) for every finite value (an infinite f can never be popped usefully)."""
        need = self.size + len(values)
        if need > len(self.f):
            cap = max(need, 2 * len(self.f))
            for name in ("f", "ids", "goal"):
                old = getattr(self, name)
                new = np.empty(cap, dtype=old.dtype)
                new[: self.size] = old[: self.size]
                setattr(self, name, new)
        values = np.ascontiguousarray(values, dtype=np.float64)
        ids = np.ascontiguousarray(ids, dtype=np.int64)
        self.size = _push(self.f, self.ids, self.goal, self.size, values, ids, goal)

    def pop_batch(self, best_id: np.ndarray, node_key: np.ndarray, batch_size: int) -> tuple[np.ndarray, int]:
        """The next ``batch_size`` current entries' ids (see :func:`_pop_batch`) and the goal id on top (-1)."""
        out = np.empty(batch_size, dtype=np.int64)
        count, goal_id, self.size = _pop_batch(
            self.f, self.ids, self.goal, self.size, best_id, node_key, batch_size, out
        )
        return out[:count], int(goal_id)


def warm_up() -> None:
    """Compile (the first time on a machine) or load from the cache the open list's functions."""
    heap = OpenList(4)
    heap.push(np.array([1.0, 0.5]), np.array([0, 1]))
    heap.push(np.array([2.0]), np.array([2]), goal=True)
    heap.pop_batch(np.arange(3, dtype=np.intp), np.arange(3, dtype=np.intp), 4)
