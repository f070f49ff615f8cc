"""The simulator's world from a resolved scenario: obstacles as arrays of circles and segments, mines as points.

Everything here is vectorised over query points (robots, sensors) so one numpy call answers for every robot.
The field's edge is not a wall: an open mine field has none.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shared.geometry import Circle, Polygon, Rect, Shape
from shared.scenario import Scenario


@dataclass(frozen=True)
class World:
    """Obstacles split into circles (cx, cy, r) and edges (ax, ay, bx, by); mines with their metal signature."""

    shapes: tuple[Shape, ...]
    circle_xyr: np.ndarray  # (C, 3)
    circle_obstacle: np.ndarray  # (C,) index into shapes
    seg_ab: np.ndarray  # (S, 4)
    seg_obstacle: np.ndarray  # (S,) index into shapes
    mine_xy: np.ndarray  # (M, 2)
    mine_signature: np.ndarray  # (M,) 0..1, scales the detector's level

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> World:
        """The world of a scenario whose random objects are already placed (`Scenario.resolved()`)."""
        if scenario.random is not None and (scenario.random.mines or scenario.random.obstacles):
            raise ValueError(f"scenario {scenario.name}: resolve it first (Scenario.resolved())")
        circles, circle_obs, segs, seg_obs = [], [], [], []
        for k, o in enumerate(scenario.obstacles):
            if isinstance(o, Circle):
                circles.append((o.x, o.y, o.radius))
                circle_obs.append(k)
                continue
            # rectangles and polygons are exact; another kind of shape: its outline, approximated from outside
            pts = o.as_polygon() if isinstance(o, Rect | Polygon) else o.as_polygon(0.0, 0.001)
            nxt = np.roll(pts, -1, axis=0)
            for a, b in zip(pts, nxt, strict=True):
                segs.append((a[0], a[1], b[0], b[1]))
                seg_obs.append(k)
        mines = [(m.x, m.y) for m in scenario.mines]
        signature = [float(getattr(m, "signature", 1.0)) for m in scenario.mines]
        return cls(
            shapes=tuple(scenario.obstacles),
            circle_xyr=np.asarray(circles, dtype=float).reshape(-1, 3),
            circle_obstacle=np.asarray(circle_obs, dtype=np.int64),
            seg_ab=np.asarray(segs, dtype=float).reshape(-1, 4),
            seg_obstacle=np.asarray(seg_obs, dtype=np.int64),
            mine_xy=np.asarray(mines, dtype=float).reshape(-1, 2),
            mine_signature=np.asarray(signature, dtype=float),
        )

    @property
    def n_obstacles(self) -> int:
        return len(self.shapes)

    def clearance(self, x: np.ndarray, y: np.ndarray, radius: np.ndarray) -> np.ndarray:
        """(n, n_obstacles) gap between discs at (x, y) of `radius` and each obstacle; < 0 is an overlap."""
        n = len(x)
        out = np.full((n, self.n_obstacles), np.inf)
        if len(self.circle_xyr):
            c = self.circle_xyr
            d = np.hypot(x[:, None] - c[:, 0], y[:, None] - c[:, 1]) - c[:, 2] - radius[:, None]
            out[:, self.circle_obstacle] = d
        if len(self.seg_ab):
            d = point_segment_distance(x[:, None], y[:, None], self.seg_ab) - radius[:, None]
            gap = np.full((n, self.n_obstacles), np.inf)
            np.minimum.at(gap.T, self.seg_obstacle, d.T)
            out = np.minimum(out, gap)
        return out

    def outlines(self) -> tuple[tuple[tuple[float, float], ...], ...]:
        """Every obstacle as a polygon (for SimWorld)."""
        return tuple(tuple((float(px), float(py)) for px, py in o.as_polygon()) for o in self.shapes)


def point_segment_distance(px: np.ndarray, py: np.ndarray, seg_ab: np.ndarray) -> np.ndarray:
    """Distance from points (broadcast against the last axis) to segments (S, 4)."""
    ax, ay, bx, by = seg_ab[:, 0], seg_ab[:, 1], seg_ab[:, 2], seg_ab[:, 3]
    ex, ey = bx - ax, by - ay
    l2 = np.maximum(ex * ex + ey * ey, 1e-300)
    t = np.clip(((px - ax) * ex + (py - ay) * ey) / l2, 0.0, 1.0)
    return np.hypot(px - (ax + t * ex), py - (ay + t * ey))


def points_to_chords(px, py, x0, y0, x1, y1) -> np.ndarray:
    """Distance from points (M,) to each robot's straight move (n,) from (x0, y0) to (x1, y1): (n, M)."""
    ex, ey = (x1 - x0)[:, None], (y1 - y0)[:, None]
    l2 = np.maximum(ex * ex + ey * ey, 1e-300)
    wx, wy = px[None, :] - x0[:, None], py[None, :] - y0[:, None]
    t = np.clip((wx * ex + wy * ey) / l2, 0.0, 1.0)
    return np.hypot(wx - t * ex, wy - t * ey)
