"""Shapes of the field (circles, axis-aligned rectangles, polygons), vectorised over query points.

Pure numpy. Used by the scenario checks, the planners' grid, the coordinator's lanes and the simulator.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np


class Shape(ABC):
    """An obstacle's outline in field coordinates (metres)."""

    known: bool

    @abstractmethod
    def contains(self, x, y, margin: float = 0.0):
        """True where (x, y) is inside the shape grown by `margin` metres (arrays broadcast)."""

    @abstractmethod
    def distance(self, x, y):
        """Distance from (x, y) to the shape, 0 inside (arrays broadcast)."""

    @abstractmethod
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax)."""

    @abstractmethod
    def as_polygon(self, margin: float = 0.0, tolerance: float = 0.002) -> np.ndarray:
        """An (N, 2) counter-clockwise polygon that contains the shape grown by `margin`.

        Curves are approximated from outside: no point of the true grown shape lies outside the polygon, and no
        polygon point is more than `tolerance` metres outside it.
        """

    def ray_distance(self, ox: float, oy: float, dx: float, dy: float, max_range: float) -> float:
        """Distance along the unit ray (dx, dy) from (ox, oy) to the shape's boundary, inf if none."""
        poly = self.as_polygon(0.0, 0.001)
        return ray_polygon(ox, oy, dx, dy, poly, max_range)


@dataclass(frozen=True)
class Circle(Shape):
    x: float
    y: float
    radius: float
    known: bool = False

    def contains(self, x, y, margin: float = 0.0):
        return (np.asarray(x) - self.x) ** 2 + (np.asarray(y) - self.y) ** 2 <= (self.radius + margin) ** 2

    def distance(self, x, y):
        return np.maximum(np.hypot(np.asarray(x) - self.x, np.asarray(y) - self.y) - self.radius, 0.0)

    def bounds(self):
        r = self.radius
        return (self.x - r, self.y - r, self.x + r, self.y + r)

    def as_polygon(self, margin: float = 0.0, tolerance: float = 0.002) -> np.ndarray:
        r = self.radius + margin
        # circumscribed regular n-gon: its vertices lie r/cos(pi/n) from the centre
        n = 8
        while r / math.cos(math.pi / n) - r > tolerance and n < 256:
            n *= 2
        rv = r / math.cos(math.pi / n)
        t = np.arange(n) * (2 * math.pi / n)
        return np.column_stack([self.x + rv * np.cos(t), self.y + rv * np.sin(t)])

    def ray_distance(self, ox, oy, dx, dy, max_range):
        fx, fy = ox - self.x, oy - self.y
        b = fx * dx + fy * dy
        c = fx * fx + fy * fy - self.radius**2
        disc = b * b - c
        if disc < 0:
            return math.inf
        sq = math.sqrt(disc)
        t = -b - sq
        if t < 0:
            t = -b + sq if c < 0 else math.inf
            if c < 0:
                return 0.0
        return t if t <= max_range else math.inf


@dataclass(frozen=True)
class Rect(Shape):
    """Axis-aligned rectangle given by its centre and size."""

    x: float
    y: float
    width: float
    height: float
    known: bool = False

    def contains(self, x, y, margin: float = 0.0):
        return self.distance(x, y) <= margin

    def distance(self, x, y):
        dx = np.maximum(np.abs(np.asarray(x) - self.x) - self.width / 2, 0.0)
        dy = np.maximum(np.abs(np.asarray(y) - self.y) - self.height / 2, 0.0)
        return np.hypot(dx, dy)

    def bounds(self):
        return (self.x - self.width / 2, self.y - self.height / 2, self.x + self.width / 2, self.y + self.height / 2)

    def as_polygon(self, margin: float = 0.0, tolerance: float = 0.002) -> np.ndarray:
        x0, y0, x1, y1 = self.bounds()
        corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
        if margin <= 0:
            return corners
        return _grow_convex(corners, margin, tolerance)


@dataclass(frozen=True)
class Polygon(Shape):
    points: tuple[tuple[float, float], ...]
    known: bool = False

    @property
    def array(self) -> np.ndarray:
        pts = np.asarray(self.points, dtype=float)
        if _signed_area(pts) < 0:
            pts = pts[::-1]
        return pts

    def contains(self, x, y, margin: float = 0.0):
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        inside = points_in_polygon(x, y, self.array)
        if margin > 0:
            inside = inside | (segments_distance(x, y, self.array) <= margin)
        return inside

    def distance(self, x, y):
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        d = segments_distance(x, y, self.array)
        return np.where(points_in_polygon(x, y, self.array), 0.0, d)

    def bounds(self):
        a = self.array
        return (float(a[:, 0].min()), float(a[:, 1].min()), float(a[:, 0].max()), float(a[:, 1].max()))

    def as_polygon(self, margin: float = 0.0, tolerance: float = 0.002) -> np.ndarray:
        pts = self.array
        if margin <= 0:
            return pts
        if is_convex(pts):
            return _grow_convex(pts, margin, tolerance)
        # non-convex: grow the convex hull would over-block; offset each vertex along its bisector (mitred)
        return _mitre_offset(pts, margin)


