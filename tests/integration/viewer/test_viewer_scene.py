"""The viewer's pure helpers: modes, rotations, grids and colour maps (property tests, independent oracles)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from services.viewer import scene
from services.viewer.service import parse_mode, resolve_mode


def test_parse_mode_accepts_the_documented_forms_and_refuses_others():
    assert parse_mode("spawn").kind == "spawn"
    assert parse_mode("none").kind == "none"
    assert parse_mode("web").web_port == 9090
    assert parse_mode("web:8123").web_port == 8123
    assert parse_mode("save:out/a.rrd").path == "out/a.rrd"
    for bad in ("save:", "web:x", "web:0", "spawned", "", "none:1"):
        with pytest.raises(ValueError):
            parse_mode(bad)


def test_spawn_without_display_falls_back_to_saving():
    mode, note = resolve_mode(parse_mode("spawn"), env={})
    assert mode.kind == "save" and mode.path and note and "rerun " in note
    mode, note = resolve_mode(parse_mode("spawn"), env={"DISPLAY": ":0"})
    assert mode.kind == "spawn" and note is None


@given(st.floats(-20.0, 20.0, allow_nan=False))
def test_quaternion_rotates_x_onto_the_heading(phi):
    x, y, z, w = scene.quaternion_z(phi)
    # rotate (1, 0, 0) by the quaternion: first column of its rotation matrix
    vx = 1 - 2 * (y * y + z * z)
    vy = 2 * (x * y + z * w)
    assert math.isclose(vx, math.cos(phi), abs_tol=1e-9) and math.isclose(vy, math.sin(phi), abs_tol=1e-9)


@given(st.integers(1, 30), st.integers(1, 30), st.data())
def test_probability_image_alpha_grows_with_probability(rows, cols, data):
    p = np.array(
        data.draw(st.lists(st.integers(0, 255), min_size=rows * cols, max_size=rows * cols)), dtype=np.uint8
    )
    grid = scene.grid_bytes_to_array(p.tobytes(), rows, cols)
    img = scene.probability_rgba(grid, scene.colormap_lut())
    assert img.shape == (rows, cols, 4)
    alpha = img[..., 3].ravel().astype(int)
    assert np.all((alpha == 0) == (p == 0))
    order = np.argsort(p, kind="stable")
    assert np.all(np.diff(alpha[order]) >= 0), "alpha is monotonic in probability"


def test_grid_of_the_wrong_size_is_refused():
    with pytest.raises(ValueError):
        scene.grid_bytes_to_array(bytes(10), 3, 4)


@given(st.floats(0.001, 1.0), st.floats(0.0005, 0.01))
def test_circle_strip_contains_the_circle_within_tolerance(radius, tol):
    strip = scene.circle_strip(0.0, 0.0, radius, tol)
    d = np.hypot(strip[:, 0], strip[:, 1])
    assert np.all(d >= radius - 1e-12)
    assert np.all(d <= radius + tol + 1e-12) or len(strip) == 257
    assert np.allclose(strip[0], strip[-1])


def test_prism_wireframe_has_bottom_top_and_edges():
    outline = scene.rectangle_strip(0, 0, 1, 2)
    strips = scene.prism_strips(outline, 0.1)
    assert len(strips) == 2 + 4
    assert np.all(strips[1][:, 2] == 0.1) and np.all(strips[0][:, 2] == 0.0)
