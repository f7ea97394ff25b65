"""The compiled open list against heapq over tuples, its reference: the same pops in the same order."""

from __future__ import annotations

import heapq

import numpy as np

from planner.methods.openlist import OpenList


def _reference_pop_batch(heap, best_id, node_key, batch_size):
    batch, goal_id = [], -1
    while heap and len(batch) < batch_size:
        f, nid, is_goal = heap[0]
        if is_goal:
            if not batch:
                goal_id = nid
            break
        heapq.heappop(heap)
        if best_id[node_key[nid]] == nid:
            batch.append(nid)
    return batch, goal_id


def test_open_list_pops_what_heapq_pops():
    rng = np.random.default_rng(0)
    n_keys, next_id = 50, 0
    node_key = np.full(100_000, -1, dtype=np.intp)
    best_id = np.full(n_keys, -1, dtype=np.intp)
    ours, ref = OpenList(8), []
    for step in range(400):
        m = int(rng.integers(0, 40))
        ids = np.arange(next_id, next_id + m)
        next_id += m
        # ties in f on purpose (rounded values), some infinite, a few goal entries
        f = np.round(rng.uniform(0, 10, m), 1)
        f[rng.random(m) < 0.05] = np.inf
        goal = step % 17 == 0
        node_key[ids] = -1 if goal else rng.integers(0, n_keys, m)
        if not goal:
            best_id[node_key[ids]] = ids  # later nodes supersede earlier ones of their key
        ours.push(f, ids, goal=goal)
        for value, nid in zip(f.tolist(), ids.tolist(), strict=True):
            if np.isfinite(value):
                heapq.heappush(ref, (value, nid, int(goal)))
        size = int(rng.integers(1, 30))
        got, got_goal = ours.pop_batch(best_id, node_key, size)
        want, want_goal = _reference_pop_batch(ref, best_id, node_key, size)
        assert got.tolist() == want and got_goal == want_goal, step
        assert len(ours) == len(ref)
        if got_goal >= 0:  # a search stops at its goal; here the goal entry is taken off and the list goes on
            heapq.heappop(ref)
            ours = _rebuilt(ref)


def _rebuilt(ref) -> OpenList:
    out = OpenList(2)
    for value, nid, goal in ref:
        out.push(np.array([value]), np.array([nid]), goal=bool(goal))
    return out
