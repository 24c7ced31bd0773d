"""SafetyGate and MotionController: every stop condition, expiry, clamping, resume from rest."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robotd.config.schema import Config
from robotd.control import FieldVelocity, MotionController, SafetyGate
from robotd.kinematics import OmniDrive

MS = 1_000_000
CFG = Config()
DRIVE = OmniDrive(CFG.drive.alpha_deg, l=CFG.drive.center_to_wheel_m, r=CFG.drive.wheel_radius_m)
FWD = FieldVelocity(0.0, 1.0, 0.0)


def healthy(gate: SafetyGate, t_ns: int) -> None:
    gate.mcu_seen(t_ns)
    gate.sensor_seen("gyro", t_ns)
    gate.sensor_seen("odometry", t_ns)
    gate.pose_seen(t_ns, 0.05)


def test_no_motion_before_start_then_eq3_to_5_wheels() -> None:
    gate = SafetyGate.from_config(CFG, DRIVE)
    healthy(gate, 0)
    out = gate.apply(0, FWD, math.pi / 2)
    assert out.reason == "not_started" and not out.moving
    np.testing.assert_array_equal(out.wheel_rad_s, np.zeros(4))
    gate.start(0)
    out = gate.apply(1 * MS, FWD, math.pi / 2)
    assert out.reason is None and out.moving
    np.testing.assert_allclose(out.wheel_rad_s, DRIVE.wheel_speeds(0.0, 1.0, 0.0, math.pi / 2))


@pytest.mark.parametrize(
    ("fault", "reason"),
    [
        (lambda g, t: g.estop(t, "button"), "estop"),
        (lambda g, t: g.stop(t), "not_started"),
        (lambda g, t: g.mcu_lost(t), "mcu_link"),
        (lambda g, t: g.pose_seen(t, 2.5), "pose_lost"),
    ],
)
def test_each_fault_stops_the_wheels(fault, reason: str) -> None:
    gate = SafetyGate.from_config(CFG, DRIVE)
    healthy(gate, 0)
    gate.start(0)
    assert gate.apply(0, FWD, 0.0).moving
    fault(gate, 1 * MS)
    out = gate.apply(2 * MS, FWD, 0.0)
    assert out.reason == reason and not out.moving
    assert not np.any(out.wheel_rad_s)


@pytest.mark.parametrize(
    ("silent", "reason"),
    [
        ("mcu", "mcu_link"),
        ("gyro", "stale_sensor:gyro"),
        ("odometry", "stale_sensor:odometry"),
        ("pose", "pose_lost"),
    ],
)
def test_silence_beyond_its_timeout_stops(silent: str, reason: str) -> None:
    gate = SafetyGate.from_config(CFG, DRIVE)
    healthy(gate, 0)
    gate.start(0)
    t = 0
    for _ in range(100):  # keep everything but one feed alive for 1 s
        t += 10 * MS
        if silent != "mcu":
            gate.mcu_seen(t)
        for s in ("gyro", "odometry"):
            if s != silent:
                gate.sensor_seen(s, t)
        if silent != "pose":
            gate.pose_seen(t, 0.05)
    assert gate.apply(t, FWD, 0.0).reason == reason


def test_estop_latches_until_cleared_and_restarted() -> None:
    gate = SafetyGate.from_config(CFG, DRIVE)
    healthy(gate, 0)
    gate.start(0)
    gate.estop(1, "collision")
    with pytest.raises(RuntimeError, match="clear_estop"):
        gate.start(2)
    gate.clear_estop(3)
    healthy(gate, 4)
    assert gate.apply(4, FWD, 0.0).reason == "not_started"
    gate.start(5)
    assert gate.apply(5, FWD, 0.0).moving
    assert [e for _, e in gate.history if not e.startswith("gate:")] == [
        "start", "estop:collision", "clear_estop", "start",
    ]  # fmt: skip


def test_clamp_scales_all_wheels_together_keeping_direction() -> None:
    gate = SafetyGate.from_config(CFG, DRIVE)
    healthy(gate, 0)
    gate.start(0)
    fast = FieldVelocity(5.0, 3.0, 2.0)
    out = gate.apply(0, fast, 0.3)
    raw = DRIVE.wheel_speeds(5.0, 3.0, 2.0, 0.3)
    assert out.clamped
    assert np.max(np.abs(out.wheel_rad_s)) == pytest.approx(CFG.drive.max_wheel_speed_rad_s)
    np.testing.assert_allclose(
        out.wheel_rad_s / np.linalg.norm(out.wheel_rad_s), raw / np.linalg.norm(raw)
    )
    bad, clamped = gate.clamp(np.array([1.0, np.nan, 0.0, 0.0]))
    assert clamped and not np.any(bad)


def run_controller(mc: MotionController, t0: int, seconds: float, pose=(1.0, 1.0, 0.0)):
    t, steps = t0, []
    for _ in range(round(seconds * 100)):
        t += 10 * MS
        healthy(mc.gate, t)
        steps.append(mc.step(t, *pose))
    return t, steps


def test_velocity_command_expires_and_ramps_down() -> None:
    mc = MotionController(CFG)
    healthy(mc.gate, 0)
    mc.gate.start(0)
    mc.command_velocity(0, 1.0, 0.0, 0.0, timeout_s=0.5)
    _, steps = run_controller(mc, 0, 1.5)
    speeds = [s.velocity.speed for s in steps]
    assert max(speeds) == pytest.approx(1.0, abs=1e-9)
    assert steps[45].mode == "velocity"
    assert steps[60].mode == "idle"  # expired at 0.5 s
    assert speeds[-1] == 0.0 and not steps[-1].output.moving


def test_goto_reaches_goal_with_ideal_pose_feedback() -> None:
    mc = MotionController(CFG)
    healthy(mc.gate, 0)
    mc.gate.start(0)
    mc.goto(0, 2.0, 1.5, math.pi / 2)
    x, y, th, t = 1.0, 1.0, 0.0, 0
    for _ in range(400):
        t += 10 * MS
        healthy(mc.gate, t)
        s = mc.step(t, x, y, th)
        # Integrate the wheels back to motion: eq. 3-5 and their inverse agree.
        vx, vy, om = DRIVE.body_velocity(s.output.wheel_rad_s, th)
        x, y, th = x + vx * 0.01, y + vy * 0.01, th + om * 0.01
    assert math.hypot(x - 2.0, y - 1.5) < 0.05
    assert abs(th - math.pi / 2) < math.radians(3)
    assert mc.mode == "idle"


def test_gate_stop_resets_the_ramp_so_motion_resumes_from_rest() -> None:
    mc = MotionController(CFG)
    healthy(mc.gate, 0)
    mc.gate.start(0)
    mc.command_velocity(0, 2.0, 0.0, 0.0, timeout_s=5.0)
    t, _ = run_controller(mc, 0, 1.0)
    mc.gate.stop(t)
    t, steps = run_controller(mc, t, 0.1)
    assert steps[-1].output.reason == "not_started"
    mc.gate.start(t)
    t, steps = run_controller(mc, t, 0.01)
    assert steps[-1].velocity.speed == pytest.approx(0.03, abs=1e-9)  # 3 m/s² × 10 ms
