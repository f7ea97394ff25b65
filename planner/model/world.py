"""Workspace, obstacles and the soft-obstacle zone (Suh & Oh, Sec. IV-A).

The zone of radius r around every obstacle holds the states from which the robot may collide because of
its actuator bounds. As in the paper, no random sample is drawn in it and no trajectory may enter it.
Phi(x) grades it: 1 inside an obstacle (d <= 0), 0 beyond the zone (d > r), and a logistic in between.

Note on Phi's sign: the paper prints 1 / (1 + exp(-nu (d - r/2))), which *increases* with the distance d
and contradicts its own end values (Phi = 1 at d = 0, 0 for d > r). We use 1 / (1 + exp(nu (d - r/2))),
which decreases from ~1 at the obstacle to ~0 at the zone's edge, as the text describes.

The workspace border: a state is free only at least ``border_margin`` = 0.25 m inside it. The paper's
field has no walls; our MuJoCo arena stands its walls on the border, and the robot's collision footprint
has a radius of 0.195 m, so a plan running along the border would drive the robot into a wall. 0.25 m
leaves the footprint plus ~5 cm of tracking error (docs/design/border-margin.md). ``border_margin`` = 0
gives the paper's workspace.

This module knows geometry only: no cost map, no robot dynamics.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from planner.maps.costmap import CostMap

__all__ = ["CircleObstacle", "RectObstacle", "Workspace", "World"]

DISTANCE_GRID_M = 0.1  # spacing of the cached signed-distance grid that screens feasibility queries
BORDER_MARGIN_M = 0.25  # free states stay this far inside the workspace border (module docstring)


@dataclass(frozen=True)
class Workspace:
    """Axis-aligned rectangle [xmin, xmax] x [ymin, ymax] (m)."""

    xmin: float
    xmax: float
    ymin: float
    ymax: float

    @property
    def extent(self) -> tuple[float, float, float, float]:
        return (self.xmin, self.xmax, self.ymin, self.ymax)

    @property
    def size(self) -> tuple[float, float]:
        return (self.xmax - self.xmin, self.ymax - self.ymin)

    def contains_xy(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return (x >= self.xmin) & (x <= self.xmax) & (y >= self.ymin) & (y <= self.ymax)

    def border_distance_xy(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Distance (m) to the nearest border, positive inside, negative outside."""
        return np.minimum(np.minimum(x - self.xmin, self.xmax - x), np.minimum(y - self.ymin, self.ymax - y))


@dataclass(frozen=True)
class CircleObstacle:
    """Disk of ``radius`` (m) centred at (cx, cy) (m)."""

    cx: float
    cy: float
    radius: float


@dataclass(frozen=True)
class RectObstacle:
    """Rectangle centred at (cx, cy) (m) with half-sides (half_x, half_y) (m), rotated by ``angle`` (rad)."""

    cx: float
    cy: float
    half_x: float
    half_y: float
    angle: float = 0.0


