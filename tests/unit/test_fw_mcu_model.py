"""The MCU model with explicit time: motors, encoders, watchdog, inputs, faults."""

from __future__ import annotations

import math

import pytest

from firmware_iface import messages as m
from firmware_iface.clock_sync import WRAP_US, McuClock
from firmware_iface.mcu_model import McuModel


def _of(msgs, cls):
    return [x for x in msgs if isinstance(x, cls)]


class FakeImu:
    def __init__(self):
        self.reads = 0
        self.fail = False

    def read_raw(self):
        self.reads += 1
        if self.fail:
            raise OSError(121, "Remote I/O error")
        return (100, -200, 16384), (5, -6, 70000), -1000  # gyro z over range: clamped


def test_boot_announces_identity_with_nonce_zero():
    model = McuModel(ticks_per_rev=1000)
    out = model.boot(5.0, m.ResetCause.WATCHDOG)
    assert out == [model.identity(nonce=0)]
    assert out[0].reset_cause == m.ResetCause.WATCHDOG and out[0].ticks_per_rev == 1000
    assert model.mcu_time_us == 0


def test_first_order_motor_and_exact_encoder_count():
    tau, tpr = 0.05, 2048
    model = McuModel(ticks_per_rev=tpr, motor_tau_s=tau)
    model.handle(m.WheelSpeeds(wheel_rad_s=(10.0, -10.0, 0.0, 60.0)), 0.0)
    for k in range(1, 11):  # keep the watchdog fed, 10 ms steps
        model.advance(k * 0.01)
        model.handle(m.WheelSpeeds(wheel_rad_s=(10.0, -10.0, 0.0, 60.0)), k * 0.01)
    t = 0.1
    assert model.omega[0] == pytest.approx(10.0 * (1 - math.exp(-t / tau)))
    assert model.omega[1] == pytest.approx(-model.omega[0])
    # ∫ω dt = c·t − c·τ·(1 − e^{−t/τ}), in ticks
    angle = 10.0 * t - 10.0 * tau * (1 - math.exp(-t / tau))
    assert model.ticks[0] == math.floor(angle * tpr / (2 * math.pi))
    assert model.ticks[2] == 0


def test_commands_are_clamped_to_max_speed():
    model = McuModel(max_wheel_speed_rad_s=20.0)
    model.handle(m.WheelSpeeds(wheel_rad_s=(100.0, -100.0, 0.0, 0.0)), 0.0)
    assert model.cmd[:2] == [20.0, -20.0]


def test_watchdog_trips_exactly_at_the_timeout_and_reports():
    model = McuModel()
    model.handle(m.WheelSpeeds(wheel_rad_s=(30.0,) * 4), 1.0)
    out = model.advance(1.199)
    assert not model.watchdog_tripped
    out = model.advance(1.5)  # one big step still trips at 1.2, not at 1.5
    trip = model.events("watchdog_trip")
    assert len(trip) == 1 and trip[0].t_s == pytest.approx(1.2)
    status = _of(out, m.Status)
    assert status and status[0].watchdog_tripped and status[0].watchdog_trips == 1
    assert status[0].flags & m.StatusFlag.MOTORS_ENABLED == 0
    # Motors decayed from 1.2 s on: 0.3 s = 6 τ later they are at 30·e^{-6}.
    assert model.omega[0] == pytest.approx(30.0 * (1 - math.exp(-0.2 / 0.05)) * math.exp(-6))
    # A new command clears the trip; the count stays.
    model.handle(m.WheelSpeeds(wheel_rad_s=(1.0,) * 4), 1.6)
    assert not model.watchdog_tripped and model.watchdog_trips == 1


def test_heartbeat_does_not_feed_the_motor_watchdog():
    model = McuModel()
    model.handle(m.WheelSpeeds(wheel_rad_s=(5.0,) * 4), 0.0)
    for k in range(1, 10):
        out = model.handle(m.Heartbeat(token=k), k * 0.05)
        assert _of(out, m.HeartbeatAck)[0].token == k
    assert model.watchdog_tripped
    assert not model.link_lost  # but the link is alive


def test_link_loss_stops_the_catcher():
    model = McuModel()
    model.handle(m.Catcher(duty_permille=800), 0.0)
    assert model.flags & m.StatusFlag.CATCHER_ON
    model.advance(0.99)
    assert model.catcher_duty == 800
    model.advance(1.01)
    assert model.catcher_duty == 0 and model.flags & m.StatusFlag.LINK_LOST


def test_set_config_is_clamped_and_applied():
    model = McuModel()
    out = model.handle(m.SetConfig(watchdog_timeout_ms=5, odometry_period_ms=20), 0.0)
    ack = _of(out, m.ConfigAck)[0]
    assert ack.watchdog_timeout_ms == 20 and ack.odometry_period_ms == 20
    model.handle(m.WheelSpeeds(wheel_rad_s=(1.0,) * 4), 0.0)
    model.advance(0.021)
    assert model.watchdog_tripped


