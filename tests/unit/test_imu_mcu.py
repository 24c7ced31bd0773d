"""The MCU-relayed IMU backend, fed by our own feeder (the fake chip's read_raw + an MCU clock)."""

from __future__ import annotations

import asyncio
import math
import threading

import numpy as np
import pytest

from robotd.angles import wrap_angle
from robotd.config.schema import ImuSection
from robotd.const import STANDARD_GRAVITY_M_S2
from robotd.sensors import open_imu
from robotd.sensors.clock import ManualClock
from robotd.sensors.imu import McuClockMapper, McuImuSource
from robotd.sim.fake_mpu6050 import FakeMPU6050


class Feeder:
    """A microcontroller: reads the chip at 200 Hz on its own µs clock, sends it over a link
    that adds 0.5-3 ms of delay; the host feeds what arrives into the source."""

    def __init__(self, clock: ManualClock, chip: FakeMPU6050, *, ppm: float = 40.0, seed: int = 0):
        self.clock, self.chip = clock, chip
        self.rng = np.random.default_rng(seed)
        self.mcu_t0_us = 4_294_000_000  # the uint32 µs counter wraps 1 s in
        self.host_t0 = clock.now_ns()
        self.scale = 1.0 + ppm * 1e-6  # the MCU crystal runs this much fast
        self.sent: list[tuple[int, int]] = []  # (true sample time ns, mcu µs)

    def mcu_us(self, host_ns: int) -> int:
        return (self.mcu_t0_us + round((host_ns - self.host_t0) / 1e3 * self.scale)) % (1 << 32)

    def run(self, source: McuImuSource, seconds: float, rate_hz: float = 200.0) -> None:
        period = 1.0 / rate_hz
        for _ in range(round(seconds * rate_hz)):
            self.clock.advance(period)
            t_sample = self.clock.now_ns()
            accel, gyro, temp = self.chip.read_raw()
            mcu_t = self.mcu_us(t_sample)
            self.sent.append((t_sample, mcu_t))
            rx = t_sample + round(self.rng.uniform(0.5e6, 3e6))  # serial + scheduling delay
            source.feed(mcu_t, gyro, accel, temp, rx_t_ns=rx)


def test_clock_mapper_tracks_offset_wrap_drift_and_reboot() -> None:
    rng = np.random.default_rng(1)
    mapper = McuClockMapper(tick_hz=1e6, wrap_bits=32)
    host0, mcu0 = 10_000_000_000, (1 << 32) - 2_000_000  # wraps 2 s in
    errors = []
    for i in range(2000):  # 10 s at 200 Hz, MCU 50 ppm slow
        host = host0 + i * 5_000_000
        mcu = (mcu0 + round(i * 5000 * (1 - 50e-6))) % (1 << 32)
        rx = host + round(rng.uniform(0.3e6, 2e6))
        errors.append(mapper.to_host_ns(mcu, rx) - host)
    late = np.abs(errors[500:])
    assert late.max() < 1_000_000  # within 1 ms of the true time despite up to 2 ms delay
    assert mapper.reboots == 0
    mapper.to_host_ns(1000, host0 + 20_000_000_000)  # the MCU restarted: its clock is back at 0
    assert mapper.reboots == 1


def test_feed_before_start_or_after_close_is_ignored() -> None:
    src = McuImuSource(bias_calibration_s=0.0)
    assert src.feed(0, (0, 0, 0), (0, 0, 8192)) == 0
    src.start()
    assert src.feed(0, (0, 0, 100), (0, 0, 8192), 0, rx_t_ns=1) == 1
    src.close()
    assert src.feed(5000, (0, 0, 100), (0, 0, 8192), 0, rx_t_ns=2) == 0


@pytest.mark.parametrize("z_sign", [-1, 1])
def test_relayed_heading_over_20_s_of_turning(z_sign: int) -> None:
    clock = ManualClock()
    chip = FakeMPU6050(seed=2, clock=clock.now_ns)
    chip.init_like_firmware()  # ±500 °/s, DLPF 3, 200 Hz, ±16 g, as the firmware sets it
    clock.advance(0.2)
    src = McuImuSource(gyro_range_dps=500, z_sign=z_sign, bias_calibration_s=1.0, clock=clock)
    src.start()
    feeder = Feeder(clock, chip)
    feeder.run(src, 1.2)  # still: the bias calibration
    assert src.calibration is not None and src.calibration.still
    src.drain()
    src.heading.set_offset_for(math.pi / 2)
    t_start = clock.now_ns()

    def omega(t_ns: int) -> float:
        return 1.5 * math.sin(2 * math.pi * 0.2 * (t_ns - t_start) / 1e9)

    def truth(t_ns: int) -> float:  # ∫ω dt of the CCW rotation
        f = 2 * math.pi * 0.2
        return 1.5 * (1 - math.cos(f * (t_ns - t_start) / 1e9)) / f

    # A CCW turn reads -z_sign * ω on the chip's z (z_sign = -1: chip z up).
    chip.set_motion_fn(
        lambda t: ((0.0, 0.0, -z_sign * omega(t)), (0.0, 0.0, STANDARD_GRAVITY_M_S2))
    )
    samples = []
    for _ in range(20):  # the consumer drains as it goes (the queue holds 2 s)
        feeder.run(src, 1.0)
        samples += src.drain()
    assert len(samples) == 4000 and src.dropped == 0
    errors = [wrap_angle(s.heading_rad - math.pi / 2 - truth(s.t_ns)) for s in samples]
    assert math.degrees(max(map(abs, errors))) < 1.0
    rates = [(s.rate_rad_s, omega(s.t_ns)) for s in samples]
    assert max(abs(a - b) for a, b in rates) < 0.02  # CCW positive whatever the z sign


async def test_samples_fed_from_another_thread_reach_the_loop_in_order() -> None:
    src = open_imu(ImuSection(backend="mcu", bias_calibration_s=0.0))
    assert isinstance(src, McuImuSource)
    src.start()
    await src.wait_ready(1.0)

    def link_reader() -> None:  # like a serial reader thread
        t0 = 5_000_000_000
        for i in range(50):
            src.feed(i * 5000, (0, 0, 655), (0, 0, 8192), 0, rx_t_ns=t0 + i * 5_000_000 + 800_000)

    thread = threading.Thread(target=link_reader, name="test-feeder")
    thread.start()
    got = [await src.get(2.0) for _ in range(50)]
    await asyncio.to_thread(thread.join)
    src.close()
    assert [g.t_ns for g in got] == sorted(g.t_ns for g in got)
    assert got[0].rate_rad_s == pytest.approx(
        math.radians(10.0), rel=1e-3
    )  # 655 counts at ±500 °/s
    assert src.stats["fed"] == 50 and src.stats["mcu_reboots"] == 0
