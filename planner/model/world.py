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

from planner.model.screen import SCREEN_CLAMP_M, DistanceScreen

__all__ = ["CircleObstacle", "RectObstacle", "Workspace", "World"]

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
        for circle in self._circles:
            np.minimum(best, _circle_distance(x, y, *circle), out=best)
        for rect in self._rects:
            np.minimum(best, _rect_distance(x, y, *rect), out=best)
        return best

    def obstacle_distance_xy(self, k: int, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Signed distance (m) to obstacle ``k`` of ``obstacles`` alone (negative inside)."""
        o = self.obstacles[k]
        if isinstance(o, CircleObstacle):
            return _circle_distance(x, y, o.cx, o.cy, o.radius)
        return _rect_distance(x, y, o.cx, o.cy, o.half_x, o.half_y, np.cos(o.angle), np.sin(o.angle))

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

        Exact, but fast: the clamped signed distance of :attr:`screen` is 1-Lipschitz, so its bilinear
        interpolation on a grid of spacing h is within h / sqrt(2) of it. Points whose interpolated distance
        is more than h from the zone's edge are decided by the screen; only the few in that band get the
        exact distance (and, for a zone wider than the screen's clamp, those where it is clamped).
        """
        free = self.inside_xy(x, y)
        if not len(self.obstacles):
            return free
        screen = self.screen
        approx = screen.values_xy(x, y)
        h = max(screen.hx, screen.hy)
        zr = self.zone_radius
        clamped = approx >= screen.clamp - h
        free &= (approx > zr) | clamped
        band = np.abs(approx - zr) <= h
        if zr >= screen.clamp - 2.0 * h:
            band |= clamped
        if band.any():
            free[band] = self.inside_xy(x[band], y[band]) & (
                self.signed_distance_xy(x[band], y[band]) > self.zone_radius
            )
        return free

    @cached_property
    def screen(self) -> DistanceScreen:
        """The signed distance (m) clamped at the zone radius plus ``SCREEN_CLAMP_M``, on the tiled node grid
        of :mod:`planner.model.screen`: the cheap screen of :meth:`is_free_xy`. Built on first use."""
        return DistanceScreen(self, self.zone_radius + SCREEN_CLAMP_M)

    def with_clearance(self, clearance: float) -> World:
        """This world with every zone and the border margin grown by ``clearance`` (m); the same obstacles,
        so the distance screen is shared."""
        if clearance == 0:
            return self
        grown = dataclasses.replace(
            self, zone_radius=self.zone_radius + clearance, border_margin=self.border_margin + clearance
        )
        if self.obstacles:
            grown.__dict__["screen"] = self.screen  # the cached_property's slot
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


def _circle_distance(x: np.ndarray, y: np.ndarray, cx: float, cy: float, r: float) -> np.ndarray:
    """Signed distance (m) to the disc of centre (cx, cy) and radius r."""
    return np.hypot(x - cx, y - cy) - r


def _rect_distance(
    x: np.ndarray, y: np.ndarray, cx: float, cy: float, hx: float, hy: float, c: float, s: float
) -> np.ndarray:
    """Signed distance (m) to the rectangle of centre (cx, cy), half sides hx, hy, axes rotated by the angle
    of cosine c and sine s."""
    dx, dy = x - cx, y - cy
    qx = np.abs(c * dx + s * dy) - hx
    qy = np.abs(-s * dx + c * dy) - hy
    return np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0)) + np.minimum(np.maximum(qx, qy), 0.0)
