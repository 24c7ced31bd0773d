"""Bump and slip handling: the accelerometer tells the filter when the wheels lie."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robotd.config import load_config
from robotd.const import STANDARD_GRAVITY_M_S2
from robotd.fusion import PoseEkf
from robotd.fusion.slip import RESUME, SKIP, UPDATE, SlipMonitor, SlipParams
from robotd.sensors.imu.accel import PlanarAccel, chip_specific_force, planar_accel

T0 = 1_000_000_000
GYRO_NS = 5_000_000


@pytest.fixture(scope="module")
def cfg():
    return load_config(env={})


def _drive(ekf: PoseEkf, k0: int, n: int, v_wheels: float, accel: PlanarAccel) -> int:
    """n gyro samples (200 Hz) with ``accel``; odometry at 100 Hz saying forward v_wheels."""
    for k in range(k0, k0 + n):
        t = T0 + k * GYRO_NS
        ekf.update_gyro(t, 0.0, None, accel=accel)
        if k % 2 == 0:
            w = ekf.drive.wheel_speeds(0.0, v_wheels, 0.0, math.pi / 2)
            ekf.update_wheels(t, w)
    return k0 + n


def test_a_collision_spike_widens_the_velocity_and_stops_trusting_the_wheels(cfg) -> None:
    ekf = PoseEkf.from_config(cfg)
    ekf.set_pose(T0, 3.0, 4.0, math.pi / 2)
    quiet = PlanarAccel(0.0, 0.0)
    k = _drive(ekf, 1, 400, 1.0, quiet)  # 2 s at 1 m/s forward (θ = π/2: +y_f)
    p_before = ekf.covariance[4, 4]
    assert ekf.state[4] == pytest.approx(1.0, abs=0.05)
    # Hit head-on: the accelerometer saturates backwards (±16 g), the robot stands, wheels
    # spin on. The rail's 0.78 m/s over the sample is less than the 1 m/s lost.
    k = _drive(ekf, k, 1, 1.0, PlanarAccel(0.0, -157.0, saturated=True))
    assert ekf.stats.bumps == 1 and ekf.stats.slip_events == 1
    assert ekf.covariance[4, 4] > p_before + 0.5 * cfg.fusion.bump_dv_m_s**2
    y_hit = ekf.state[1]
    k = _drive(ekf, k, 100, 1.0, quiet)  # 0.5 s of wheels saying 1 m/s
    assert ekf.stats.odo_skipped >= 45  # the wheels were not believed
    # A head-on hit beyond the sensor's range stops the motion into the obstacle; the
    # spinning wheels do not start it again: the position stays, it does not run 0.5 m.
    assert ekf.state[4] == pytest.approx(0.0, abs=0.05)
    assert ekf.state[1] - y_hit < 0.05


def _shoved_from_rest(cfg, accel: PlanarAccel) -> PoseEkf:
    ekf = PoseEkf.from_config(cfg)
    ekf.set_pose(T0, 3.0, 4.0, math.pi / 2)
    k = _drive(ekf, 1, 200, 0.0, PlanarAccel(0.0, 0.0))  # 1 s standing
    _drive(ekf, k, 1, 0.0, accel)
    return ekf


def test_a_push_at_the_rail_adds_the_measured_lower_bound_only(cfg) -> None:
    """Shoved forward from rest, the forward axis clipped: the filter adds what the sample
    measured (the rail's value over the sample), nothing for the part beyond the rail, and
    widens the velocity by bump_dv_m_s on both axes."""
    ekf = _shoved_from_rest(cfg, PlanarAccel(20.0, 157.0, saturated=True, rail_y=True))
    span = GYRO_NS / 1e9
    assert ekf.state[4] == pytest.approx(157.0 * span, abs=1e-6)
    assert ekf.state[3] == pytest.approx(20.0 * span, abs=1e-6)
    assert ekf.covariance[3, 3] >= cfg.fusion.bump_dv_m_s**2
    assert ekf.covariance[4, 4] == pytest.approx(ekf.covariance[3, 3], rel=0.05)


def test_driving_into_something_adds_no_unmeasured_part() -> None:
    """Driving forward into a standing robot, the backward reading clipped: the robot stops
    (the inelastic rule), it does not bounce back: at 0.9 m/s the rail's 0.785 m/s leaves
    it moving forward, and the rule takes away what remains against the hit."""
    ekf = PoseEkf.from_config(load_config(env={}, overrides=[]))
    ekf.set_pose(T0, 3.0, 4.0, math.pi / 2)
    k = _drive(ekf, 1, 400, 0.9, PlanarAccel(0.0, 0.0))
    _drive(ekf, k, 1, 0.9, PlanarAccel(0.0, -157.0, saturated=True, rail_y=True))
    assert ekf.state[4] == pytest.approx(0.0, abs=1e-6)


def test_planar_accel_names_the_clipped_axes() -> None:
    g16 = 16 * STANDARD_GRAVITY_M_S2
    for z in (-1, 1):
        hit = planar_accel((g16, 3.0, 9.8), z, range_g=16.0)
        assert (hit.saturated, hit.rail_x, hit.rail_y) == (True, True, False)
        hit = planar_accel((1.0, -g16, 9.8), z, range_g=16.0)
        assert (hit.saturated, hit.rail_x, hit.rail_y) == (True, False, True)
    calm = planar_accel((1.0, 2.0, 9.8), -1, range_g=16.0)
    assert not (calm.saturated or calm.rail_x or calm.rail_y)


def test_slip_ends_when_the_wheels_agree_again(cfg) -> None:
    ekf = PoseEkf.from_config(cfg)
    ekf.set_pose(T0, 3.0, 4.0, math.pi / 2)
    quiet = PlanarAccel(0.0, 0.0)
    k = _drive(ekf, 1, 200, 0.0, quiet)
    k = _drive(ekf, k, 1, 0.0, PlanarAccel(39.0, 0.0, saturated=True))  # shoved sideways
    assert ekf._slip.active
    skipped = ekf.stats.odo_skipped
    k = _drive(ekf, k, 2 * (cfg.fusion.slip_end_samples + 2), 0.0, quiet)  # wheels stand
    assert not ekf._slip.active
    assert ekf.stats.odo_skipped - skipped < cfg.fusion.slip_end_samples + 2


def test_without_an_accelerometer_nothing_changes(cfg) -> None:
    a, b = PoseEkf.from_config(cfg), PoseEkf.from_config(cfg)
    for e in (a, b):
        e.set_pose(T0, 3.0, 4.0, math.pi / 2)
    for k in range(1, 200):
        t = T0 + k * GYRO_NS
        a.update_gyro(t, 0.01)
        b.update_gyro(t, 0.01, accel=PlanarAccel(0.3, -0.2))  # not slipping: not used
        if k % 2 == 0:
            w = a.drive.wheel_speeds(0.2, 0.5, 0.01, a.state[2])
            a.update_wheels(t, w)
            b.update_wheels(t, w)
    np.testing.assert_allclose(a.state, b.state, atol=1e-12)
    assert b.stats.bumps == b.stats.slip_events == 0


def test_slip_monitor_needs_a_streak_and_times_out() -> None:
    p = SlipParams(chi2=10.0, start_samples=3, agree_m_s=0.1, end_samples=2, max_s=1.0,
                   bump_dv_m_s=1.0)  # fmt: skip
    s = SlipMonitor(p)
    assert s.odometry(0, 50.0, 1.0, 0.02) == SKIP  # one outlier: skipped, no episode
    assert s.odometry(1, 1.0, 0.0, 0.02) == UPDATE and not s.active
    for i in range(3):
        s.odometry(10 + i, 50.0, 1.0, 0.02)
    assert s.active
    assert s.odometry(20, 0.0, 0.5, 0.02) == SKIP
    assert s.odometry(int(2e9), 0.0, 0.5, 0.02) == RESUME and s.timed_out
    state = s.state()
    s.bump(5)
    s.restore(state)
    assert not s.active


def test_planar_accel_mounting_and_saturation() -> None:
    up = planar_accel(chip_specific_force(1.0, -2.0, -1), -1)
    assert (up.ax, up.ay, up.saturated) == pytest.approx((1.0, -2.0, False))
    down = planar_accel(chip_specific_force(1.0, -2.0, 1), 1)
    assert (down.ax, down.ay) == pytest.approx((1.0, -2.0))
    hit = planar_accel((0.0, 4.0 * STANDARD_GRAVITY_M_S2, 9.8), -1)
    assert hit.saturated
    with pytest.raises(ValueError, match="z_sign"):
        planar_accel((0, 0, 9.8), 0)


def test_imu_source_delivers_the_planar_accel_and_flags_a_hit() -> None:
    from robotd.sensors.imu import McuImuSource

    src = McuImuSource(bias_calibration_s=0.0, accel_range_g=4, z_sign=-1)
    src.start()
    try:
        # ±4 g: 8192 counts per g. 0.5 g to the right, then a hit at the rail.
        src.feed(0, (0, 0, 0), (4096, 0, 8192), 0, rx_t_ns=1)
        src.feed(5000, (0, 0, 0), (0, -32768, 8192), 0, rx_t_ns=2)
        a, b = src.drain()
    finally:
        src.close()
    assert a.accel is not None and b.accel is not None
    assert (
        a.accel.ax == pytest.approx(0.5 * STANDARD_GRAVITY_M_S2, rel=1e-3) and not a.accel.saturated
    )
    assert b.accel.saturated and b.accel.ay < -30.0


def test_a_one_cell_offset_streak_is_no_push_and_outliers_are_none() -> None:
    from robotd.fusion.kidnap import KidnapDetector

    ms = 1_000_000

    def det() -> KidnapDetector:
        return KidnapDetector(
            window_s=2.0, min_rejects=6, reject_frac=0.75, spread_m=0.4, min_offset_m=0.45,
            shift_m=1.0,
        )  # fmt: skip

    # 0.6 m off from fixes of one cell: a possible wrong-cell streak, not a push (a push
    # must span cells: KidnapDetector.min_span_m).
    quiet = det()
    fix, off = np.array([1.125, 2.0]), np.array([0.6, 0.05])
    assert all(quiet.observe(k * 80 * ms, off, True, fix) is None for k in range(20))
    # Scattered wrong cells stay outliers.
    scattered, rng = det(), np.random.default_rng(3)
    for k in range(100):
        r = rng.uniform(-3, 3, 2) if k % 3 == 0 else rng.normal(0, 0.1, 2)
        ok = k % 3 != 0
        assert scattered.observe(k * 80 * ms, r, ok, rng.uniform(0, 6, 2)) is None


def test_a_single_wrong_cell_is_refused_even_while_slipping(cfg) -> None:
    ekf = PoseEkf.from_config(cfg)
    ekf.set_pose(T0, 3.0, 4.0, math.pi / 2)
    k = _drive(ekf, 1, 200, 0.0, PlanarAccel(0.0, 0.0))
    k = _drive(ekf, k, 1, 0.0, PlanarAccel(39.0, 0.0, saturated=True))
    assert ekf._slip.active
    t = T0 + k * GYRO_NS
    far = ekf.update_position(t, (5.2, 6.3), np.eye(2) * 0.05)  # a cell 3 m away
    assert not far
    assert math.hypot(ekf.state[0] - 3.0, ekf.state[1] - 4.0) < 0.1


def test_a_shove_from_rest_moves_off_at_least_as_fast_as_the_rail_says(cfg) -> None:
    ekf = PoseEkf.from_config(cfg)
    ekf.set_pose(T0, 3.0, 4.0, math.pi / 2)
    k = _drive(ekf, 1, 200, 0.0, PlanarAccel(0.0, 0.0))
    _drive(ekf, k, 1, 0.0, PlanarAccel(157.0, 0.0, saturated=True))  # from the left, at the rail
    assert ekf.state[3] == pytest.approx(157.0 * GYRO_NS / 1e9, rel=0.05)  # >= 0.78 m/s right
    assert ekf.state[4] == pytest.approx(0.0, abs=1e-6)


def test_a_side_hit_stops_only_the_motion_into_it(cfg) -> None:
    ekf = PoseEkf.from_config(cfg)
    ekf.set_pose(T0, 3.0, 4.0, math.pi / 2)
    k = _drive(ekf, 1, 400, 1.0, PlanarAccel(0.0, 0.0))
    ekf._kalman.x[3] = -0.5  # also drifting left (x_r < 0) into something on the left
    _drive(ekf, k, 1, 1.0, PlanarAccel(39.0, 0.0, saturated=True))  # hit from the left
    u, v = ekf.state[3], ekf.state[4]
    assert u == pytest.approx(0.0, abs=0.02) and v == pytest.approx(1.0, abs=0.05)


def test_a_kidnap_verdict_while_slipping_keeps_the_velocity_and_the_episode(cfg) -> None:
    # While slipping the fixes do not reach the velocity (the accelerometer carries it),
    # so a re-initialisation leaves it; the wheels of a robot just put down (and stopped
    # by the safety gate for its lost pose) may be skidding, so the episode goes on.
    ekf = PoseEkf.from_config(cfg)
    ekf.set_pose(T0, 3.0, 4.0, math.pi / 2)
    k = _drive(ekf, 1, 200, 0.0, PlanarAccel(0.0, 0.0))
    _drive(ekf, k, 1, 0.0, PlanarAccel(39.0, 0.0, saturated=True))
    ekf._kalman.P[0, 3] = ekf._kalman.P[3, 0] = 0.3
    velocity, p_vel = ekf.state[3:5].copy(), ekf.covariance[3:5, 3:5].copy()
    ekf._resets.shift((2.0, 1.5))  # picked up and put down 2.5 m away
    p = ekf.covariance
    assert ekf._slip.active
    assert ekf.state[0] == pytest.approx(5.0, abs=0.05) and ekf.state[1] == pytest.approx(
        5.5, abs=0.05
    )
    np.testing.assert_array_equal(ekf.state[3:5], velocity)
    np.testing.assert_array_equal(p[3:5, 3:5], p_vel)
    assert p[0, 3] == 0.0 and p[0, 0] == pytest.approx(cfg.fusion.kidnap_sigma_m**2)


def test_a_hit_within_range_starts_slip_and_its_impulse_moves_the_velocity(cfg) -> None:
    ekf = PoseEkf.from_config(cfg)
    ekf.set_pose(T0, 3.0, 4.0, math.pi / 2)
    k = _drive(ekf, 1, 200, 0.0, PlanarAccel(0.0, 0.0))
    # Shoved to the right (+x_r): 60 m/s² for one 5 ms sample = 0.3 m/s, within ±16 g.
    hard = cfg.fusion.bump_accel_m_s2 * 1.5
    k = _drive(ekf, k, 1, 0.0, PlanarAccel(hard, 0.0))
    assert ekf._slip.active and ekf.stats.hits == 1 and ekf.stats.bumps == 0
    k = _drive(ekf, k, 1, 0.0, PlanarAccel(0.0, 0.0))  # the hit's sample is integrated
    assert ekf.state[3] == pytest.approx(hard * GYRO_NS / 1e9, rel=0.2)
    # The wheels that stood still through it were not believed.
    assert ekf.stats.odo_skipped >= 1


def test_an_acceleration_the_drive_can_make_is_no_hit(cfg) -> None:
    ekf = PoseEkf.from_config(cfg)
    ekf.set_pose(T0, 3.0, 4.0, math.pi / 2)
    k = _drive(ekf, 1, 200, 0.0, PlanarAccel(0.0, 0.0))
    _drive(ekf, k, 4, 0.0, PlanarAccel(0.0, 0.9 * cfg.fusion.bump_accel_m_s2))
    assert ekf.stats.hits == 0 and not ekf._slip.active


def _slipping(cfg) -> tuple[PoseEkf, int]:
    ekf = PoseEkf.from_config(cfg)
    ekf.set_pose(T0, 3.0, 4.0, math.pi / 2)
    k = _drive(ekf, 1, 200, 0.0, PlanarAccel(0.0, 0.0))
    k = _drive(ekf, k, 1, 0.0, PlanarAccel(39.0, 0.0, saturated=True))
    k = _drive(ekf, k, 100, 1.0, PlanarAccel(0.0, 0.0))  # 0.5 s, wheels spinning: P grows
    assert ekf._slip.active
    return ekf, k


def test_while_slipping_a_fix_beyond_the_residual_cap_is_refused(cfg) -> None:
    ekf, k = _slipping(cfg)
    cap = cfg.fusion.slip_max_residual_m
    t = T0 + k * GYRO_NS
    ekf.predict_to(t)
    before = ekf.state.copy()
    # Wide enough for the gate (P and R large), but further off than the cap allows.
    assert not ekf.update_position(t, (before[0] + 1.2 * cap, before[1]), np.eye(2) * 1.0)
    np.testing.assert_allclose(ekf.state[:2], before[:2], atol=1e-9)
    assert ekf.update_position(t + GYRO_NS, (before[0] + 0.3, before[1]), np.eye(2) * 0.04)


def test_while_slipping_vision_moves_the_position_but_not_the_velocity(cfg) -> None:
    ekf, k = _slipping(cfg)
    t = T0 + k * GYRO_NS
    u, v = ekf.state[3], ekf.state[4]
    x = ekf.state[0]
    assert ekf.update_position(t, (ekf.state[0] + 0.4, ekf.state[1]), np.eye(2) * 0.02)
    assert ekf.state[0] > x + 0.1  # pulled over
    assert (ekf.state[3], ekf.state[4]) == pytest.approx((u, v), abs=1e-9)


def test_the_real_time_simulators_accelerometer_keeps_each_impulse() -> None:
    from robotd.sim.body_accel import AccelSampler

    s = AccelSampler()
    assert s(0, 0.0, 0.0, math.pi / 2) == (0.0, 0.0)
    # Facing +y_f: a shove along +x_f is to the robot's right (+x_r). The physics moved the
    # body 0.5 m/s faster between two samples 5 ms apart: 100 m/s² over that sample.
    assert s(5_000_000, 0.5, 0.0, math.pi / 2) == pytest.approx((100.0, 0.0))
    assert s(5_000_000, 0.9, 0.0, math.pi / 2) == pytest.approx((100.0, 0.0))  # same time
    # Uneven sample spacing: the readings still integrate to the velocity change.
    times, v = [5, 12, 15, 25], [0.5, 0.2, 0.2, 1.0]
    total = 0.0
    for i in range(1, len(times)):
        ax, _ = s(times[i] * 1_000_000, v[i], 0.0, math.pi / 2)
        total += ax * (times[i] - times[i - 1]) / 1000
    assert total == pytest.approx(v[-1] - v[0])


def test_in_contact_a_re_initialisation_needs_twice_the_evidence() -> None:
    from robotd.fusion.kidnap import KidnapDetector

    ms = 1_000_000
    det = KidnapDetector(
        window_s=2.0, min_rejects=6, reject_frac=0.75, spread_m=0.4, shift_m=1.0, slip_factor=2
    )
    off, fix = np.array([3.6, 0.05]), np.array([5.9, 4.9])  # the same far cell, again and again
    out = [det.observe(k * 80 * ms, off, False, fix, slipping=True) for k in range(12)]
    assert out[:11] == [None] * 11 and out[11] is not None  # 12 fixes, not 6
    det.reset()
    out = [det.observe(k * 80 * ms, off, False, fix) for k in range(6)]
    assert out[5] is not None  # out of contact: the usual 6
