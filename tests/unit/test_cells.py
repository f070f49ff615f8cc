"""The compiled footprint kernels (shared/_cells.c) give the same cells and the same bits as the numpy code they
stand in for: the coverage grid's segments and pass counts, the mine map's miss passes, an agent's swept credit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.coordinator.coverage import mark_segments, mark_segments_numpy
from services.coordinator.fusion import DetectorModel, MineMap
from shared import _cells
from shared.kinematics import RobotProfile

ORIGIN = (-0.3, 0.2)
ROWS, COLS = 90, 150


def _segments(rng: np.random.Generator, n: int) -> np.ndarray:
    """Poses' steps (short), a few long ones (cut in pieces), some of no length, some off the grid."""
    a = rng.uniform((-0.5, 0.0), (1.4, 1.3), size=(n, 2))
    kind = rng.integers(0, 4, size=n)
    step = np.where(kind[:, None] == 0, rng.normal(0.0, 0.01, size=(n, 2)),
                    np.where(kind[:, None] == 1, rng.normal(0.0, 0.3, size=(n, 2)), 0.0))
    step[kind == 3] = rng.normal(0.0, 0.005, size=(int((kind == 3).sum()), 2))
    return np.hstack([a, a + step])


@pytest.mark.parametrize("seed", range(40))
@pytest.mark.parametrize("lattice", [False, True])
def test_segments_and_pass_counts_are_the_numpy_code_s(seed, lattice):
    """Random segments, and segments on a half-cell lattice with a radius of whole cells (many centres then
    lie exactly at the radius: the ties go the same way)."""
    rng = np.random.default_rng(seed)
    cell = float(rng.choice([0.005, 0.01, 0.02]))
    radius = float(rng.integers(1, 5)) * cell if lattice else float(rng.uniform(0.004, 0.06))
    grid_c = rng.random((ROWS, COLS)) < 0.1  # some cells swept already
    grid_n = grid_c.copy()
    counts_c = rng.integers(0, 3, size=(ROWS, COLS)).astype(np.uint16)
    counts_n = counts_c.copy()
    for _ in range(5):
        seg = _segments(rng, int(rng.integers(1, 40)))
        if lattice:
            seg = np.round((seg - np.tile(ORIGIN, 2)) / (cell / 2)) * (cell / 2) + np.tile(ORIGIN, 2)
        with_counts = bool(rng.integers(0, 2))
        new_c = mark_segments(grid_c, ORIGIN, cell, seg, radius, counts_c if with_counts else None)
        new_n = mark_segments_numpy(grid_n, ORIGIN, cell, seg, radius, counts_n if with_counts else None)
        assert new_c == new_n
        assert np.array_equal(grid_c, grid_n)
        assert np.array_equal(counts_c, counts_n)


def test_the_compiled_segments_are_used_and_refuse_what_they_cannot_read():
    grid = np.zeros((ROWS, COLS), dtype=bool)
    seg = np.array([[0.0, 0.5, 0.3, 0.5]])
    assert _cells.mark_segments(grid, None, *ORIGIN, 0.01, seg, 0.025) == int(grid.sum()) > 0
    with pytest.raises(ValueError, match="segments"):
        _cells.mark_segments(grid, None, *ORIGIN, 0.01, np.zeros(3), 0.025)
    with pytest.raises(ValueError, match="a cell > 0"):
        _cells.mark_segments(grid, None, *ORIGIN, 0.0, seg, 0.025)
    with pytest.raises(ValueError, match="counts"):
        _cells.mark_segments(grid, np.zeros((ROWS, COLS), dtype=np.int32), *ORIGIN, 0.01, seg, 0.025)
    # a grid the kernel cannot write (a view with strides) goes to the numpy code, with the same answer
    big = np.zeros((ROWS, 2 * COLS), dtype=bool)
    view = big[:, ::2]
    ref = np.zeros((ROWS, COLS), dtype=bool)
    assert mark_segments(view, ORIGIN, 0.01, seg, 0.025) == mark_segments_numpy(ref, ORIGIN, 0.01, seg, 0.025)
    assert np.array_equal(view, ref)


def test_miss_passes_are_the_numpy_code_s():
    """The map's miss passes, compiled, and its numpy code (which a grid the kernel cannot take gets: one not
    C-contiguous here), on a random walk whose every other step lands on the half-cell lattice (centres
    exactly at the radius)."""
    rng = np.random.default_rng(7)
    det = DetectorModel.from_profile(RobotProfile())
    bounds = (0.0, 0.0, 1.2, 0.9)
    a, b = MineMap(bounds, 0.01, det), MineMap(bounds, 0.01, det)
    b.logodds = np.asfortranarray(b.logodds)
    x, y = 0.6, 0.45
    for i in range(6000):
        x0, y0 = x, y
        x, y = (float(v) for v in np.clip(np.array([x, y]) + rng.normal(0.0, 0.01, 2), -0.05, 1.25))
        if i % 2:
            x, y = round(x / 0.005) * 0.005, round(y / 0.005) * 0.005
        assert a.add_miss_pass(x0, y0, x, y) == b.add_miss_pass(x0, y0, x, y)
    assert a.logodds.flags.c_contiguous and not b.logodds.flags.c_contiguous
    assert np.array_equal(a.logodds, b.logodds)  # the same bits


def test_swept_credit_is_the_numpy_code_s():
    rng = np.random.default_rng(3)
    rows, cols, cell, k = 60, 80, 0.01, 4
    span = np.arange(-k, k + 1) * cell
    sx, sy = np.broadcast_to(span[None, :], (len(span),) * 2), np.broadcast_to(span[:, None], (len(span),) * 2)
    c_credit = np.full((rows, cols), -np.inf)
    n_credit = c_credit.copy()
    for _ in range(2000):
        hx, hy = rng.uniform(-0.05, 0.85), rng.uniform(-0.05, 0.65)
        r0, c0 = int(math.floor(hy / cell)), int(math.floor(hx / cell))
        ra, rb, ca, cb = max(r0 - k, 0), min(r0 + k + 1, rows), max(c0 - k, 0), min(c0 + k + 1, cols)
        if not (ra < rb and ca < cb):
            continue
        allow = float(rng.uniform(0.0, 0.01))
        bx, by = (c0 + 0.5) * cell - hx, (r0 + 0.5) * cell - hy
        _cells.credit_disc(c_credit, ra, rb, ca, cb, r0, c0, cell, bx, by, 0.025, allow)
        dx = sx[ra - r0 + k: rb - r0 + k, ca - c0 + k: cb - c0 + k] + bx
        dy = sy[ra - r0 + k: rb - r0 + k, ca - c0 + k: cb - c0 + k] + by
        depth = 0.025 - np.sqrt(dx * dx + dy * dy)
        sub = n_credit[ra:rb, ca:cb]
        np.maximum(sub, np.where(depth >= 0.0, depth + allow, -np.inf), out=sub)
    assert np.array_equal(c_credit, n_credit)
