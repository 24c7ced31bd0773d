"""Spherical-camera geometry: rotations, bearings, the equirectangular and pinhole mappings.

Frames (robotd.field's frame F and robotd.kinematics' heading, extended to 3D for the
report's camera):

- World / room frame W: x, y on the floor (the marker map's frame; on the soccer robot the
  field frame F), z up. Metres.
- Camera frame C: x_c forward (the robot's forward axis), y_c left, z_c up.
- Orientation: ``R_wc = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` maps camera-frame vectors into the
  world. ``yaw`` is the heading θ of robotd.kinematics (CCW from +x, of the forward axis).
  ``pitch`` turns about the camera's left axis (positive tips the forward axis *down*),
  ``roll`` about the forward axis (positive lifts the left side). Radians.
- Bearing of a camera-frame direction b: azimuth ``az = atan2(b_y, b_x)`` (CCW from forward,
  positive to the left, (-π, π]) and elevation ``el = atan2(b_z, hypot(b_x, b_y))``.
- Equirectangular image W x H (2:1), pixel centres at integer coordinates (OpenCV's):
  ``az = π - 2π (u + 0.5) / W`` and ``el = π/2 - π (v + 0.5) / H``. Forward is the image
  centre, the seam (az = ±π) is straight behind, left of forward is left in the image.
- Pinhole view (a perspective re-projection): its own frame with the same axes, rotation
  ``R_cv`` into the camera frame, focal ``f`` px, principal point (cx, cy); pixel (u, v) is the
  ray ``(f, -(u - cx), -(v - cy))`` in the view frame.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from robotd.angles import wrap_angle

FloatArray = NDArray[np.float64]
TWO_PI = 2.0 * math.pi


def rot_x(a: float) -> FloatArray:
    """Rotation about +x by ``a`` rad."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> FloatArray:
    """Rotation about +y by ``a`` rad."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> FloatArray:
    """Rotation about +z by ``a`` rad."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rpy_to_matrix(roll: float, pitch: float, yaw: float) -> FloatArray:
    """``R_wc = Rz(yaw) Ry(pitch) Rx(roll)``: camera-frame vectors into the world frame."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def matrix_to_rpy(r: FloatArray) -> tuple[float, float, float]:
    """Inverse of :func:`rpy_to_matrix` (roll, pitch, yaw in rad; pitch in [-π/2, π/2])."""
    pitch = math.asin(max(-1.0, min(1.0, -float(r[2, 0]))))
    roll = math.atan2(float(r[2, 1]), float(r[2, 2]))
    yaw = math.atan2(float(r[1, 0]), float(r[0, 0]))
    return roll, pitch, yaw


def bearing_to_vector(az: float | FloatArray, el: float | FloatArray) -> FloatArray:
    """Unit direction(s) (…, 3) in the camera frame for azimuth/elevation in rad."""
    az_a, el_a = np.asarray(az, dtype=np.float64), np.asarray(el, dtype=np.float64)
    ce = np.cos(el_a)
    return np.stack([ce * np.cos(az_a), ce * np.sin(az_a), np.sin(el_a)], axis=-1)


def vector_to_bearing(v: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(azimuth, elevation) in rad of camera-frame direction(s) (…, 3); need not be unit."""
    v = np.asarray(v, dtype=np.float64)
    az = np.arctan2(v[..., 1], v[..., 0])
    el = np.arctan2(v[..., 2], np.hypot(v[..., 0], v[..., 1]))
    return az, el


def equirect_to_bearing(
    u: float | FloatArray, v: float | FloatArray, width: int, height: int
) -> tuple[FloatArray, FloatArray]:
    """Equirectangular pixel coordinates → (azimuth, elevation) rad (see module docstring)."""
    u_a, v_a = np.asarray(u, dtype=np.float64), np.asarray(v, dtype=np.float64)
    az = np.pi - TWO_PI * (u_a + 0.5) / width
    el = np.pi / 2 - np.pi * (v_a + 0.5) / height
    return az, el


def bearing_to_equirect(
    az: float | FloatArray, el: float | FloatArray, width: int, height: int
) -> tuple[FloatArray, FloatArray]:
    """(azimuth, elevation) rad → equirectangular pixel coordinates; u in [-0.5, W - 0.5)."""
    az_a = wrap_angle(np.asarray(az, dtype=np.float64))
    el_a = np.asarray(el, dtype=np.float64)
    u = np.mod((np.pi - az_a) * width / TWO_PI, width) - 0.5
    v = (np.pi / 2 - el_a) * height / np.pi - 0.5
    return u, v


def world_to_camera_dirs(
    points_w: FloatArray, position: FloatArray, r_wc: FloatArray
) -> FloatArray:
    """Unit directions in the camera frame from the camera centre to world points (N, 3)."""
    d = (np.asarray(points_w, dtype=np.float64) - position) @ r_wc  # row-vector form of R^T d
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def look_at_rotation(az: float, el: float) -> FloatArray:
    """``R_cv`` of a pinhole view whose optical axis points at (az, el) in the camera frame.

    The view's up axis stays in the plane of the camera's up axis (no roll about the axis).
    """
    return rot_z(az) @ rot_y(-el)


def pinhole_rays(width: int, height: int, focal_px: float, r_cv: FloatArray) -> FloatArray:
    """Camera-frame unit rays (height, width, 3) of every pixel of a pinhole view."""
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    uu, vv = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    rays = np.stack([np.full_like(uu, focal_px), cx - uu, cy - vv], axis=-1)
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    return rays @ r_cv.T


def pinhole_pixel_to_ray(
    uv: FloatArray, width: int, height: int, focal_px: float, r_cv: FloatArray
) -> FloatArray:
    """Camera-frame unit rays (N, 3) of pinhole-view pixel coordinates ``uv`` (N, 2)."""
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    rays = np.stack([np.full(len(uv), focal_px), cx - uv[:, 0], cy - uv[:, 1]], axis=-1)
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    return rays @ r_cv.T


def tangent_basis(b: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Two unit vectors (N, 3) spanning the plane perpendicular to unit directions ``b`` (N, 3).

    Used for angular residuals: the components of (predicted - measured) along them are the
    small-angle errors in rad, smooth everywhere (no azimuth wrap at the seam).
    """
    b = np.asarray(b, dtype=np.float64).reshape(-1, 3)
    helper = np.where(np.abs(b[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    e1 = cross3(np.broadcast_to(helper, b.shape), b)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = cross3(b, e1)
    return e1, e2


def angle_between(a: FloatArray, b: FloatArray) -> FloatArray:
    """Angle in rad between direction arrays (…, 3) (numerically safe for tiny angles)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    return np.arctan2(np.linalg.norm(cross3(a, b), axis=-1), np.sum(a * b, axis=-1))


def cross3(a: FloatArray, b: FloatArray) -> FloatArray:
    """Cross product of (…, 3) arrays (np.cross's axis handling costs more than the maths)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)
