"""The ground record of the swing sweep (services/robot_agent/ground.py): cells known only when all of them has
been under the footprint or the body."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.robot_agent.ground import GroundRecord

BOUNDS = (0.0, 0.0, 0.6, 0.4)


@pytest.mark.parametrize("seg", [(0.1, 0.1, 0.4, 0.2), (0.3, 0.3, 0.28, 0.05), (0.2, 0.2, 0.2 + 1e-4, 0.2)])
def test_a_segment_marks_what_the_footprint_covers_moving_along_it(seg):
    """What a footprint marks moving straight from one pose to the next is the union of the discs along the
    way (400 of them here), no more and no less."""
    x0, y0, x1, y1 = seg
    g = GroundRecord(BOUNDS)
    g.mark_segment(x0, y0, x1, y1, 0.025)
    dense = GroundRecord(BOUNDS)
    for t in np.linspace(0.0, 1.0, 400):
        dense.mark(x0 + t * (x1 - x0), y0 + t * (y1 - y0), 0.025)
    assert g.known.sum() > 0
    # a disc sampled 400 times along the way may miss a cell at the capsule's rim the segment has: a few
    assert (dense.known & ~g.known).sum() == 0
    assert (g.known & ~dense.known).sum() <= 0.002 * g.known.sum() + 2


def test_a_segment_marks_only_cells_wholly_within_its_reach():
    g = GroundRecord(BOUNDS)
    g.mark_segment(0.1, 0.2, 0.5, 0.2, 0.025)
    cx, cy = g.centres()
    # a known cell's farthest point is within the radius of the segment (here: of the line y = 0.2)
    far = np.abs(cy - 0.2) + g.cell_m * math.sqrt(0.5)
    assert (far[g.known] <= 0.025 + 1e-12).all()
    assert g.known[(np.abs(cy - 0.2) < 0.02) & (cx > 0.13) & (cx < 0.47)].all()  # and every such cell is
    dx, dy = g.unknown(0.3, 0.2, 0.02)
    assert len(dx) == 0  # the middle of the swath is known
    dx, dy = g.unknown(0.3, 0.2, 0.03)
    assert len(dx) > 0 and (np.hypot(dx, dy) > 0.02).all()
