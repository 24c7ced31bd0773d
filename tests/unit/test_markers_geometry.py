"""Frames and projections of the 360-degree camera (robotd.markers.geometry)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from robotd.angles import wrap_angle
from robotd.markers.geometry import (
    angle_between,
    bearing_to_equirect,
    bearing_to_vector,
    equirect_to_bearing,
    look_at_rotation,
    matrix_to_rpy,
    pinhole_pixel_to_ray,
    pinhole_rays,
    rpy_to_matrix,
    tangent_basis,
    vector_to_bearing,
    world_to_camera_dirs,
)

W, H = 2048, 1024


def test_equirect_landmarks() -> None:
    # forward is the image centre (between the two middle pixels), the seam is behind
    az, el = equirect_to_bearing(W / 2 - 0.5, H / 2 - 0.5, W, H)
    assert az == pytest.approx(0.0, abs=1e-12) and el == pytest.approx(0.0, abs=1e-12)
    az, _ = equirect_to_bearing(W / 4 - 0.5, H / 2 - 0.5, W, H)
    assert az == pytest.approx(math.pi / 2)  # left of forward is left in the image
    az, _ = equirect_to_bearing(-0.5, H / 2 - 0.5, W, H)
    assert az == pytest.approx(math.pi)  # the left edge of pixel 0 is the seam
    _, el = equirect_to_bearing(W / 2, -0.5, W, H)
    assert el == pytest.approx(math.pi / 2)  # top edge: zenith


@given(st.floats(-math.pi + 1e-9, math.pi), st.floats(-1.5, 1.5))
def test_equirect_round_trip(az: float, el: float) -> None:
    u, v = bearing_to_equirect(az, el, W, H)
    assert -0.5 <= u < W - 0.5
    az2, el2 = equirect_to_bearing(u, v, W, H)
    assert wrap_angle(az2 - az) == pytest.approx(0.0, abs=1e-9)
    assert el2 == pytest.approx(el, abs=1e-9)


def test_seam_wraps_to_the_other_edge() -> None:
    u_left, _ = bearing_to_equirect(math.pi - 1e-4, 0.0, W, H)
    u_right, _ = bearing_to_equirect(-math.pi + 1e-4, 0.0, W, H)
    assert u_left < 1.0 and u_right > W - 2.0


@given(st.floats(-3.1, 3.1), st.floats(-1.4, 1.4), st.floats(-3.1, 3.1))
def test_rpy_round_trip(roll: float, pitch: float, yaw: float) -> None:
    r = rpy_to_matrix(roll, pitch, yaw)
    assert np.allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.allclose(rpy_to_matrix(*matrix_to_rpy(r)), r, atol=1e-9)


def test_bearings_of_known_points() -> None:
    # camera at (5, 5, 4) heading +y (yaw 90 deg): a point 3 m north is straight ahead,
    # one 3 m west is 90 deg to the left, one north and 3 m up is at 45 deg elevation.
    pos = np.array([5.0, 5.0, 4.0])
    r_wc = rpy_to_matrix(0.0, 0.0, math.pi / 2)
    pts = np.array([[5.0, 8.0, 4.0], [2.0, 5.0, 4.0], [5.0, 8.0, 7.0], [5.0, 2.0, 4.0]])
    az, el = vector_to_bearing(world_to_camera_dirs(pts, pos, r_wc))
    assert np.allclose(az[:3], [0.0, math.pi / 2, 0.0], atol=1e-12)
    assert abs(az[3]) == pytest.approx(math.pi)  # behind: on the seam
    assert np.allclose(el, [0.0, 0.0, math.pi / 4, 0.0], atol=1e-12)


def test_pitch_and_roll_signs() -> None:
    # positive pitch tips the forward axis down; positive roll lifts the left side
    fwd_w = rpy_to_matrix(0.0, 0.1, 0.0) @ [1.0, 0.0, 0.0]
    assert fwd_w[2] == pytest.approx(-math.sin(0.1))
    left_w = rpy_to_matrix(0.1, 0.0, 0.0) @ [0.0, 1.0, 0.0]
    assert left_w[2] == pytest.approx(math.sin(0.1))


def test_pinhole_pixel_rays_match_the_ray_grid() -> None:
    r_cv = look_at_rotation(2.5, 0.3)
    grid = pinhole_rays(64, 48, 50.0, r_cv)
    uv = np.array([[0.0, 0.0], [63.0, 47.0], [31.5, 23.5], [10.0, 40.0]])
    rays = pinhole_pixel_to_ray(uv, 64, 48, 50.0, r_cv)
    assert np.allclose(rays[0], grid[0, 0]) and np.allclose(rays[1], grid[47, 63])
    assert np.allclose(rays[3], grid[40, 10])
    # the principal point looks where the view was pointed
    az, el = vector_to_bearing(rays[2])
    assert az == pytest.approx(2.5) and el == pytest.approx(0.3)


def test_tangent_basis_is_orthonormal_including_the_poles() -> None:
    b = bearing_to_vector(np.array([0.0, 1.0, -2.0, 0.0]), np.array([0.0, 0.5, -1.2, math.pi / 2]))
    e1, e2 = tangent_basis(b)
    for v in (e1, e2):
        assert np.allclose(np.linalg.norm(v, axis=1), 1.0)
        assert np.allclose(np.sum(v * b, axis=1), 0.0, atol=1e-12)
    assert np.allclose(np.sum(e1 * e2, axis=1), 0.0, atol=1e-12)


def test_angle_between_small_and_large() -> None:
    a = bearing_to_vector(0.0, 0.0)
    assert float(angle_between(a, bearing_to_vector(1e-7, 0.0))) == pytest.approx(1e-7, rel=1e-6)
    assert float(angle_between(a, bearing_to_vector(math.pi, 0.0))) == pytest.approx(math.pi)
