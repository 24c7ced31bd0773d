"""Pipeline: the rules from input to filter to wheels, on an injected (manual) clock."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from robotd.config import Config
from robotd.daemon.pipeline import OdometryDecoder, Pipeline, sigma_xy
from robotd.sensors.clock import ManualClock
from robotd.sensors.imu.source import GyroSample

TPR = 2000  # a hundredth of a revolution is a whole number of ticks


def test_odometry_decoder_baseline_speeds_and_wraps() -> None:
    dec = OdometryDecoder(TPR)
    assert dec.feed(1_000, (0, 0, 0, 0)) is None  # the first message is a baseline
    got = dec.feed(11_000, (TPR // 100, -TPR // 100, 0, TPR // 50))
    assert got is not None and got.dt_s == pytest.approx(0.01)
    # a hundredth of a revolution in 10 ms: 2π rad/s
    np.testing.assert_allclose(got.wheel_rad_s, [2 * math.pi, -2 * math.pi, 0, 4 * math.pi])
    # the MCU clock (u32 µs) and the counters (i32) wrap
    dec = OdometryDecoder(TPR)
    dec.feed(0xFFFF_FFFF - 4_999, (0x7FFF_FFFF, 0, 0, 0))
    got = dec.feed(5_000, (-0x8000_0000 + TPR // 100 - 1, 0, 0, 0))
    assert got is not None and got.dt_s == pytest.approx(0.01)
    assert got.wheel_rad_s[0] == pytest.approx(2 * math.pi)


def test_odometry_decoder_across_the_int32_wrap_of_every_wheel() -> None:
    dec = OdometryDecoder(2048)
    assert dec.feed(1_000_000, (2**31 - 100, 0, 0, -5)) is None
    got = dec.feed(1_010_000, (-(2**31) + 100, 2048, -2048, -5))  # wrapped by +200 ticks
    assert got is not None
    k = 2 * math.pi / 2048 / 0.01
    np.testing.assert_allclose(got.wheel_rad_s, [200 * k, 2048 * k, -2048 * k, 0.0])


def test_odometry_decoder_counts_gaps_and_restarts_after_reset() -> None:
    dec = OdometryDecoder(TPR)
    dec.feed(0, (0, 0, 0, 0))
    assert dec.feed(600_000, (5, 5, 5, 5)) is None  # 0.6 s: a lost stretch, no speed
    assert dec.feed(600_000, (5, 5, 5, 5)) is None  # a repeated time is no interval
    assert dec.gaps == 2
    dec.reset()
    assert dec.feed(610_000, (900, 0, 0, 0)) is None  # a new baseline, not a speed
    assert dec.gaps == 2


def test_odometry_reaches_the_filter_at_the_interval_middle_in_time_order() -> None:
    clock = ManualClock()
    p = Pipeline(Config(), clock)
    t0 = clock.now_ns()
    p.odometry_message(0, (0, 0, 0, 0), t_end_ns=t0, received_ns=t0)
    clock.advance(0.01)
    t1 = clock.now_ns()
    # the MCU's time maps 2 ms after arrival: the arrival bounds it
    got = p.odometry_message(10_000, (20, 20, 20, 20), t_end_ns=t1 + 2_000_000, received_ns=t1)
    assert got is not None
    assert p.feed.flush_all() == 1
    assert p.ekf.t_ns == t1 - 5_000_000
    assert p.gate._sensors["odometry"] == t1  # the gate's liveness: arrival time


def test_frames_get_the_compass_and_the_fit_at_their_configured_rates() -> None:
    cfg = Config()
    p = Pipeline(cfg, ManualClock())
    fps, seconds = 30, 3.0
    plans = [p.plan_frame(round(k * 1e9 / fps)) for k in range(int(fps * seconds))]
    compass = sum(pl.compass for pl in plans)
    fit = sum(pl.fit for pl in plans)
    assert compass == pytest.approx(cfg.vision.line_compass_hz * seconds, abs=2)
    assert fit == pytest.approx(cfg.vision.line_fit_hz * seconds, abs=2)
    assert (p.counts.compass_runs, p.counts.fit_runs) == (compass, fit)


def test_frames_get_neither_look_when_the_line_tools_are_off() -> None:
    cfg = Config()
    cfg = replace(cfg, vision=replace(cfg.vision, line_fit=False, line_compass=False))
    p = Pipeline(cfg, ManualClock())
    assert p.lines is None
    assert not any(p.plan_frame(k * 33_000_000).compass for k in range(10))
    assert not any(p.plan_frame(k * 33_000_000).fit for k in range(10))


def _fresh(p: Pipeline, t_ns: int) -> None:
    p.mcu_seen(t_ns)
    p.gyro_seen(t_ns)
    p.gate.sensor_seen("odometry", t_ns)


def test_control_turns_the_wheels_only_once_started_and_everything_is_fresh() -> None:
    clock = ManualClock()
    p = Pipeline(Config(), clock)
    t = clock.now_ns()
    p.set_pose(t, 3.0, 4.0, 0.0)
    p.motion.command_velocity(t, 0.5, 0.0, 0.0, 1.0)
    _fresh(p, t)
    step, est = p.control(t)
    assert step.output.reason == "not_started" and not np.any(step.output.wheel_rad_s)
    assert (est.x, est.y) == pytest.approx((3.0, 4.0))
    p.gate.start(t)
    clock.advance(0.01)
    t = clock.now_ns()
    _fresh(p, t)
    step, _ = p.control(t)
    assert step.output.reason is None and np.any(step.output.wheel_rad_s)
    clock.advance(1.0)  # the sensors go quiet: the gate holds the wheels
    step, _ = p.control(clock.now_ns())
    assert step.output.reason is not None and not np.any(step.output.wheel_rad_s)


def test_gyro_samples_wait_in_the_feed_then_reach_the_filter() -> None:
    clock = ManualClock()
    p = Pipeline(Config(), clock)
    t = clock.now_ns()
    p.set_pose(t, 3.0, 4.0, 0.0)
    for k in range(1, 41):  # 0.2 s of a 0.2 rad/s turn at 200 Hz
        p.gyro(GyroSample(t + k * 5_000_000, 0.2, 0.2 * k * 0.005))
    assert len(p.feed) == 40 and p.ekf.t_ns == t  # they wait for the reorder delay
    clock.advance(0.3)
    est = p.estimate_now()
    assert len(p.feed) == 0 and p.ekf.stats.as_dict()["accepted"]["gyro"] == 40
    assert est.omega == pytest.approx(0.2, abs=0.02)


def test_the_heading_button_sets_the_heading_and_leaves_the_position() -> None:
    clock = ManualClock()
    p = Pipeline(Config(), clock)
    t = clock.now_ns()
    p.set_pose(t, 2.0, 5.0, 0.0)
    p.heading_button(t + 1_000_000, math.pi / 2)
    est = p.ekf.estimate(t + 1_000_000)
    assert est.theta == pytest.approx(math.pi / 2, abs=math.radians(2))
    assert (est.x, est.y) == pytest.approx((2.0, 5.0), abs=1e-3)


def test_sigma_xy_is_the_largest_position_std_and_inf_when_unknown() -> None:
    assert sigma_xy(np.diag([0.04, 0.01, 1.0])) == pytest.approx(0.2)
    assert sigma_xy(np.diag([math.inf, 0.01, 1.0])) == math.inf
