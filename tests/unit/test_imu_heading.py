"""Eq. 7 (θ_f = θ_o − θ_sz), the button, the bias; and the issue's 60 s heading target."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robotd.angles import wrap_angle
from robotd.const import STANDARD_GRAVITY_M_S2
from robotd.sensors.clock import ManualClock
from robotd.sensors.imu.heading import HeadingEstimator
from robotd.sensors.imu.mpu6050 import Mpu6050
from robotd.sensors.imu.mpu6050_source import Mpu6050Source
from robotd.sim.fake_mpu6050 import FakeMPU6050


def feed_constant(h: HeadingEstimator, gz: float, seconds: float, rate_hz: float = 200.0) -> None:
    t0 = 0 if h.samples == 0 else h._last[0]  # continue the timeline
    n = round(seconds * rate_hz)
    for i in range(1, n + 1) if h.samples else range(n + 1):
        h.update(t0 + round(i * 1e9 / rate_hz), gz)


def test_eq7_signs_with_z_up_chip() -> None:
    # z_sign = -1 (chip z up): a counter-clockwise turn (g_z > 0) is clockwise-negative θ_sz.
    h = HeadingEstimator(z_sign=-1)
    feed_constant(h, 0.5, 1.0)
    assert h.theta_sz_rad == pytest.approx(-0.5)
    assert h.heading_rad == pytest.approx(math.pi / 2 + 0.5)  # θ_f = θ_o − θ_sz grows CCW
    assert h.rate_of(0.5) == pytest.approx(0.5)


def test_eq7_signs_with_z_down_chip() -> None:
    h = HeadingEstimator(z_sign=+1)
    feed_constant(h, 0.5, 1.0)
    assert h.theta_sz_rad == pytest.approx(0.5)
    assert h.heading_rad == pytest.approx(math.pi / 2 - 0.5)
    assert h.rate_of(0.5) == pytest.approx(-0.5)


def test_button_sets_theta_o_so_heading_is_pi_over_2() -> None:
    h = HeadingEstimator(z_sign=-1)
    feed_constant(h, 1.3, 2.0)
    assert h.heading_rad != pytest.approx(math.pi / 2)
    h.set_offset_for(math.pi / 2)
    assert h.heading_rad == pytest.approx(math.pi / 2)
    assert h.theta_o_rad == pytest.approx(wrap_angle(math.pi / 2 + h.theta_sz_rad))
    feed_constant(h, -0.4, 1.0)
    # the first 5 ms interval is the trapezoid of 1.3 and -0.4 rad/s: the step is inside it
    assert h.heading_rad == pytest.approx(math.pi / 2 - 0.4 + 0.5 * 1.7 * 0.005)


def test_bias_is_removed_and_changing_it_does_not_jump() -> None:
    h = HeadingEstimator(z_sign=-1, bias_z_rad_s=0.02)
    feed_constant(h, 0.02, 5.0)
    assert h.heading_rad == pytest.approx(math.pi / 2)
    before = h.heading_rad
    h.set_bias(0.0)
    assert h.heading_rad == before
    feed_constant(h, 0.02, 1.0)  # now the 0.02 rad/s is taken as a real turn
    assert h.heading_rad == pytest.approx(before + 0.02)


def test_gaps_are_counted_and_bridged() -> None:
    h = HeadingEstimator(z_sign=-1)
    h.update(0, 1.0)
    h.update(200_000_000, 1.0)  # 0.2 s without samples
    assert h.gaps == 1
    assert h.heading_rad == pytest.approx(math.pi / 2 + 0.2)
    h.update(200_000_000, 5.0)  # a repeated timestamp adds nothing
    assert h.heading_rad == pytest.approx(math.pi / 2 + 0.2)


def test_z_sign_is_checked() -> None:
    with pytest.raises(ValueError, match="z_sign"):
        HeadingEstimator(z_sign=0)


# --- the done-when target ------------------------------------------------------------------


def turning_profile(t_s: float) -> tuple[float, float]:
    """A minute of match-like turning: (ω rad/s, ∫ω dt rad) at t_s after the start.

    Spins up to ±3.2 rad/s (183 °/s, inside ±500 °/s), reversals, and still stretches.
    """
    terms = [(2.0, 0.11), (1.2, 0.37), (0.6, 0.93)]  # (amplitude rad/s, frequency Hz)
    omega = sum(a * math.sin(2 * math.pi * f * t_s) for a, f in terms)
    angle = sum(a * (1 - math.cos(2 * math.pi * f * t_s)) / (2 * math.pi * f) for a, f in terms)
    return omega, angle


def run_heading(seed: int, *, seconds: float = 60.0, calibrate: bool = True):
    """Driver + fake chip in simulated time; returns the max |θ_f − truth| in degrees."""
    clock = ManualClock()
    rng = np.random.default_rng(seed)
    fake = FakeMPU6050(seed=seed, clock=clock.now_ns)  # default noise, ±3 °/s bias, drift
    driver = Mpu6050(fake, clock=clock, rate_hz=200.0, gyro_range_dps=500, dlpf_cfg=3)
    source = Mpu6050Source(driver, z_sign=-1, bias_calibration_s=1.0 if calibrate else 0.0)
    while source.calibration is None and calibrate:  # still robot, start-up calibration
        source.step()
        clock.sleep(source.poll_interval_s)
    while not driver.stats.samples:
        source.step()
        clock.sleep(source.poll_interval_s)
    source.drain()
    t_start = clock.now_ns()
    source.heading.set_offset_for(math.pi / 2)  # the button, robot along +y_f

    def motion(t_ns: int):
        omega, _ = turning_profile(max(0.0, (t_ns - t_start) / 1e9))
        return (0.0, 0.0, omega), (0.0, 0.0, STANDARD_GRAVITY_M_S2)  # chip z up: CCW is +z

    fake.set_motion_fn(motion)
    errors = []
    while clock.now_ns() - t_start < seconds * 1e9:
        source.step()
        for s in source.drain():
            _, truth = turning_profile(max(0.0, (s.t_ns - t_start) / 1e9))
            errors.append(wrap_angle(s.heading_rad - (math.pi / 2 + truth)))
        clock.sleep(source.poll_interval_s + rng.uniform(0, 0.0015))  # a real thread's jitter
    assert len(errors) > 0.95 * 200 * seconds  # >= 200 Hz delivered
    return math.degrees(np.abs(errors).max()), source


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_heading_within_one_degree_over_60_s_of_turning(seed: int) -> None:
    worst_deg, source = run_heading(seed)
    assert worst_deg < 1.0, f"seed {seed}: heading off by {worst_deg:.3f}°"
    assert source.calibration is not None and source.calibration.still
    assert source.driver.stats.fifo_overflows == 0


def test_without_bias_calibration_the_heading_drifts() -> None:
    worst_deg, _ = run_heading(0, seconds=10.0, calibrate=False)
    assert worst_deg > 5.0  # ±3 °/s of bias: the 60 s test above is not vacuous
