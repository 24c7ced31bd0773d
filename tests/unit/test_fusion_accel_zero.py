"""AccelZero: the accelerometer's planar zero learned against wheel odometry."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from robotd.config.schema import Config
from robotd.fusion import PoseEkf
from robotd.fusion.accel_zero import AccelZero

MS = 1_000_000


def _drive(zero: AccelZero, seconds: float, offset: tuple[float, float], omega: float,
           rng: np.random.Generator, t0: int = 0) -> int:  # fmt: skip
    """A body driving a wavy course in the field while turning at ``omega``: accelerometer
    at 200 Hz (true inertial acceleration in the robot frame + ``offset`` + noise), wheel
    odometry at 100 Hz (true body velocity + noise)."""
    t = t0
    for k in range(round(seconds * 200)):
        t = t0 + k * 5 * MS
        s = t / 1e9
        # Field velocity and acceleration of the course; heading θ = ω·s.
        vf = np.array([1.0 + 0.5 * math.sin(1.3 * s), 0.7 * math.cos(0.9 * s)])
        af = np.array([0.65 * math.cos(1.3 * s), -0.63 * math.sin(0.9 * s)])
        th = omega * s
        rot = np.array([[math.sin(th), -math.cos(th)], [math.cos(th), math.sin(th)]])  # eq. 3
        a_body = rot @ af + np.asarray(offset) + rng.normal(0, 0.05, 2)
        zero.accel(t, float(a_body[0]), float(a_body[1]), omega)
        if k % 2 == 0:
            u, v = rot @ vf + rng.normal(0, 0.01, 2)
            zero.odometry(t, float(u), float(v))
    return t


@pytest.mark.parametrize("omega", [0.0, 1.5])
def test_offset_is_learned_while_driving_and_turning(omega: float) -> None:
    zero = AccelZero()
    _drive(zero, 40.0, (0.5, -0.8), omega, np.random.default_rng(1))
    assert zero.offset == pytest.approx((0.5, -0.8), abs=0.05)
    assert zero.windows >= 70


def test_no_offset_stays_near_zero() -> None:
    zero = AccelZero()
    _drive(zero, 30.0, (0.0, 0.0), 0.8, np.random.default_rng(2))
    assert max(abs(zero.offset[0]), abs(zero.offset[1])) < 0.03


def test_gaps_and_interruptions_drop_the_window() -> None:
    zero = AccelZero()
    zero.odometry(0, 0.0, 0.0)
    zero.accel(5 * MS, 9.0, 0.0, 0.0)
    zero.interrupt()  # e.g. a hit: what was summed says nothing about the zero
    for k in range(2, 200):
        zero.accel(k * 5 * MS, 0.0, 0.0, 0.0)
        if k % 2 == 0:
            zero.odometry(k * 5 * MS, 0.0, 0.0)
    assert zero.offset == (0.0, 0.0)
    before = zero.windows
    zero.odometry(2_000 * MS, 5.0, 0.0)  # 1 s after the last sample: a gap, not a 5 m/s step
    assert zero.windows == before and zero.offset == (0.0, 0.0)


def test_state_round_trip() -> None:
    zero = AccelZero()
    _drive(zero, 3.0, (0.3, 0.1), 0.0, np.random.default_rng(3))
    saved = zero.state()
    off = zero.offset
    _drive(zero, 3.0, (0.3, 0.1), 0.0, np.random.default_rng(4), t0=3_000 * MS)
    zero.restore(saved)
    assert zero.offset == off and zero.state() == saved


def test_filter_learns_the_zero_from_its_inputs() -> None:
    # PoseEkf end to end: a robot driving at 1 m/s and back (field-frame odometry), the
    # accelerometer 0.6 m/s² off along x_r. After 40 s the filter's zero has it.
    ekf = PoseEkf.from_config(Config())
    ekf.set_pose(0, 3.0, 4.0, math.pi / 2)
    for k in range(1, 8001):
        t = k * 5 * MS
        s = t / 1e9
        vx, ax = math.sin(0.8 * s), 0.8 * math.cos(0.8 * s)  # at θ = 90°: x_r = x_f
        acc = SimpleNamespace(ax=ax + 0.6, ay=0.0, saturated=False)
        ekf.update_gyro(t, 0.0, accel=acc)
        if k % 2 == 0:
            ekf.update_odometry(t, vx, 0.0, 0.0)
    assert ekf._accel_zero.offset[0] == pytest.approx(0.6, abs=0.06)
    assert abs(ekf._accel_zero.offset[1]) < 0.05
