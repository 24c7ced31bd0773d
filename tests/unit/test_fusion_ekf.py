"""PoseEkf on hand-made inputs: motion model, frames, angle wrap, gating, bias, P hygiene."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robotd.angles import wrap_angle
from robotd.config.schema import Config
from robotd.fusion import PoseEkf
from robotd.kinematics import OmniDrive

MS = 1_000_000  # ns per ms
CFG = Config()


def make(x: float = 2.0, y: float = 3.0, theta: float = 0.0, t_ns: int = 0) -> PoseEkf:
    ekf = PoseEkf.from_config(CFG)
    ekf.set_pose(t_ns, x, y, theta)
    return ekf


def drive(ekf: PoseEkf, t0_ns: int, seconds: float, vx_f: float, vy_f: float, om: float) -> int:
    """Feed perfect odometry + gyro at 100 Hz; returns the end time."""
    t = t0_ns
    for _ in range(round(seconds * 100)):
        t += 10 * MS
        ekf.update_gyro(t, om)
        ekf.update_odometry(t, vx_f, vy_f, om)
    return t


def test_dead_reckoning_straight_at_zero_heading() -> None:
    ekf = make(theta=0.0)
    t = drive(ekf, 0, 2.0, 1.0, 0.0, 0.0)
    e = ekf.estimate()
    assert e.t_ns == t
    assert e.x == pytest.approx(4.0, abs=0.03)
    assert e.y == pytest.approx(3.0, abs=0.01)
    assert e.vx == pytest.approx(1.0, abs=0.01)
    assert e.theta == pytest.approx(0.0, abs=1e-3)


def test_dead_reckoning_through_wheels_matches_eq3_to_5() -> None:
    # Wheel speeds from eq. 3-5 for a sideways field motion at θ = 90°; the EKF's
    # least-squares inverse must recover it.
    drive_ = OmniDrive(
        CFG.drive.alpha_deg, l=CFG.drive.center_to_wheel_m, r=CFG.drive.wheel_radius_m
    )
    ekf = make(theta=math.pi / 2)
    wheels = drive_.wheel_speeds(0.0, 0.5, 0.0, math.pi / 2)
    t = 0
    for _ in range(200):
        t += 10 * MS
        ekf.update_gyro(t, 0.0)
        ekf.update_wheels(t, wheels)
    e = ekf.estimate()
    assert (e.x, e.y) == pytest.approx((2.0, 4.0), abs=0.03)
    assert e.vy == pytest.approx(0.5, abs=0.01)


def test_turning_circle_closes_and_heading_wraps() -> None:
    ekf = make(x=3.0, y=3.0, theta=math.pi - 0.05)
    om, speed = 1.0, 0.5  # one lap takes 2π s; radius 0.5 m
    t = 0
    for _ in range(round(2 * math.pi * 100)):
        t += 10 * MS
        th = ekf.estimate().theta
        ekf.update_gyro(t, om)
        # Forward motion along the heading: body v = speed (u = 0).
        ekf.update_odometry(t, speed * math.cos(th), speed * math.sin(th), om)
        assert -math.pi < ekf.estimate().theta <= math.pi
    e = ekf.estimate()
    assert math.hypot(e.x - 3.0, e.y - 3.0) < 0.05
    assert abs(wrap_angle(e.theta - (math.pi - 0.05))) < 0.02


def test_pose_update_across_the_pi_seam_moves_a_little_not_a_lap() -> None:
    ekf = make(theta=math.pi - 0.01)
    before = ekf.estimate()
    cov = np.diag([0.01, 0.01, math.radians(2.0) ** 2])
    assert ekf.update_pose(10 * MS, 2.0, 3.0, -math.pi + 0.01, cov)
    after = ekf.estimate()
    # The residual is +0.02 rad through π, so the heading moves towards the seam and
    # possibly across it; a naive subtraction would pull it by ~2π.
    change = wrap_angle(after.theta - before.theta)
    assert 0.0 < change < 0.02
    assert -math.pi < after.theta <= math.pi


def test_gate_refuses_a_far_fix_and_keeps_the_pose() -> None:
    ekf = make(x=2.0, y=3.0)
    t = drive(ekf, 0, 0.5, 0.0, 0.0, 0.0)
    before = ekf.estimate()
    ok = ekf.update_position(t, (6.0, 8.0), np.eye(2) * 0.05)
    assert not ok
    after = ekf.estimate()
    assert (after.x, after.y) == (before.x, before.y)
    assert ekf.stats.rejected["cnn"] == 1
    assert ekf.stats.reject_fraction("cnn") == 1.0


def test_a_consistent_fix_is_accepted_and_pulls_by_the_kalman_gain() -> None:
    ekf = PoseEkf.from_config(CFG)  # no set_pose: position std init_sigma_m
    assert ekf.update_position(0, (1.0, 1.0), np.eye(2) * 0.04)
    e = ekf.estimate()
    assert (e.x, e.y) == pytest.approx((1.0, 1.0), abs=0.05)
    assert e.source == "cnn"
    assert e.sigma_xy_m < 0.25


def test_gyro_bias_is_learned_at_rest() -> None:
    ekf = make()
    bias = 0.0002  # rad/s: what a start-up calibration may leave (2 sigma of the prior)
    t = 0
    rng = np.random.default_rng(1)
    for _ in range(3000):  # 15 s at 200 Hz, wheels still
        t += 5 * MS
        ekf.update_gyro(t, bias + rng.normal(0, 0.0007))  # MPU6050 noise at DLPF 42 Hz
        if t % (10 * MS) == 0:
            ekf.update_odometry(t, 0.0, 0.0, 0.0)
    e = ekf.estimate()
    assert e.gyro_bias == pytest.approx(bias, abs=0.0001)  # ~2 sigma: the bias walks
    # The bias did not leak into the heading: a stationary robot keeps its heading.
    assert abs(e.theta) < math.radians(1.0)


def test_gyro_garbage_sample_is_gated() -> None:
    ekf = make()
    t = drive(ekf, 0, 0.5, 0.0, 0.0, 0.0)
    assert not ekf.update_gyro(t + 5 * MS, 30.0)  # a corrupted I2C read, 1700 deg/s
    assert abs(ekf.estimate().omega) < 0.05


def test_gyro_heading_initialises_an_unknown_heading() -> None:
    ekf = PoseEkf.from_config(CFG)  # heading std 180 deg
    ekf.update_gyro(5 * MS, 0.0, heading_rad=1.0)
    e = ekf.estimate()
    assert e.theta == pytest.approx(1.0, abs=0.01)
    assert math.sqrt(e.cov3[2, 2]) == pytest.approx(
        math.radians(CFG.fusion.gyro_heading_sigma_deg), rel=0.05
    )


def test_gyro_heading_adds_nothing_between_button_presses() -> None:
    # Same gyro integrated: a heading that creeps away from the filter (its own bias)
    # must not drag the filter along; the rate already told the filter everything.
    ekf = make(theta=0.0)
    t = 0
    for k in range(400):
        t += 5 * MS
        ekf.update_gyro(t, 0.0, heading_rad=0.2 + 0.001 * k)
    assert abs(ekf.estimate().theta) < 1e-3
    assert ekf.stats.heading_resets == 0


def test_heading_button_jump_re_references_at_once(caplog: pytest.LogCaptureFixture) -> None:
    ekf = make(theta=0.3)
    t = 0
    for _ in range(20):
        t += 5 * MS
        ekf.update_gyro(t, 0.0, heading_rad=0.25)  # estimator and filter differ by 0.05
    t += 5 * MS
    ekf.update_gyro(t, 0.0, heading_rad=math.pi / 2)  # button: θ_o changed
    assert ekf.estimate().theta == pytest.approx(math.pi / 2, abs=1e-9)
    assert ekf.stats.heading_resets == 1
    ekf.set_heading(t + 5 * MS, -1.0)
    assert ekf.estimate().theta == pytest.approx(-1.0, abs=1e-9)


def test_covariance_stays_symmetric_and_positive() -> None:
    ekf = make()
    rng = np.random.default_rng(3)
    t = 0
    for k in range(600):
        t += 5 * MS
        ekf.update_gyro(t, rng.normal(0.5, 0.01))
        if k % 2:
            ekf.update_odometry(t, *rng.normal(0.3, 0.05, 2), 0.5)
        if k % 20 == 0:
            e = ekf.estimate()
            ekf.update_position(
                t - 50 * MS, np.array([e.x, e.y]) + rng.normal(0, 0.2, 2), np.eye(2) * 0.05
            )
    p = ekf.covariance
    np.testing.assert_allclose(p, p.T, atol=1e-15)
    assert np.all(np.linalg.eigvalsh(p) > 0)


@settings(max_examples=40, deadline=None)
@given(
    theta=st.floats(-math.pi, math.pi),
    vx=st.floats(-2, 2),
    vy=st.floats(-2, 2),
)
def test_field_odometry_round_trips_through_the_body_frame(
    theta: float, vx: float, vy: float
) -> None:
    ekf = make(theta=theta)
    ekf.update_gyro(10 * MS, 0.0)
    ekf.update_odometry(10 * MS, vx, vy, 0.0)
    for _ in range(30):  # let the velocity states settle on the odometry
        ekf.update_odometry(ekf.t_ns + 1 * MS, vx, vy, 0.0)  # type: ignore[operator]
    e = ekf.estimate()
    assert (e.vx, e.vy) == pytest.approx((vx, vy), abs=0.02)


def test_estimate_extrapolates_without_changing_the_filter() -> None:
    ekf = make(theta=0.0)
    t = drive(ekf, 0, 1.0, 1.0, 0.0, 0.0)
    ahead = ekf.estimate(t + 500 * MS)
    assert ahead.x == pytest.approx(ekf.estimate().x + 0.5, abs=0.01)
    assert ahead.cov3[0, 0] > ekf.estimate().cov3[0, 0]
    assert ekf.t_ns == t


def test_bad_inputs_raise_clear_errors() -> None:
    ekf = make()
    with pytest.raises(ValueError, match="xy"):
        ekf.update_position(0, (1.0, 2.0, 3.0), np.eye(2))
    with pytest.raises(ValueError, match="cov3"):
        ekf.update_pose(0, 1.0, 2.0, 0.0, np.eye(2))
    with pytest.raises(ValueError, match="wheel"):
        ekf.update_wheels(0, [1.0, 2.0])


def test_wheel_turn_slip_calibrates_c_w_but_does_not_steer_the_heading() -> None:
    ekf = make(theta=0.0)
    t = 0
    for _ in range(1200):  # 6 s turning at 1 rad/s; the wheels over-report the turn by 8 %
        t += 5 * MS
        ekf.update_gyro(t, 1.0)
        if t % (10 * MS) == 0:
            ekf.update_odometry(t, 0.0, 0.0, 1.08)
    e = ekf.estimate()
    assert abs(wrap_angle(e.theta - 6.0)) < 0.01  # the gyro's 6 rad
    assert ekf.state[7] == pytest.approx(1.08, abs=0.01)  # c_w learned the slip
    assert e.omega == pytest.approx(1.0, abs=0.01)


def test_without_a_gyro_the_wheels_turn_the_heading() -> None:
    ekf = make(theta=0.0)
    t = 0
    for _ in range(100):
        t += 10 * MS
        ekf.update_odometry(t, 0.0, 0.0, 0.5)
    assert ekf.estimate().theta == pytest.approx(0.5, abs=0.02)


def test_zero_velocity_update_pins_the_bias_at_rest() -> None:
    ekf = make()
    t = 0
    for _ in range(400):  # 2 s still, gyro reading a 0.0002 rad/s bias, no noise
        t += 5 * MS
        ekf.update_gyro(t, 0.0002)
        if t % (10 * MS) == 0:
            ekf.update_odometry(t, 0.0, 0.0, 0.0)
    # 2 s of rest against a prior of 0.0001: most of the way, the rest as it stands on.
    assert 0.00013 < ekf.estimate().gyro_bias < 0.00021


def test_vision_fixes_leave_the_heading_to_the_gyro() -> None:
    ekf = make(x=2.0, y=3.0, theta=0.0)
    t = drive(ekf, 0, 2.0, 1.0, 0.0, 0.0)  # 2 m along +x: heading and y are now correlated
    th = ekf.estimate().theta
    assert ekf.update_position(t, (4.0, 3.4), np.eye(2) * 0.05)  # a fix 0.4 m to the left
    e = ekf.estimate()
    assert e.y > 3.01  # the position moved
    assert e.theta == pytest.approx(th, abs=1e-12)  # the heading did not
