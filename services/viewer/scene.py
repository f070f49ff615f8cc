"""Pure geometry and colour helpers of the viewer: no Rerun, no bus, no clock.

Everything is in field coordinates (metres, radians, z up) or in image cells (row 0 = lowest y, as the
coordinator's MapSnapshot grids).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np

from shared.geometry import Shape

# A qualitative palette (Tableau 10): one colour per robot, in the scenario's robot order.
ROBOT_PALETTE: tuple[tuple[int, int, int], ...] = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (188, 189, 34),
    (23, 190, 207),
    (127, 127, 127),
)

MINE_STATUS_COLOURS: dict[str, tuple[int, int, int, int]] = {
    "candidate": (255, 200, 0, 255),
    "confirmed": (230, 30, 30, 255),
    "rejected": (130, 130, 130, 160),
}
DETECTION_COLOURS: dict[str, tuple[int, int, int, int]] = {
    "metal": (255, 220, 60, 255),
    "obstacle": (90, 160, 255, 255),
}
COVERAGE_RGBA: tuple[int, int, int, int] = (60, 170, 90, 110)  # a swept cell; unswept cells are transparent
PROBABILITY_ALPHA_MIN = 90  # alpha of the least probable non-zero cell, so faint evidence stays visible


def robot_colour(index: int) -> tuple[int, int, int]:
    """The colour of the robot at `index` in the fleet's order (cycles after ten robots)."""
    return ROBOT_PALETTE[index % len(ROBOT_PALETTE)]


def quaternion_z(phi) -> np.ndarray:
    """Quaternions (x, y, z, w) of rotations by `phi` radians about z; phi scalar or (N,) -> (4,) or (N, 4)."""
    phi = np.asarray(phi, dtype=np.float64)
    half = phi / 2.0
    zeros = np.zeros_like(half)
    return np.stack([zeros, zeros, np.sin(half), np.cos(half)], axis=-1)


def rectangle_strip(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    """A closed (5, 2) polyline around the axis-aligned rectangle [x0, x1] x [y0, y1]."""
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]], dtype=np.float64)


def closed(polygon: np.ndarray) -> np.ndarray:
    """The polygon (N, 2) with its first vertex repeated at the end, as a closed polyline."""
    polygon = np.asarray(polygon, dtype=np.float64)
    return np.vstack([polygon, polygon[:1]])


def shape_outlines(shapes: Iterable[Shape], tolerance_m: float) -> list[np.ndarray]:
    """Closed outlines of obstacles, curves approximated within `tolerance_m` metres."""
    return [closed(s.as_polygon(0.0, tolerance_m)) for s in shapes]


def prism_strips(outline: np.ndarray, height_m: float) -> list[np.ndarray]:
    """Wireframe of the vertical prism over a closed 2D outline: bottom, top and vertical edges as 3D strips."""
    outline = np.asarray(outline, dtype=np.float64)
    n = len(outline)
    bottom = np.column_stack([outline, np.zeros(n)])
    top = np.column_stack([outline, np.full(n, height_m)])
    strips = [bottom, top]
    strips += [np.array([bottom[i], top[i]]) for i in range(n - 1)]
    return strips


def lane_strips(lanes: Sequence[tuple[float, float, float, float]]) -> list[np.ndarray]:
    """One 2-point strip per lane (x0, y0, x1, y1)."""
    return [np.array([[x0, y0], [x1, y1]], dtype=np.float64) for x0, y0, x1, y1 in lanes]


def circle_strip(x: float, y: float, radius_m: float, tolerance_m: float) -> np.ndarray:
    """A closed polyline circumscribing the circle, no point more than `tolerance_m` outside it."""
    n = 8
    while n < 256 and radius_m / math.cos(math.pi / n) - radius_m > tolerance_m:
        n *= 2
    rv = radius_m / math.cos(math.pi / n)
    t = np.arange(n + 1) * (2.0 * math.pi / n)
    return np.column_stack([x + rv * np.cos(t), y + rv * np.sin(t)])


def grid_bytes_to_array(data: bytes, rows: int, cols: int) -> np.ndarray:
    """A MapSnapshot grid (uint8 per cell, row-major, row 0 = lowest y) as a (rows, cols) array."""
    arr = np.frombuffer(data, dtype=np.uint8)
    if arr.size != rows * cols:
        raise ValueError(f"grid of {arr.size} bytes does not match {rows} x {cols} cells")
    return arr.reshape(rows, cols)


def coverage_rgba(coverage: np.ndarray) -> np.ndarray:
    """(rows, cols, 4) uint8 image: swept cells (non-zero) tinted, the rest transparent."""
    out = np.zeros((*coverage.shape, 4), dtype=np.uint8)
    out[coverage > 0] = COVERAGE_RGBA
    return out


def colormap_lut(name: str = "inferno") -> np.ndarray:
    """A (256, 3) uint8 lookup table of a matplotlib colour map."""
    from matplotlib import colormaps  # imported here: matplotlib is slow to import and needed once

    return (colormaps[name](np.arange(256))[:, :3] * 255.0).round().astype(np.uint8)


def probability_rgba(probability_u8: np.ndarray, lut: np.ndarray) -> np.ndarray:
    """(rows, cols, 4) uint8 image of a mine-probability grid (probability * 255) through a colour map.

    Zero-probability cells are transparent; the others are opaque in proportion to their probability, never
    fainter than PROBABILITY_ALPHA_MIN.
    """
    p = np.asarray(probability_u8, dtype=np.uint8)
    out = np.empty((*p.shape, 4), dtype=np.uint8)
    out[..., :3] = lut[p]
    alpha = PROBABILITY_ALPHA_MIN + (p.astype(np.uint16) * (255 - PROBABILITY_ALPHA_MIN)) // 255
    out[..., 3] = np.where(p > 0, alpha, 0).astype(np.uint8)
    return out


def derived_tick(stamp_s: float, period_s: float) -> int:
    """The control tick of a message that carries only a stamp (stamp / period, rounded)."""
    return max(0, int(round(stamp_s / period_s)))