@dataclass(frozen=True)
class World:
    """Workspace plus obstacles plus soft-obstacle zone (radius ``zone_radius`` m, logistic slope ``nu`` 1/m);
    free states keep ``border_margin`` (m) from the workspace border (module docstring)."""

    workspace: Workspace
    obstacles: tuple[CircleObstacle | RectObstacle, ...] = ()
    zone_radius: float = 1.5
    nu: float = 5.0
    border_margin: float = BORDER_MARGIN_M
    _circles: np.ndarray = field(init=False, repr=False, compare=False)
    _rects: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        circles = [(o.cx, o.cy, o.radius) for o in self.obstacles if isinstance(o, CircleObstacle)]
        rects = [
            (o.cx, o.cy, o.half_x, o.half_y, np.cos(o.angle), np.sin(o.angle))
            for o in self.obstacles
            if isinstance(o, RectObstacle)
        ]
        object.__setattr__(self, "_circles", np.array(circles, dtype=float).reshape(-1, 3))
        object.__setattr__(self, "_rects", np.array(rects, dtype=float).reshape(-1, 6))

    @property
    def circles(self) -> np.ndarray:
        """(K, 3) array of (cx, cy, radius) for the circular obstacles."""
        return self._circles

    @property
    def rects(self) -> np.ndarray:
        """(K, 6) array of (cx, cy, half_x, half_y, cos angle, sin angle) for the rectangular obstacles."""
        return self._rects

    def signed_distance_xy(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Signed distance (m) to the nearest obstacle (negative inside), +inf with no obstacles.

        x and y are arrays of one shape; the result has that shape. Vectorised over points and obstacles.
        """
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        best = np.full(x.shape, np.inf)
        for cx, cy, r in self._circles:
            np.minimum(best, np.hypot(x - cx, y - cy) - r, out=best)
        for cx, cy, hx, hy, c, s in self._rects:
            dx, dy = x - cx, y - cy
            qx = np.abs(c * dx + s * dy) - hx
            qy = np.abs(-s * dx + c * dy) - hy
            outside = np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0))
            inside = np.minimum(np.maximum(qx, qy), 0.0)
            np.minimum(best, outside + inside, out=best)
        return best

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance (m) to the nearest obstacle for points (..., 2)."""
        p = np.asarray(points, dtype=float)
        return self.signed_distance_xy(p[..., 0], p[..., 1])

    @property
    def free_extent(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) (m) of the part of the workspace a free state may occupy: the workspace
        less ``border_margin`` on every side (borders included)."""
        ws, m = self.workspace, self.border_margin
        return (ws.xmin + m, ws.xmax - m, ws.ymin + m, ws.ymax - m)

    def inside_xy(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """True where a point is at least ``border_margin`` inside the workspace."""
        x0, x1, y0, y1 = self.free_extent
        return (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)

    def is_free_xy(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """True where a point is at least ``border_margin`` inside the workspace and outside every
        soft-obstacle zone.

        Exact, but fast: the signed distance is 1-Lipschitz, so its bilinear interpolation on a grid of
        spacing h is within h / sqrt(2) of the truth. Points whose interpolated distance is more than h
        from the zone's edge are decided by the grid; only the few in that band get the exact distance.
        """
        free = self.inside_xy(x, y)
        if not len(self.obstacles):
            return free
        grid = self.distance_grid
        approx = grid.values_xy(x, y)
        h = max(grid.hx, grid.hy)
        free &= approx > self.zone_radius
        band = np.abs(approx - self.zone_radius) <= h
        if band.any():
            free[band] = self.inside_xy(x[band], y[band]) & (
                self.signed_distance_xy(x[band], y[band]) > self.zone_radius
            )
        return free

    @cached_property
    def distance_grid(self) -> CostMap:
        """The signed distance (m) on a ``DISTANCE_GRID_M`` node grid over the workspace, interpolated
        bilinearly (a :class:`~planner.maps.costmap.CostMap` used as a grid interpolator): the cheap
        screen of :meth:`is_free_xy`. Built on first use."""
        ws = self.workspace
        nx = int(np.ceil((ws.xmax - ws.xmin) / DISTANCE_GRID_M)) + 1
        ny = int(np.ceil((ws.ymax - ws.ymin) / DISTANCE_GRID_M)) + 1
        gx, gy = np.meshgrid(np.linspace(ws.xmin, ws.xmax, nx), np.linspace(ws.ymin, ws.ymax, ny))
        return CostMap(self.signed_distance_xy(gx, gy), ws.extent)

    def with_clearance(self, clearance: float) -> World:
        """This world with every zone and the border margin grown by ``clearance`` (m); the same obstacles,
        so the signed-distance grid is shared."""
        if clearance == 0:
            return self
        grown = dataclasses.replace(
            self, zone_radius=self.zone_radius + clearance, border_margin=self.border_margin + clearance
        )
        if self.obstacles:
            grown.__dict__["distance_grid"] = self.distance_grid  # the cached_property's slot
        return grown

    def is_free(self, points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, dtype=float)
        return self.is_free_xy(p[..., 0], p[..., 1])

    def phi(self, points: np.ndarray) -> np.ndarray:
        """Soft-obstacle function Phi in [0, 1] of Sec. IV-A (sign as explained in the module docstring)."""
        d = self.signed_distance(points)
        r = self.zone_radius
        with np.errstate(over="ignore"):
            logistic = 1.0 / (1.0 + np.exp(self.nu * (d - r / 2.0)))
        return np.where(d <= 0.0, 1.0, np.where(d > r, 0.0, logistic))

    def sample_free(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` points uniform over the free space (workspace minus zones), by rejection, shape (n, 2)."""
        out = np.empty((0, 2))
        ws = self.workspace
        while out.shape[0] < n:
            m = max(2 * (n - out.shape[0]), 16)
            cand = np.column_stack([rng.uniform(ws.xmin, ws.xmax, m), rng.uniform(ws.ymin, ws.ymax, m)])
            out = np.vstack([out, cand[self.is_free(cand)]])
        return out[:n]
