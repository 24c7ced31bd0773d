"""Line mark (eq. 8-9) and de-rotation geometry: tests that catch a sign slip."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from robotd.angles import wrap_angle
from robotd.vision.linemark import (
    Encoding,
    derotate,
    draw_line_mark,
    heading_features,
    line_mark_points,
)


def red_pixels(img: np.ndarray) -> np.ndarray:
    """(u, v) of pure line-mark red pixels."""
    v, u = np.nonzero((img[..., 2] == 255) & (img[..., 1] == 0) & (img[..., 0] == 0))
    return np.stack([u, v], axis=1).astype(np.float64)


@pytest.mark.parametrize("theta_deg", [0, 30, 90, 135, 180, -90, -45])
def test_eq8_end_point(theta_deg: float) -> None:
    th = math.radians(theta_deg)
    (xc, yc), (xe, ye) = line_mark_points(th, (180.0, 180.0), 160.0)
    assert (xc, yc) == (180.0, 180.0)
    assert xe == pytest.approx(180.0 - 160.0 * math.cos(th))
    assert ye == pytest.approx(180.0 - 160.0 * math.sin(th))


def test_known_headings_land_where_eq8_says() -> None:
    blank = np.zeros((360, 360, 3), np.uint8)
    c = 179.5
    # θ = 0: the end is l to the left of the centre; θ = 90°: l above it (v down).
    for theta, expect_dir in (
        (0.0, (-1.0, 0.0)),
        (math.pi / 2, (0.0, -1.0)),
        (math.pi, (1.0, 0.0)),
    ):
        img = draw_line_mark(blank, theta, 5, 160)
        pts = red_pixels(img)
        far = pts[np.argmax(np.hypot(pts[:, 0] - c, pts[:, 1] - c))]
        d = (far - c) / np.hypot(*(far - c))
        assert d == pytest.approx(expect_dir, abs=0.03)
        # The farthest red pixel is the end point plus the round cap (w/2).
        assert np.hypot(*(far - c)) == pytest.approx(160 + 2.5, abs=1.5)
    assert not blank.any(), "draw_line_mark must not touch its input"


@pytest.mark.parametrize("theta_deg", [-170, -60, 0, 20, 90, 145])
def test_line_mark_points_along_plus_y_field(theta_deg: float) -> None:
    """With the omni convention (field φ at image angle φ - θ + 90°) the mark shows +y_f."""
    th = math.radians(theta_deg)
    img = draw_line_mark(np.zeros((361, 361, 3), np.uint8), th, 9, 150)
    pts = red_pixels(img) - 180.0
    mean = pts.mean(axis=0)
    image_angle = math.atan2(-mean[1], mean[0])  # CCW with v up
    expected = math.radians(90.0) - th + math.radians(90.0)  # φ = 90° (the +y_f direction)
    diff = wrap_angle(image_angle - expected)
    assert abs(diff) < math.radians(1.0)


def test_width_and_scaling_with_input_size() -> None:
    enc = Encoding("linemark", 20, 160, ip_px=360)
    small = enc.apply(np.zeros((96, 96, 3), np.uint8), math.pi / 2)
    pts = red_pixels(small)
    # Vertical line: width 20 * 96/360 = 5.3 -> 5 px; length 42.7 px (+ the round cap).
    widths = [np.count_nonzero(pts[:, 1] == v) for v in range(20, 40)]
    assert 5 <= np.median(widths) <= 7  # OpenCV rasterises a thick line ~1-2 px wider
    assert 47.5 - pts[:, 1].min() == pytest.approx(160 * 96 / 360 + 2.6, abs=1.5)


def test_encoding_validation_and_tags() -> None:
    assert Encoding("linemark", 5, 40).tag == "lm5x40"
    assert Encoding("derotate").tag == "derotate"
    assert Encoding("heading").takes_heading_input
    with pytest.raises(ValueError, match="unknown"):
        Encoding("sideways")
    with pytest.raises(ValueError, match="width and length"):
        Encoding("linemark", 0, 40)
    img = np.full((64, 64, 3), 7, np.uint8)
    assert Encoding("none").apply(img, 1.0) is img
    h = heading_features([0.0, math.pi / 2])
    assert h.dtype == np.float32 and h == pytest.approx(np.array([[1, 0], [0, 1]]), abs=1e-7)


def arrow_image(angle_rad: float, size: int = 201) -> np.ndarray:
    """A white dot at image angle ``angle_rad`` (CCW, v up), 80 px from the centre."""
    img = np.zeros((size, size, 3), np.uint8)
    c = (size - 1) / 2
    u, v = c + 80 * math.cos(angle_rad), c - 80 * math.sin(angle_rad)
    cv2.circle(img, (round(u), round(v)), 6, (255, 255, 255), -1)
    return img


def dot_angle(img: np.ndarray) -> float:
    v, u = np.nonzero(img[..., 0] > 128)
    c = (img.shape[0] - 1) / 2
    return math.atan2(-(v.mean() - c), u.mean() - c)


@pytest.mark.parametrize("theta_deg", [-150, -30, 0, 45, 90, 170])
def test_derotate_puts_field_directions_at_fixed_angles(theta_deg: float) -> None:
    """A field feature in direction φ sits at image angle φ - θ + 90°; de-rotated at φ."""
    th = math.radians(theta_deg)
    for phi_deg in (0.0, 70.0, 200.0):
        phi = math.radians(phi_deg)
        out = derotate(arrow_image(phi - th + math.pi / 2), th)
        diff = wrap_angle(dot_angle(out) - phi)
        assert abs(diff) < math.radians(2.0)