def _signed_area(pts: np.ndarray) -> float:
    x, y = pts[:, 0], pts[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def is_convex(pts: np.ndarray) -> bool:
    d1 = np.roll(pts, -1, axis=0) - pts
    d2 = np.roll(d1, -1, axis=0)
    cross = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    return bool(np.all(cross >= -1e-12) or np.all(cross <= 1e-12))


def _grow_convex(pts: np.ndarray, margin: float, tolerance: float) -> np.ndarray:
    """Minkowski sum of a convex CCW polygon and a disc, with arcs approximated from outside."""
    out = []
    n = len(pts)
    for i in range(n):
        p_prev, p, p_next = pts[i - 1], pts[i], pts[(i + 1) % n]
        e_in = p - p_prev
        e_out = p_next - p
        a0 = math.atan2(e_in[1], e_in[0]) - math.pi / 2  # outward normal of the incoming edge
        a1 = math.atan2(e_out[1], e_out[0]) - math.pi / 2
        sweep = (a1 - a0) % (2 * math.pi)
        if sweep > math.pi:
            sweep = 0.0
        steps = 1
        while margin / math.cos(sweep / (2 * steps)) - margin > tolerance and steps < 64:
            steps *= 2
        rv = margin / math.cos(sweep / (2 * steps)) if sweep > 0 else margin
        # the first and last points are on the edge normals at distance margin; the middle ones circumscribe
        out.append(p + margin * np.array([math.cos(a0), math.sin(a0)]))
        for k in range(steps):
            a = a0 + sweep * (k + 0.5) / steps
            out.append(p + rv * np.array([math.cos(a), math.sin(a)]))
        out.append(p + margin * np.array([math.cos(a1), math.sin(a1)]))
    return np.asarray(out)


def _mitre_offset(pts: np.ndarray, margin: float) -> np.ndarray:
    out = []
    n = len(pts)
    for i in range(n):
        p_prev, p, p_next = pts[i - 1], pts[i], pts[(i + 1) % n]
        n0 = _normal(p - p_prev)
        n1 = _normal(p_next - p)
        bis = n0 + n1
        norm = np.hypot(*bis)
        if norm < 1e-9:
            out.append(p + margin * n0)
            continue
        bis /= norm
        cos_half = max(float(np.dot(bis, n0)), 0.2)
        out.append(p + bis * margin / cos_half)
    return np.asarray(out)


def _normal(e: np.ndarray) -> np.ndarray:
    length = math.hypot(e[0], e[1])
    return np.array([e[1] / length, -e[0] / length])


def points_in_polygon(x: np.ndarray, y: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Even-odd test for many points against one polygon (boundary counts as inside within 1e-12)."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    inside = np.zeros(np.broadcast(x, y).shape, dtype=bool)
    xs, ys = poly[:, 0], poly[:, 1]
    xj, yj = np.roll(xs, 1), np.roll(ys, 1)
    for xi_, yi_, xj_, yj_ in zip(xs, ys, xj, yj, strict=True):
        cond = (yi_ > y) != (yj_ > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xcross = (xj_ - xi_) * (y - yi_) / (yj_ - yi_) + xi_
        inside ^= cond & (x < xcross)
    return inside


def segments_distance(x: np.ndarray, y: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance from points to the closed polyline `poly`."""
    x = np.asarray(x, dtype=float)[..., None]
    y = np.asarray(y, dtype=float)[..., None]
    a = poly
    b = np.roll(poly, -1, axis=0)
    abx, aby = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    l2 = abx * abx + aby * aby
    l2 = np.where(l2 == 0, 1e-18, l2)
    t = np.clip(((x - a[:, 0]) * abx + (y - a[:, 1]) * aby) / l2, 0.0, 1.0)
    dx = x - (a[:, 0] + t * abx)
    dy = y - (a[:, 1] + t * aby)
    return np.sqrt(dx * dx + dy * dy).min(axis=-1)


def ray_polygon(ox: float, oy: float, dx: float, dy: float, poly: np.ndarray, max_range: float) -> float:
    """Distance along the unit ray (dx, dy) to the first edge of `poly`, inf if none within max_range."""
    a = poly
    b = np.roll(poly, -1, axis=0)
    ex, ey = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    denom = dx * ey - dy * ex
    wx, wy = a[:, 0] - ox, a[:, 1] - oy
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (wx * ey - wy * ex) / denom
        s = (wx * dy - wy * dx) / denom
    ok = (np.abs(denom) > 1e-15) & (t >= 0) & (s >= 0) & (s <= 1)
    if not ok.any():
        return math.inf
    best = float(t[ok].min())
    return best if best <= max_range else math.inf


def segment_point_distance(p0, p1, q) -> float:
    """Distance from point q to segment p0-p1."""
    p0 = np.asarray(p0, dtype=float)
    p1 = np.asarray(p1, dtype=float)
    q = np.asarray(q, dtype=float)
    d = p1 - p0
    l2 = float(d @ d)
    t = 0.0 if l2 == 0 else min(1.0, max(0.0, float((q - p0) @ d) / l2))
    return float(np.hypot(*(p0 + t * d - q)))
