"""TractionCheck: wheels that change speed while the accelerometer feels nothing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robotd.config import load_config
from robotd.fusion import PoseEkf
from robotd.fusion.traction import TractionCheck
from robotd.sensors.imu.accel import PlanarAccel

MS = 1_000_000
T0 = 1_000_000_000


def _feed(check: TractionCheck, seconds: float, wheel_u, accel_x, omega: float = 0.0,
          v: float = 0.0, t0: int = 0) -> list[int]:  # fmt: skip
    """Accelerometer at 200 Hz, odometry at 100 Hz; ``wheel_u(s)`` and ``accel_x(s)`` give
    the wheels' forward speed (m/s) and the felt forward acceleration (m/s²) at s seconds.
    Returns the skid start times the check reported."""
    found = []
    for k in range(round(seconds * 200)):
        t = t0 + k * 5 * MS
        s = k * 0.005
        check.accel(t, accel_x(s), 0.0, omega)
        if k % 2 == 0:
            start = check.odometry(t, wheel_u(s), v)
            if start is not None:
                found.append(start)
    return found


def _shuttle_u(s: float) -> float:
    """Forward speed (m/s) of a robot shuttling 0 -> 1 -> 0 m/s at 2 m/s², once a second."""
    phase = s % 1.0
    return 2.0 * phase if phase < 0.5 else 2.0 * (1.0 - phase)


def _shuttle_a(s: float) -> float:
    return 2.0 if s % 1.0 < 0.5 else -2.0


def _armed() -> tuple[TractionCheck, int]:
    """A check whose accelerometer felt 3 s of shuttling (it arms), and the next time."""
    check = TractionCheck(window_s=0.2, threshold_m_s=0.35)
    assert _feed(check, 3.0, _shuttle_u, _shuttle_a) == []
    assert check.armed
    return check, 3_000 * MS


def test_an_accelerometer_that_never_felt_the_motion_reports_no_skid() -> None:
    # Stuck, mounted wrong, or a simulated MCU whose IMU feels only gravity: the wheels
    # shuttle, the accelerometer reads nothing. Each start would look like a skid.
    check = TractionCheck(window_s=0.2, threshold_m_s=0.35)
    assert _feed(check, 5.0, _shuttle_u, lambda s: 0.0) == []
    assert not check.armed and check.confirmed == 0


def test_wheels_spinning_up_without_the_body_is_a_skid_dated_to_the_window_start() -> None:
    check, t0 = _armed()
    # 1 s standing, then the wheels ramp to 1 m/s in 0.1 s; the body does not move.
    starts = _feed(check, 2.0, lambda s: min(1.0, max(0.0, (s - 1.0) * 10)), lambda s: 0.0, t0=t0)
    starts = [t - t0 for t in starts]
    assert starts and check.skids == len(starts)
    # First reported when the window's change passes 0.35 m/s (at ~1.04 s); dated 0.2 s
    # earlier, before the ramp began, so the filter re-judges all the odometry of the ramp.
    # (The check restarts after a report; the filter holds it reset while the slip lasts.)
    assert 0.80e9 <= starts[0] <= 1.0e9
    assert all(t < 1.2e9 for t in starts)  # nothing once the wheels run steadily


def test_a_real_acceleration_felt_by_the_accelerometer_is_no_skid() -> None:
    check = TractionCheck(window_s=0.2, threshold_m_s=0.35)

    # 0 -> 2 m/s at 4 m/s² from 1 s to 1.5 s, and back down: wheels and body agree.
    def u(s: float) -> float:
        return float(np.clip(4.0 * (s - 1.0), 0.0, 2.0) - np.clip(4.0 * (s - 2.5), 0.0, 2.0))

    def a(s: float) -> float:
        return (4.0 if 1.0 <= s < 1.5 else 0.0) - (4.0 if 2.5 <= s < 3.0 else 0.0)

    check, t0 = _armed()
    assert _feed(check, 4.0, u, a, t0=t0) == []


def _turning(omega: float, omega_told: float) -> list[int]:
    """Constant field velocity (1 m/s) while turning at ``omega`` rad/s: the robot-frame
    velocity rotates (u̇ = ω·v, v̇ = -ω·u) and nothing is felt. The check is told the
    turn rate ``omega_told``. Returns the skid starts it reported."""
    check, t0 = _armed()
    t0 += 200 * MS  # a gap: the check starts its window afresh, still armed
    found = []
    for k in range(600):
        t = t0 + k * 5 * MS
        s = k * 0.005
        check.accel(t, 0.0, 0.0, omega_told)
        u, v = math.cos(omega * s), -math.sin(omega * s)
        if k % 2 == 0 and (start := check.odometry(t, u, v)) is not None:
            found.append(start)
    return found


def test_the_turn_of_the_body_frame_is_no_skid() -> None:
    assert _turning(2.0, omega_told=2.0) == []
    # Without the turn term the same data look like a 0.4 m/s change per 0.2 s.
    assert _turning(2.0, omega_told=0.0)


def test_without_an_accelerometer_nothing_is_checked() -> None:
    check = TractionCheck(window_s=0.2, threshold_m_s=0.35)
    for k in range(200):
        assert check.odometry(k * 10 * MS, min(2.0, k * 0.1), 0.0) is None
    # An accelerometer that stopped 0.1 s ago is as good as none.
    check.accel(0, 0.0, 0.0, 0.0)
    assert check.odometry(100 * MS, 3.0, 0.0) is None


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ValueError, match="window_s > 0"):
        TractionCheck(window_s=0.0, threshold_m_s=0.35)


def _ekf_drive(ekf: PoseEkf, k0: int, n: int, wheel_u, accel) -> int:
    """n gyro samples (200 Hz, heading π/2) with ``accel(k)`` (robot frame: forward is
    y_r); wheel odometry at 100 Hz saying forward ``wheel_u(k)``."""
    for k in range(k0, k0 + n):
        t = T0 + k * 5 * MS
        ekf.update_gyro(t, 0.0, None, accel=accel(k))
        if k % 2 == 0:
            ekf.update_wheels(t, ekf.drive.wheel_speeds(0.0, wheel_u(k), 0.0, math.pi / 2))
    return k0 + n


def _standing_robot_with_spinning_wheels(threshold: float) -> tuple[PoseEkf, float]:
    cfg = load_config(env={}, overrides=[f"fusion.traction_threshold_m_s={threshold}"])
    ekf = PoseEkf.from_config(cfg)
    ekf.set_pose(T0, 3.0, 4.0, math.pi / 2)
    # 3 s of shuttling that the accelerometer feels (the check arms), 2 s standing.
    k = _ekf_drive(ekf, 1, 600, lambda k: _shuttle_u(k * 0.005),
                   lambda k: PlanarAccel(0.0, _shuttle_a(k * 0.005)))  # fmt: skip
    k = _ekf_drive(ekf, k, 400, lambda k: 0.0, lambda k: PlanarAccel(0.0, 0.0))
    y0 = float(ekf.state[1])
    # Wheels ramp to 1 m/s in 0.1 s and spin on for 1 s; the body stays (blocked, no hit).
    _ekf_drive(ekf, k, 220, lambda j: min(1.0, (j - k) / 20), lambda j: PlanarAccel(0.0, 0.0))
    return ekf, float(ekf.state[1]) - y0


def test_filter_believes_the_accelerometer_over_wheels_that_spin() -> None:
    ekf, moved = _standing_robot_with_spinning_wheels(0.35)
    assert ekf.stats.skids == 1 and ekf.stats.slip_events >= 1
    assert ekf.stats.odo_skipped >= 20
    # Without the check the same run moves the estimate about a metre (next test).
    assert abs(moved) < 0.3


def test_with_the_check_off_the_spinning_wheels_carry_the_estimate_away() -> None:
    ekf, moved = _standing_robot_with_spinning_wheels(0.0)
    assert ekf.stats.skids == 0
    assert moved > 0.6
