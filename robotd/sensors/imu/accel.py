"""The accelerometer's planar reading in the robot frame, for bump and slip detection.

Mounting convention (the one ``imu.z_sign`` already fixes for the gyro): with the chip
z-up (``z_sign`` = −1) its x axis points along the robot's x_r (right) and y along y_r
(forward); a chip mounted upside down (``z_sign`` = +1) is flipped about the forward
axis, so its x points left. The start-up calibration's mean reading at rest holds the
accelerometer's offsets (and a tilt's share of gravity); its planar part is subtracted.

A reading at the rail of the full-scale range (a collision: a few milliseconds of tens of
g) is flagged ``saturated``: it no longer says how hard the robot was hit. ``rail_x`` and
``rail_y`` say which robot-frame axes were clipped (each chip axis is a robot axis, up to
its sign): along those the reading is only a lower bound of the acceleration, while an
axis within range is still measured.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from robotd.const import STANDARD_GRAVITY_M_S2

SATURATION = 0.98  # this close to the full scale a reading is clipped, not measured


@dataclass(frozen=True)
class PlanarAccel:
    """Robot-frame planar specific force (m/s²): ``ax`` along x_r, ``ay`` along y_r."""

    ax: float
    ay: float
    saturated: bool = False
    rail_x: bool = False  # ax is clipped at the rail: the true value is at least as large
    rail_y: bool = False


def planar_accel(
    accel_chip_m_s2: Sequence[float],
    z_sign: int,
    *,
    rest_mean_m_s2: Sequence[float] = (0.0, 0.0, STANDARD_GRAVITY_M_S2),
    range_g: float = 4.0,
) -> PlanarAccel:
    """One chip-axes accelerometer reading (m/s²) as the robot-frame planar acceleration.

    ``rest_mean_m_s2``: the mean reading at rest (calibration); ``range_g``: the full-scale
    range configured on the chip (±g). Raises ValueError for a ``z_sign`` other than ±1.
    """
    if z_sign not in (-1, 1):
        raise ValueError(f"z_sign must be +1 or -1, got {z_sign!r}")
    cx, cy = float(accel_chip_m_s2[0]), float(accel_chip_m_s2[1])
    rail = SATURATION * range_g * STANDARD_GRAVITY_M_S2
    rail_x, rail_y = abs(cx) >= rail, abs(cy) >= rail
    ax = -z_sign * (cx - float(rest_mean_m_s2[0]))
    ay = cy - float(rest_mean_m_s2[1])
    return PlanarAccel(ax, ay, rail_x or rail_y, rail_x, rail_y)


def chip_specific_force(ax_r: float, ay_r: float, z_sign: int) -> tuple[float, float, float]:
    """The inverse, for simulators: robot-frame planar acceleration (m/s²) at rest on level
    ground -> what the chip's three axes sense (gravity included)."""
    return (-z_sign * ax_r, ay_r, -z_sign * STANDARD_GRAVITY_M_S2)
