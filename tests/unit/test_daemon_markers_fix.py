"""Marker fixes for the EKF: the camera mount, the covariance given to the filter, the
reset rule (robotd/daemon/markers_fix.py), against the real PoseEkf."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robotd.angles import wrap_angle
from robotd.config import load_config
from robotd.daemon.markers_fix import Mount, RejectStreak, ekf_covariance
from robotd.errors import ConfigError
from robotd.fusion.ekf import PoseEkf

MOUNT = Mount(yaw_rad=math.radians(30.0), offset_right_m=0.05, offset_forward_m=-0.12, height_m=0.9)


def test_mount_from_config_reads_degrees_and_the_offset() -> None:
    cfg = load_config(
        env={}, overrides=["markers.mount_yaw_deg=90", "markers.mount_offset_m=[0.1, 0.2]"]
    )
    m = Mount.from_config(cfg.markers)
    assert m.yaw_rad == pytest.approx(math.pi / 2)
    assert (m.offset_right_m, m.offset_forward_m, m.height_m) == (0.1, 0.2, 0.9)


def test_mount_offset_of_the_wrong_length_is_a_config_error() -> None:
    cfg = load_config(env={}, overrides=["markers.mount_offset_m=[0.1]"])
    with pytest.raises(ConfigError, match=r"mount_offset_m = \[0.1\]: expected \[x_r, y_r\]"):
        Mount.from_config(cfg.markers)


def test_camera_offset_follows_the_robot_frame_convention() -> None:
    # robotd.kinematics: at θ = 90° the robot frame coincides with the field frame, so a camera
    # 0.05 m to the right (x_r) and 0.12 m behind (-y_r) sits at (+0.05, -0.12) in F.
    m = Mount(0.0, 0.05, -0.12)
    x, y, yaw = m.camera_from_robot(1.0, 2.0, math.pi / 2)
    assert (x, y, yaw) == pytest.approx((1.05, 1.88, math.pi / 2))
    # facing +x_f (θ = 0) the robot's right is -y_f and its forward +x_f
    x, y, yaw = m.camera_from_robot(1.0, 2.0, 0.0)
    assert (x, y, yaw) == pytest.approx((0.88, 1.95, 0.0))


@pytest.mark.parametrize("theta", [-3.0, -1.0, 0.0, 0.7, 2.5, math.pi])
def test_robot_from_camera_inverts_camera_from_robot(theta: float) -> None:
    cx, cy, cyaw = MOUNT.camera_from_robot(3.0, 4.0, theta)
    assert abs(wrap_angle(cyaw - theta - math.radians(30.0))) < 1e-12
    x, y, th, cov = MOUNT.robot_from_camera(cx, cy, cyaw)
    assert cov is None
    assert (x, y) == pytest.approx((3.0, 4.0), abs=1e-12)
    assert abs(wrap_angle(th - theta)) < 1e-12


def test_covariance_goes_through_the_mount_jacobian() -> None:
    """Propagate samples of a camera pose through the conversion: same covariance."""
    rng = np.random.default_rng(3)
    cov_c = np.array([[4e-6, 1e-6, 2e-6], [1e-6, 9e-6, -1e-6], [2e-6, -1e-6, 2.5e-5]])
    mean = np.array([2.0, 5.0, 1.2])
    samples = rng.multivariate_normal(mean, cov_c, size=20000)
    out = np.array([MOUNT.robot_from_camera(*s)[:3] for s in samples])
    _x, _y, _th, cov_r = MOUNT.robot_from_camera(*mean, cov_c)
    assert cov_r is not None
    sd = np.sqrt(np.diag(cov_r))
    # in units of the standard deviations: sampling error ~ 1/sqrt(20000) < 0.01
    np.testing.assert_allclose(
        np.cov(out.T) / np.outer(sd, sd), cov_r / np.outer(sd, sd), atol=0.04
    )
    # uncorrelated: the heading's uncertainty swings the centre round the camera by the offset
    diag = np.diag([4e-6, 9e-6, 2.5e-5])
    _x, _y, _th, cov_d = MOUNT.robot_from_camera(*mean, diag)
    assert cov_d is not None
    assert cov_d[0, 0] + cov_d[1, 1] == pytest.approx(13e-6 + 2.5e-5 * (0.05**2 + 0.12**2))


def test_ekf_covariance_adds_motion_and_lifts_floors_keeping_correlation() -> None:
    solver = np.array([[1e-8, 5e-9, 0.0], [5e-9, 1e-8, 0.0], [0.0, 0.0, 1e-10]])
    still = ekf_covariance(solver, min_sigma_m=0.01, min_sigma_rad=math.radians(0.2),
                           time_sigma_s=0.01)  # fmt: skip
    assert still[0, 0] == pytest.approx(1e-4) and still[1, 1] == pytest.approx(1e-4)
    assert still[2, 2] == pytest.approx(math.radians(0.2) ** 2)
    assert still[0, 1] == pytest.approx(5e-9)
    moving = ekf_covariance(solver, min_sigma_m=0.0, min_sigma_rad=0.0, time_sigma_s=0.01,
                            vx=2.0, vy=0.0, omega=3.0)  # fmt: skip
    assert moving[0, 0] == pytest.approx(1e-8 + (2.0 * 0.01) ** 2)
    assert moving[1, 1] == pytest.approx(1e-8)  # no motion along y
    assert moving[2, 2] == pytest.approx(1e-10 + (3.0 * 0.01) ** 2)
    assert np.allclose(moving, moving.T)


S = 1_000_000_000  # ns


def test_reject_streak_needs_fixes_in_a_row_that_follow_from_each_other() -> None:
    s = RejectStreak(3)
    assert not s.rejected(0, 3.0, 1.0, 0.5)
    assert not s.rejected(S // 3, 3.5, 1.0, 0.6)  # shoved: 1.5 m/s, plausible
    assert s.count == 2
    # a fix 4 m away a third of a second later is no trajectory: a new streak starts there
    assert not s.rejected(2 * S // 3, 3.5, 5.0, 0.6)
    assert s.count == 1
    assert not s.rejected(S, 3.5, 5.05, 0.62)
    assert s.rejected(4 * S // 3, 3.52, 5.1, 0.6)
    assert s.resets == 1 and s.count == 0
    # a heading that spins faster than a robot turns breaks the streak as well
    s.rejected(2 * S, 1.0, 1.0, 0.0)
    assert not s.rejected(2 * S + S // 10, 1.0, 1.0, 3.0)
    assert s.count == 1
    s.accepted()  # an accepted fix ends the streak
    assert s.count == 0
    never = RejectStreak(0)
    assert not any(never.rejected(i * S, 5.0, 5.0, 1.0) for i in range(10))


def test_a_confidently_wrong_filter_refuses_fixes_and_the_streak_resets_it() -> None:
    """Why the rule exists: the EKF's gate refuses a true fix far from a tight estimate."""
    cfg = load_config(env={})
    ekf = PoseEkf.from_config(cfg)
    t = 1_000_000_000
    ekf.set_pose(t, 2.0, 3.0, 0.0)  # placed by hand, wrongly: the robot faces +y_f at (4, 5)
    cov = np.diag([1e-4, 1e-4, math.radians(0.2) ** 2])
    streak = RejectStreak(cfg.markers.reinit_after_rejects)
    reset_at = None
    for i in range(1, 8):
        t_i = t + i * 300_000_000
        ekf.update_odometry(t_i, 0.0, 0.0, 0.0)
        if ekf.update_pose(t_i, 4.0, 5.0, math.pi / 2, cov, "markers"):
            break
        if streak.rejected(t_i, 4.0, 5.0, math.pi / 2):
            ekf.set_pose(t_i, 4.0, 5.0, math.pi / 2)
            reset_at = i
            break
    assert reset_at == cfg.markers.reinit_after_rejects
    t_next = t + 9 * 300_000_000
    ekf.update_odometry(t_next, 0.0, 0.0, 0.0)
    assert ekf.update_pose(t_next, 4.001, 5.0, math.pi / 2, cov, "markers")
    assert ekf.estimate(t_next).source == "markers"
