"""WheelVouch: fixes that drift as the wheels claim end a slip episode."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robotd.config import load_config
from robotd.fusion import PoseEkf
from robotd.fusion.vouch import VouchParams, WheelVouch
from robotd.sensors.imu.accel import PlanarAccel

MS = 1_000_000
FIX_NS = 80 * MS  # 12.5 fixes/s, as the shipped CNN runs in the match


def _episode(vouch: WheelVouch, v_true, v_filter, claim, n: int, noise_m: float = 0.0,
             gain: float = 0.4, seed: int = 0) -> int | None:  # fmt: skip
    """n fixes of a filter whose position moves at ``v_filter`` while the robot moves at
    ``v_true`` (field frame, m/s); each fix pulls the position ``gain`` of the way over.
    The wheels claim ``claim`` (wheel − filter velocity). The index of the fix that
    vouched, or None."""
    rng = np.random.default_rng(seed)
    vouch.follow(0)
    truth = np.zeros(2)
    est = np.zeros(2)
    for k in range(n):
        truth += np.asarray(v_true) * FIX_NS / 1e9
        est += np.asarray(v_filter) * FIX_NS / 1e9
        vouch.wheels(*claim)
        residual = truth + rng.normal(0.0, noise_m, 2) - est
        pull = gain * residual
        est += pull
        if vouch.fix(k * FIX_NS, (residual[0], residual[1]), (pull[0], pull[1])):
            return k
    return None


def test_wheels_right_and_the_filter_wrong_are_vouched_for_within_a_second_and_a_half() -> None:
    vouch = WheelVouch(VouchParams())
    # The filter believes (0, 0); the robot and its wheels go 0.8 m/s along x.
    k = _episode(vouch, (0.8, 0.0), (0.0, 0.0), (0.8, 0.0), 40, noise_m=0.1)
    assert k is not None and 11 <= k <= 18 and vouch.vouched


def test_a_blocked_robot_whose_wheels_spin_is_never_vouched_for() -> None:
    vouch = WheelVouch(VouchParams())
    # Body still, filter still (the accelerometer felt the stop), wheels claim 1 m/s.
    assert _episode(vouch, (0.0, 0.0), (0.0, 0.0), (1.0, 0.0), 100, noise_m=0.1) is None
    # Nor a shoved robot whose wheels stand while the body (and the filter) slide.
    shoved = WheelVouch(VouchParams())
    assert _episode(shoved, (0.5, 0.2), (0.5, 0.2), (-0.5, -0.2), 100, noise_m=0.1) is None


def test_scattered_fixes_vouch_for_nothing() -> None:
    vouch = WheelVouch(VouchParams())
    assert _episode(vouch, (0.8, 0.0), (0.0, 0.0), (0.8, 0.0), 60, noise_m=0.4) is None


def test_without_a_wheel_claim_or_in_a_new_episode_the_evidence_starts_over() -> None:
    vouch = WheelVouch(VouchParams())
    vouch.follow(0)
    assert not vouch.fix(0, (0.1, 0.0), (0.04, 0.0))  # no odometry seen this episode yet
    assert _episode(vouch, (0.8, 0.0), (0.0, 0.0), (0.8, 0.0), 40) is not None
    saved = vouch.state()
    vouch.follow(5 * MS)  # the next episode
    assert not vouch.vouched and vouch.state().entries == ()
    vouch.restore(saved)
    assert vouch.vouched and vouch.state() == saved


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ValueError, match="min_fixes"):
        WheelVouch(VouchParams(min_fixes=2))


def _wrong_velocity_episode(vouch_m_s: float) -> tuple[PoseEkf, float]:
    """A robot driving +y_f at 1 m/s (θ = π/2) takes a hit beyond the sensor's range that
    leaves the filter believing it stopped; the wheels keep telling the truth and fixes
    of the true position come at 12.5 Hz. Returns the filter and the position error (m)
    2.5 s after the hit."""
    cfg = load_config(env={}, overrides=[f"fusion.slip_vouch_m_s={vouch_m_s}"])
    ekf = PoseEkf.from_config(cfg)
    t0 = 1_000_000_000
    ekf.set_pose(t0, 3.0, 2.0, math.pi / 2)
    rng = np.random.default_rng(7)
    quiet = PlanarAccel(0.0, 0.0)
    y = 2.0
    for k in range(1, 1000):  # 5 s at 200 Hz gyro, 100 Hz wheels, 12.5 Hz fixes
        t = t0 + k * 5 * MS
        y = 2.0 + k * 0.005
        hit = k == 500
        ekf.update_gyro(t, 0.0, None, accel=PlanarAccel(0.0, -157.0, saturated=True) if hit
                        else quiet)  # fmt: skip
        if hit:
            ekf._kalman.x[4] = 0.0  # what the hit left: the filter thinks the robot stopped
        if k % 2 == 0:
            ekf.update_wheels(t, ekf.drive.wheel_speeds(0.0, 1.0, 0.0, math.pi / 2))
        if k % 16 == 0:
            z = np.array([3.0, y]) + rng.normal(0.0, 0.08, 2)
            ekf.update_position(t, z, np.eye(2) * 0.1**2)
    est = ekf.estimate(t0 + 999 * 5 * MS)
    return ekf, math.hypot(est.x - 3.0, est.y - y)


def test_filter_ends_a_wrong_velocity_episode_when_the_fixes_vouch_for_the_wheels() -> None:
    ekf, err = _wrong_velocity_episode(0.3)
    assert ekf.stats.vouched == 1
    assert ekf.state[4] == pytest.approx(1.0, abs=0.1)  # the wheels' velocity again
    assert err < 0.15
    # Off, the episode runs on (to its 6 s timeout) with the velocity still wrong.
    off, err_off = _wrong_velocity_episode(0.0)
    assert off.stats.vouched == 0 and off._slip.active
    assert err_off > err + 0.1
