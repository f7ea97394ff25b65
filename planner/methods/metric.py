"""The heuristic state distance D of Suh & Oh, Sec. IV-C, vectorised over tree nodes.

    D(x1, x2) = w_p |p1 - p2|^2 + w_a |theta1 - theta2|,

with w_p fixed at 1 and the heading weight raised from ``w_a`` to ``w_a_near`` once the squared position
distance falls below ``eps_b`` (m^2), so that among nearby nodes the one already pointing the right way
wins. The paper gives no values for w_a, w_a_near and eps_b; the defaults are chosen for the paper's
90 m workspace and 2 m/s car: a heading error of 1 rad counts like 1 m^2 of position far away
(where position dominates), and like 10 m^2 within 3 m (about one turning radius of 1.27 m plus a
control step), where heading decides whether the car can reach the point at all.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.model.dubins import wrap_angle

__all__ = ["DistanceMetric"]


@dataclass(frozen=True)
class DistanceMetric:
    """D of Sec. IV-C. w_p (1/m^2 scale, fixed 1), w_a and w_a_near (m^2/rad), eps_b (m^2)."""

    w_p: float = 1.0
    w_a: float = 1.0
    w_a_near: float = 10.0
    eps_b: float = 9.0

    def __call__(self, nodes: np.ndarray, target: np.ndarray) -> np.ndarray:
        """D from every node (M, 3) to one target state (3,) or to one target each (M, 3), shape (M,).

        A target heading of NaN means "any heading": the heading term is dropped (a random position
        sample has no heading).
        """
        nodes = np.asarray(nodes, dtype=float)
        target = np.asarray(target, dtype=float)
        if nodes.ndim != 2 or nodes.shape[1] != 3:
            raise ValueError(f"nodes: expected shape (M, 3) of (x m, y m, theta rad), got {nodes.shape}")
        d2 = (nodes[:, 0] - target[..., 0]) ** 2 + (nodes[:, 1] - target[..., 1]) ** 2
        dth = np.abs(wrap_angle(nodes[:, 2] - target[..., 2]))
        dth = np.where(np.isnan(dth), 0.0, dth)
        w_a = np.where(d2 < self.eps_b, self.w_a_near, self.w_a)
        return self.w_p * d2 + w_a * dth