def test_telemetry_rates():
    imu = FakeImu()
    model = McuModel(imu=imu)
    out = []
    for k in range(1, 1001):  # one second in 1 ms steps
        out += model.advance(k / 1000)
    assert len(_of(out, m.Odometry)) == pytest.approx(100, abs=1)
    assert len(_of(out, m.ImuRaw)) == pytest.approx(200, abs=1)
    assert len(_of(out, m.Status)) == pytest.approx(10, abs=2)  # + change-triggered ones
    assert 2 <= len(_of(out, m.Buttons)) <= 3
    imu_msg = _of(out, m.ImuRaw)[0]
    assert imu_msg.accel == (100, -200, 16384) and imu_msg.gyro == (5, -6, 32767)


def test_imu_failure_sets_fault_and_recovers():
    imu = FakeImu()
    model = McuModel(imu=imu)
    model.advance(0.01)
    imu.fail = True
    out = model.advance(0.02)
    assert model.faults & m.Fault.IMU_FAIL
    assert any(s.faults & m.Fault.IMU_FAIL for s in _of(out, m.Status))
    imu.fail = False
    model.advance(0.03)
    assert not model.faults & m.Fault.IMU_FAIL


def test_button_and_ball_are_reported_on_change():
    model = McuModel()
    model.advance(0.001)
    model.press_heading_button()
    out = model.advance(0.002)
    b = _of(out, m.Buttons)[-1]
    assert b.state == m.Button.HEADING_OFFSET and b.heading_presses == 1
    model.press_heading_button(True)  # held, not a new press
    model.press_heading_button(False)
    model.press_heading_button(True)
    assert model.heading_presses == 2
    model.set_ball(True)
    ball = _of(model.advance(0.003), m.Ball)[-1]
    assert ball.present == 1 and ball.raw > 512


def test_stall_is_detected_and_cleared():
    model = McuModel()
    model.stalled[2] = True
    t = 0.0
    while t < 0.5:
        model.handle(m.WheelSpeeds(wheel_rad_s=(5.0,) * 4), t)
        t += 0.01
    assert model.faults == m.Fault.MOTOR2_STALL
    assert model.omega[2] == 0.0 and model.ticks[2] == 0
    model.stalled[2] = False
    for _ in range(30):
        model.handle(m.WheelSpeeds(wheel_rad_s=(5.0,) * 4), t)
        t += 0.01
    assert model.faults == 0


def test_kicker_needs_recharge_and_a_live_command_stream():
    model = McuModel()
    model.handle(m.WheelSpeeds(wheel_rad_s=(0.0,) * 4), 0.0)
    model.handle(m.Kick(pulse_ms=10), 0.01)
    model.handle(m.WheelSpeeds(wheel_rad_s=(0.0,) * 4), 0.1)
    model.handle(m.Kick(pulse_ms=10), 0.1)  # not recharged
    assert model.kicks == 1 and len(model.events("kick_refused")) == 1
    model.advance(2.0)  # watchdog tripped by now
    model.handle(m.Kick(pulse_ms=10), 2.0)
    assert model.kicks == 1 and len(model.events("kick_refused")) == 2


def test_battery_low_fault():
    model = McuModel(battery_v=13.0)
    model.advance(0.1)
    assert model.status().faults & m.Fault.BATTERY_LOW and model.status().battery_mv == 13000


def test_mcu_time_wraps_and_clock_unwraps():
    model = McuModel(t_s=0.0)
    model.advance(WRAP_US / 1e6 + 1.0)
    assert model.mcu_time_us == 1_000_000
    clock = McuClock()
    assert clock.unwrap(WRAP_US - 10) == WRAP_US - 10
    assert clock.unwrap(5) == WRAP_US + 5  # wrapped forward
    assert clock.unwrap(WRAP_US - 20) == WRAP_US - 20  # a slightly older sample


def test_clock_sync_uses_the_fastest_round_trip():
    clock = McuClock()
    assert clock.to_host_ns(0) is None
    # MCU clock = host clock - 1 s exactly; two round trips, one slow and asymmetric.
    clock.add_round_trip(10_000_000_000, 10_040_000_000, 9_001_000)  # 40 ms, skewed
    clock.add_round_trip(11_000_000_000, 11_000_200_000, 10_000_100)  # 0.2 ms
    assert clock.to_host_ns(10_500_000) == pytest.approx(11_500_000_000, abs=10_000)


def test_identity_request_is_followed_by_the_input_baseline():
    model = McuModel()
    model.press_heading_button()
    model.press_heading_button(False)
    model.advance(0.01)  # sent once already (before any host listened)
    out = model.handle(m.IdentityRequest(nonce=9), 0.02)
    assert _of(out, m.Identity)[0].nonce == 9
    assert _of(out, m.Buttons)[0].heading_presses == 1
    assert _of(out, m.Ball) and _of(out, m.Status)
