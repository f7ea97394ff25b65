"""Where things go in the scene: the layout of the map, its colour scale and its labels, and the plane-to-3-D
conversions every drawing part uses (points at a height, circles, outlines, yaw rotations).

The scene is x east, y north, z up, in m; the top-down view sees z only as the order in which items are drawn.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from planner.model.scenario import Scenario
from planner.model.world import RectObstacle

__all__ = ["Layout", "circle", "layout", "rounded_rect", "xyz", "yaw_quat"]


def xyz(xy: np.ndarray, z: float) -> np.ndarray:
    """Plane points (N, 2 or more) at height ``z``, as the float32 (N, 3) array Rerun stores."""
    xy = np.asarray(xy, dtype=np.float64)
    return np.column_stack([xy[:, 0], xy[:, 1], np.full(len(xy), z)]).astype(np.float32)


def circle(cx: float, cy: float, r: float, z: float, n: int = 64) -> np.ndarray:
    """A closed circle of ``n`` segments at height ``z``."""
    a = np.linspace(0.0, 2.0 * math.pi, n + 1)
    return xyz(np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a)]), z)


def rounded_rect(ob: RectObstacle, grow: float, z: float, n_arc: int = 12) -> np.ndarray:
    """Outline of a rotated rectangle grown by ``grow`` (rounded corners)."""
    hx, hy = float(ob.half_x), float(ob.half_y)
    pts = []
    for (sx, sy), a0 in (((1, 1), 0.0), ((-1, 1), math.pi / 2), ((-1, -1), math.pi), ((1, -1), 1.5 * math.pi)):
        a = np.linspace(a0, a0 + math.pi / 2, n_arc)
        pts.append(np.column_stack([sx * hx + grow * np.cos(a), sy * hy + grow * np.sin(a)]))
    p = np.vstack(pts + [pts[0][:1]])
    c, s = math.cos(ob.angle), math.sin(ob.angle)
    rot = np.column_stack([ob.cx + c * p[:, 0] - s * p[:, 1], ob.cy + s * p[:, 0] + c * p[:, 1]])
    return xyz(rot, z)


def yaw_quat(theta: np.ndarray) -> np.ndarray:
    """Quaternions (x, y, z, w) of rotations by ``theta`` about +z."""
    th = np.asarray(theta, dtype=np.float64)
    return np.column_stack([np.zeros_like(th), np.zeros_like(th), np.sin(th / 2), np.cos(th / 2)])


@dataclasses.dataclass(frozen=True)
class Layout:
    """Where the map, the colour scale and the axis labels go in the scene (m), from the workspace alone."""

    xmin: float
    xmax: float
    ymin: float
    ymax: float

    @property
    def size(self) -> float:
        return max(self.xmax - self.xmin, self.ymax - self.ymin)

    @property
    def bar_x(self) -> tuple[float, float]:
        x0 = self.xmax + 0.05 * self.size
        return x0, x0 + 0.035 * self.size

    @property
    def label_offset(self) -> float:
        """How far below a marker its label is anchored (clear of the marker at the default zoom)."""
        return 0.03 * self.size

    @property
    def arrow_length(self) -> float:
        return 0.045 * self.size

    def camera(self) -> tuple[list[float], list[float]]:
        """(eye position, look target): straight above the scene, looking down, far enough to frame it."""
        left = self.xmin - 0.09 * self.size  # the y-axis labels
        right = self.bar_x[1] + 0.09 * self.size  # the colour scale and its labels
        bottom = self.ymin - 0.08 * self.size
        top = self.ymax + 0.04 * self.size
        cx, cy = (left + right) / 2, (bottom + top) / 2
        return [cx, cy, 1.25 * max(right - left, top - bottom)], [cx, cy, 0.0]


def layout(scenario: Scenario) -> Layout:
    """The layout of ``scenario``'s workspace."""
    ws = scenario.workspace
    return Layout(float(ws.xmin), float(ws.xmax), float(ws.ymin), float(ws.ymax))
