"""Routes: which side of each obstacle a path passes.

Refinement (:mod:`planner.methods.refine`) is local: it keeps a plan on its side of every obstacle. Two plans are
on the same route when their :func:`route_signature` agree; planners that keep several routes
(``ce-rrt-informed``) and the benchmarks' route statistics use it.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["route_signature"]


def route_signature(scenario, states: np.ndarray) -> tuple[int, ...]:
    """Homotopy signature of a path: for each obstacle, the whole number of turns by which the path's
    winding angle around the obstacle's centre differs from the straight start-goal segment's. Two paths
    with the same signature pass every obstacle on the same side (same homotopy class, for convex
    obstacles with the path's end joined to the goal)."""
    p = np.asarray(states, dtype=float)[:, :2]
    p = np.vstack([p, np.asarray(scenario.goal, dtype=float)[None, :]])  # close the path at the goal centre
    start, goal = p[0], p[-1]
    sig = []
    for ob in scenario.world.obstacles:
        c = np.array([ob.cx, ob.cy])

        def winding(path: np.ndarray, c: np.ndarray = c) -> float:
            ang = np.arctan2(path[:, 1] - c[1], path[:, 0] - c[0])
            return float(np.sum(np.angle(np.exp(1j * np.diff(ang)))))

        straight = winding(np.linspace(start, goal, 200))
        sig.append(int(round((winding(p) - straight) / (2 * math.pi))))
    return tuple(sig)
