"""The threaded MPU6050 source: delivery to asyncio, calibration, degrade/fail/recover, errors."""

from __future__ import annotations

import errno
import logging
import math

import numpy as np
import pytest
import smbus2

from robotd.config.schema import ImuSection
from robotd.const import STANDARD_GRAVITY_M_S2
from robotd.errors import (
    DeviceNotFoundError,
    DevicePermissionError,
    HardwareError,
    SensorTimeoutError,
)
from robotd.sensors import open_imu
from robotd.sensors.clock import ManualClock
from robotd.sensors.imu import Mpu6050, Mpu6050Source
from robotd.sensors.imu.mpu6050 import open_smbus
from robotd.sim.fake_mpu6050 import FakeMPU6050


async def test_samples_reach_asyncio_at_the_imu_rate_from_a_thread() -> None:
    fake = FakeMPU6050(seed=4)
    src = Mpu6050Source(Mpu6050(fake, rate_hz=200.0), bias_calibration_s=0.1)
    async with src:
        await src.wait_ready(5.0)
        fake.set_motion(gyro_rad_s=(0.0, 0.0, 0.5))
        samples = [await src.get(1.0) for _ in range(60)]
        assert src.state == "ok"
        stats = src.stats
    t = np.array([s.t_ns for s in samples])
    dt = np.diff(t) / 1e9
    assert (dt > 0).all()
    assert np.median(dt) == pytest.approx(1 / 200.0, rel=0.02)  # 200 Hz by the sample clock
    assert samples[-1].rate_rad_s == pytest.approx(0.5, abs=0.02)  # CCW positive, bias removed
    assert samples[-1].heading_rad > math.pi / 2
    assert stats["calibration"]["still"] and stats["i2c_errors"] == 0
    assert stats["rate_hz"] > 150
    assert src.state == "closed" and fake.writes_to(0x6B)[-1] == 0x41  # chip asleep


async def test_wrong_chip_surfaces_at_wait_ready() -> None:
    src = Mpu6050Source(Mpu6050(FakeMPU6050(who_am_i=0x34)), bias_calibration_s=0.1)
    async with src:
        with pytest.raises(HardwareError, match="check your wiring"):
            await src.wait_ready(3.0)
        with pytest.raises(HardwareError):
            await src.get(0.1)
        assert src.state == "failed"


async def test_absent_chip_times_out_with_the_i2c_error() -> None:
    src = Mpu6050Source(Mpu6050(FakeMPU6050(address=0x69)), bias_calibration_s=0.1)
    async with src:
        with pytest.raises(SensorTimeoutError, match="Remote I/O error"):
            await src.wait_ready(0.3)


def stepped(seed: int = 0, **fake_kw):
    clock = ManualClock()
    fake = FakeMPU6050(seed=seed, clock=clock.now_ns, **fake_kw)
    src = Mpu6050Source(Mpu6050(fake, clock=clock), bias_calibration_s=0.5)
    return clock, fake, src


def run(clock: ManualClock, src: Mpu6050Source, seconds: float) -> int:
    got = 0
    for _ in range(round(seconds / src.poll_interval_s)):
        got += src.step()
        clock.sleep(src.poll_interval_s)
    return got


def test_error_burst_degrades_then_recovers() -> None:
    clock, fake, src = stepped()
    run(clock, src, 1.0)
    assert src.state == "ok"
    fake.inject_errors(12)  # three transactions fail all their attempts: motors starting
    assert run(clock, src, 0.05) > 0
    assert src.state == "degraded"
    assert src.stats["i2c_errors"] == 12 and src.stats["i2c_failed"] == 3
    run(clock, src, 1.2)
    assert src.state == "ok"


def test_random_bus_errors_keep_the_stream_going() -> None:
    clock, fake, src = stepped()
    run(clock, src, 1.0)
    src.drain()
    fake.set_error_rate(0.05)
    got = run(clock, src, 2.0)
    assert got > 0.95 * 400  # retries absorb almost everything
    assert src.stats["i2c_retried_ok"] > 0


def test_vanished_chip_fails_then_is_reconfigured() -> None:
    clock, fake, src = stepped()
    run(clock, src, 1.0)
    src.drain()
    fake.vanish()
    run(clock, src, 0.5)
    assert src.state == "failed" and src.reinits >= 1
    fake.reappear(power_cycled=True)  # it comes back in its reset state
    got = run(clock, src, 1.0)
    assert got > 150 and src.state == "ok"
    assert fake.reg(0x6B) == 0x01  # reconfigured: awake on the PLL
    assert src.calibration is not None  # the bias is kept (the robot may be moving now)


def test_brown_out_reset_is_reconfigured_at_once(caplog: pytest.LogCaptureFixture) -> None:
    clock, fake, src = stepped()
    run(clock, src, 1.0)
    fake.write_byte_data(0x68, 0x6B, 0x80)  # the chip resets itself (supply dip)
    with caplog.at_level(logging.WARNING):
        run(clock, src, 0.5)
    assert "brown-out" in caplog.text
    assert src.reinits == 1 and src.state == "degraded"  # a fault within the last second
    assert run(clock, src, 1.2) > 200 and src.state == "ok"


def test_robot_moving_during_calibration_is_reported(caplog: pytest.LogCaptureFixture) -> None:
    clock, fake, src = stepped()
    fake.set_motion_fn(
        lambda t: ((0.0, 0.0, 0.5 * math.sin(t / 1e8)), (0.0, 0.0, STANDARD_GRAVITY_M_S2))
    )
    with caplog.at_level(logging.WARNING):
        run(clock, src, 2.0)
    assert src.calibration is not None and not src.calibration.still
    assert src.calibration.windows == 3
    assert "moved during the gyro bias calibration" in caplog.text
    assert src.state == "degraded"


def test_data_ready_mode_streams_too() -> None:
    clock = ManualClock()
    fake = FakeMPU6050(clock=clock.now_ns)
    src = Mpu6050Source(Mpu6050(fake, clock=clock, use_fifo=False), bias_calibration_s=0.2)
    got = run(clock, src, 1.0)
    assert got > 140 and src.stats["missed_samples"] == 0


def test_open_imu_sim_uses_the_driver_on_the_fake() -> None:
    clock = ManualClock()
    src = open_imu(ImuSection(backend="sim", bias_calibration_s=0.2), clock=clock)
    assert isinstance(src, Mpu6050Source) and isinstance(src.driver.bus, FakeMPU6050)
    got = run(clock, src, 1.0)
    assert got > 100
    src.close()


def test_open_imu_reports_a_missing_bus() -> None:
    with pytest.raises(DeviceNotFoundError, match=r"/dev/i2c-250 does not exist.*modprobe i2c-dev"):
        open_imu(ImuSection(backend="mpu6050", i2c_bus=250))


def test_open_smbus_permission_names_the_group(monkeypatch: pytest.MonkeyPatch) -> None:
    def denied(bus: int) -> None:
        raise PermissionError(errno.EACCES, "Permission denied", f"/dev/i2c-{bus}")

    monkeypatch.setattr(smbus2, "SMBus", denied)
    with pytest.raises(DevicePermissionError, match=r"group 'i2c'.*usermod -aG i2c"):
        open_smbus(1)
