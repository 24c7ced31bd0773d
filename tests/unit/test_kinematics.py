"""OmniDrive against eq. 3-5: hand-worked cases, frame identities, and the inverse."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robotd.kinematics import OmniDrive, field_to_robot_matrix

ALPHA = [45.0, 135.0, 225.0, 315.0]
speed = st.floats(-3.0, 3.0, allow_nan=False)
angle = st.floats(-math.pi, math.pi, allow_nan=False)


def test_eq3_is_identity_at_90_degrees() -> None:
    np.testing.assert_allclose(field_to_robot_matrix(math.pi / 2), np.eye(3), atol=1e-12)


def test_eq3_at_zero_heading_forward_is_plus_x_field() -> None:
    # θ = 0: the robot faces +x_f, so field +x is robot forward (+y_r), field +y is robot left (-x_r).
    m = field_to_robot_matrix(0.0)
    np.testing.assert_allclose(m @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(m @ [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], atol=1e-12)


def test_hand_worked_pure_forward_at_90_degrees() -> None:
    # θ = 90°, ẏ_f = 1 m/s -> ẏ_r = 1; eq. 4: v_i = cos α_i; eq. 5: / r.
    drive = OmniDrive(ALPHA, l=0.2, r=0.05)
    expected = np.cos(np.deg2rad(ALPHA)) / 0.05
    np.testing.assert_allclose(drive.wheel_speeds(0.0, 1.0, 0.0, math.pi / 2), expected, atol=1e-12)


def test_hand_worked_pure_rotation_and_per_wheel_radii() -> None:
    # ω = 2 rad/s: every wheel rolls l·ω; wheel i turns at l·ω / r_i.
    radii = [0.05, 0.04, 0.05, 0.06]
    drive = OmniDrive(ALPHA, l=0.25, r=radii)
    np.testing.assert_allclose(
        drive.wheel_speeds(0.0, 0.0, 2.0, 1.234), 0.5 / np.asarray(radii), atol=1e-12
    )


def test_hand_worked_sideways_at_zero_heading() -> None:
    # θ = 0, ẏ_f = 1: eq. 3 gives ẋ_r = -1; eq. 4 gives v_i = sin α_i.
    drive = OmniDrive(ALPHA, l=0.2, r=0.1)
    expected = np.sin(np.deg2rad(ALPHA)) / 0.1
    np.testing.assert_allclose(drive.wheel_speeds(0.0, 1.0, 0.0, 0.0), expected, atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(speed, speed, speed, angle)
def test_inverse_after_forward_is_identity(vx: float, vy: float, om: float, th: float) -> None:
    drive = OmniDrive(ALPHA, l=0.2, r=0.05)
    back = drive.body_velocity(drive.wheel_speeds(vx, vy, om, th), th)
    np.testing.assert_allclose(back, (vx, vy, om), atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(speed, speed, speed)
def test_frames_coincide_at_90_degrees(vx: float, vy: float, om: float) -> None:
    drive = OmniDrive(ALPHA, l=0.2, r=0.05)
    np.testing.assert_allclose(
        drive.robot_velocity(vx, vy, om, math.pi / 2), (vx, vy, om), atol=1e-12
    )


def test_slip_shows_in_residual_and_least_squares_spreads_it() -> None:
    drive = OmniDrive(ALPHA, l=0.2, r=0.05)
    w = drive.wheel_speeds(1.0, 0.0, 0.0, 0.3)
    assert drive.residual(w) < 1e-9
    slipped = w.copy()
    slipped[0] *= 0.5
    assert drive.residual(slipped) > 0.1


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"alpha_deg": [0, 90], "l": 0.2, "r": 0.05}, "at least 3"),
        ({"alpha_deg": ALPHA, "l": 0.0, "r": 0.05}, "centre to wheel"),
        ({"alpha_deg": ALPHA, "l": 0.2, "r": [0.05, 0.05]}, "one radius or 4"),
        ({"alpha_deg": ALPHA, "l": 0.2, "r": -1}, "radii"),
        ({"alpha_deg": [0, 0, 180, 180], "l": 0.2, "r": 0.05}, "cannot drive"),
    ],
)
def test_bad_layouts_are_refused(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        OmniDrive(**kwargs)


def test_wrong_number_of_wheel_speeds() -> None:
    with pytest.raises(ValueError, match="expected 4 wheel speeds"):
        OmniDrive(ALPHA, 0.2, 0.05).body_velocity([1.0, 2.0, 3.0], 0.0)
