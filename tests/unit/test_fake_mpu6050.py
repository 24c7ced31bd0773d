"""The fake MPU6050 behaves like the chip's register map says (independently of our driver)."""

from __future__ import annotations

import errno
import math

import numpy as np
import pytest

from robotd.const import STANDARD_GRAVITY_M_S2
from robotd.sensors.clock import ManualClock
from robotd.sim.fake_mpu6050 import FakeMPU6050

ADDR = 0x68


def quiet_fake(clock: ManualClock, **kw) -> FakeMPU6050:
    """No noise, no bias, no drift: counts are exact."""
    args = dict(
        clock=clock.now_ns,
        gyro_bias_dps=(0.0, 0.0, 0.0),
        gyro_noise_dps_rt_hz=0.0,
        bias_walk_dps_rt_s=0.0,
        accel_noise_g_rt_hz=0.0,
        accel_bias_g=(0.0, 0.0, 0.0),
        pll_osc_error=0.0,
        internal_osc_error=0.0,
    )
    args.update(kw)
    return FakeMPU6050(**args)


def wake(fake: FakeMPU6050, clock: ManualClock, *, div=4, dlpf=3, fs=0, afs=0) -> None:
    """The datasheet start-up, written by hand (not through our driver)."""
    fake.write_byte_data(ADDR, 0x6B, 0x80)
    clock.advance(0.1)
    fake.write_byte_data(ADDR, 0x6B, 0x01)
    fake.write_byte_data(ADDR, 0x19, div)
    fake.write_byte_data(ADDR, 0x1A, dlpf)
    fake.write_byte_data(ADDR, 0x1B, fs << 3)
    fake.write_byte_data(ADDR, 0x1C, afs << 3)


def burst(fake: FakeMPU6050) -> list[int]:
    data = fake.read_i2c_block_data(ADDR, 0x3B, 14)
    words = [(data[i] << 8) | data[i + 1] for i in range(0, 14, 2)]
    return [w - 0x10000 if w & 0x8000 else w for w in words]


def test_reset_values_and_who_am_i() -> None:
    clock = ManualClock()
    fake = FakeMPU6050(clock=clock.now_ns)
    assert fake.read_byte_data(ADDR, 0x75) == 0x68
    assert fake.read_byte_data(ADDR, 0x6B) == 0x40  # asleep after power-on
    assert all(fake.read_byte_data(ADDR, r) == 0 for r in (0x19, 0x1A, 0x1B, 0x1C, 0x6A))
    assert FakeMPU6050(who_am_i=0x98, clock=clock.now_ns).read_byte_data(ADDR, 0x75) == 0x98


def test_asleep_chip_produces_no_samples() -> None:
    clock = ManualClock()
    fake = quiet_fake(clock)
    fake.set_motion(gyro_rad_s=(0, 0, 1.0))
    clock.advance(1.0)
    assert burst(fake) == [0] * 7
    assert fake.samples_generated == 0


@pytest.mark.parametrize(
    ("div", "dlpf", "rate"), [(4, 3, 200.0), (0, 3, 1000.0), (39, 0, 200.0), (7, 0, 1000.0)]
)
def test_sample_rate_follows_smplrt_div_and_dlpf(div: int, dlpf: int, rate: float) -> None:
    clock = ManualClock()
    fake = quiet_fake(clock)
    wake(fake, clock, div=div, dlpf=dlpf)
    assert fake.sample_rate_hz == pytest.approx(rate)
    n0 = fake.samples_generated
    clock.advance(0.1)
    fake.read_byte_data(ADDR, 0x3A)
    assert fake.samples_generated - n0 == pytest.approx(rate * 0.1, abs=1)


def test_internal_oscillator_runs_off_nominal() -> None:
    clock = ManualClock()
    fake = FakeMPU6050(clock=clock.now_ns, internal_osc_error=0.03)
    fake.write_byte_data(ADDR, 0x6B, 0x00)  # wake on the internal oscillator
    fake.write_byte_data(ADDR, 0x19, 9)  # 100 Hz nominal
    fake.write_byte_data(ADDR, 0x1A, 3)
    n0 = fake.samples_generated
    for _ in range(100):
        clock.advance(0.1)
        fake.read_byte_data(ADDR, 0x3A)
    assert fake.samples_generated - n0 == pytest.approx(1030, abs=2)


@pytest.mark.parametrize(("fs", "lsb"), [(0, 131.0), (1, 65.5), (2, 32.8), (3, 16.4)])
def test_gyro_full_scale(fs: int, lsb: float) -> None:
    clock = ManualClock()
    fake = quiet_fake(clock)
    wake(fake, clock, fs=fs)
    fake.set_motion(gyro_rad_s=(math.radians(10), math.radians(-20), math.radians(100)))
    clock.advance(0.02)
    _, _, _, _, gx, gy, gz = burst(fake)
    assert (gx, gy, gz) == (round(10 * lsb), round(-20 * lsb), round(100 * lsb))


def test_saturation_at_full_scale() -> None:
    clock = ManualClock()
    fake = quiet_fake(clock)
    wake(fake, clock, fs=0)  # ±250 °/s
    fake.set_motion(gyro_rad_s=(0, 0, math.radians(400)))
    clock.advance(0.02)
    assert burst(fake)[6] == 32767


def test_accel_and_temperature() -> None:
    clock = ManualClock()
    fake = quiet_fake(clock, temperature_c=30.0)
    wake(fake, clock, afs=1)  # ±4 g: 8192 LSB/g
    clock.advance(0.02)
    ax, ay, az, temp, *_ = burst(fake)
    assert (ax, ay, az) == (0, 0, 8192)  # at rest, z up: +1 g
    assert temp / 340.0 + 36.53 == pytest.approx(30.0, abs=0.01)


def test_data_ready_needs_enable_and_clears_on_read() -> None:
    clock = ManualClock()
    fake = quiet_fake(clock)
    wake(fake, clock)
    clock.advance(0.02)
    assert fake.read_byte_data(ADDR, 0x3A) & 0x01 == 0  # DATA_RDY_EN not set
    fake.write_byte_data(ADDR, 0x38, 0x01)
    clock.advance(0.006)
    assert fake.read_byte_data(ADDR, 0x3A) & 0x01
    assert fake.read_byte_data(ADDR, 0x3A) & 0x01 == 0  # cleared by the read


def test_fifo_frames_in_register_order_and_overflow() -> None:
    clock = ManualClock()
    fake = quiet_fake(clock)
    wake(fake, clock)
    fake.set_motion(gyro_rad_s=(0, 0, math.radians(50)))
    fake.write_byte_data(ADDR, 0x38, 0x10)  # FIFO_OFLOW_EN
    fake.write_byte_data(ADDR, 0x23, 0xF8)  # temp, gyro xyz, accel
    fake.write_byte_data(ADDR, 0x6A, 0x44)  # FIFO_EN + FIFO_RESET
    clock.advance(0.0101)  # two samples at 200 Hz
    hi, lo = fake.read_i2c_block_data(ADDR, 0x72, 2)
    assert (hi << 8 | lo) == 28
    frames = fake.read_i2c_block_data(ADDR, 0x74, 28)
    gz = (frames[12] << 8) | frames[13]
    assert gz == round(50 * 131.0)
    assert frames[14 + 4 : 14 + 6] == [0x40, 0x00]  # accel z = 16384 = 1 g
    assert fake.fifo_bytes == 0
    clock.advance(1.0)  # 200 frames = 2800 bytes > 1024
    assert fake.read_byte_data(ADDR, 0x3A) & 0x10  # FIFO_OFLOW_INT
    assert fake.fifo_bytes == 1024
    fake.write_byte_data(ADDR, 0x6A, 0x44)
    assert fake.fifo_bytes == 0
    assert fake.reg(0x6A) == 0x40  # FIFO_RESET self-clears


def test_fifo_empty_read_is_a_violation() -> None:
    clock = ManualClock()
    fake = quiet_fake(clock)
    wake(fake, clock)
    fake.read_i2c_block_data(ADDR, 0x74, 2)
    assert any("FIFO_R_W while the FIFO was empty" in v for v in fake.violations)


def test_burst_is_one_instant_but_byte_reads_tear() -> None:
    clock = ManualClock()
    fake = quiet_fake(clock)
    wake(fake, clock, fs=0)
    fake.set_motion(gyro_rad_s=(0, 0, math.radians(255 / 131.0)))  # gyro z = 0x00FF
    clock.advance(0.006)
    assert burst(fake)[6] == 0x00FF
    hi = fake.read_byte_data(ADDR, 0x47)
    fake.set_motion(gyro_rad_s=(0, 0, math.radians(256 / 131.0)))  # gyro z = 0x0100
    clock.advance(0.005)
    lo = fake.read_byte_data(ADDR, 0x48)
    assert (hi << 8 | lo) not in (0x00FF, 0x0100)  # a torn read, as on the chip
    assert burst(fake)[6] == 0x0100


def test_noise_bias_and_drift() -> None:
    clock = ManualClock()
    fake = FakeMPU6050(seed=3, clock=clock.now_ns, gyro_bias_dps=(1.0, -2.0, 0.5))
    wake(fake, clock, fs=0)
    z = []
    for _ in range(400):
        clock.advance(0.005)
        z.append(burst(fake)[6] / 131.0)
    expected_sigma = 0.005 * math.sqrt(42.0 * math.pi / 2)
    assert np.mean(z) == pytest.approx(0.5, abs=0.02)
    assert np.std(z) == pytest.approx(expected_sigma, rel=0.25)
    before = fake.true_gyro_bias_dps.copy()
    fake.set_temperature(45.0)  # +20 °C at 0.02 °/s/°C
    assert fake.true_gyro_bias_dps - before == pytest.approx([0.4, 0.4, 0.4], abs=0.01)


def test_bias_random_walk_moves_the_bias() -> None:
    clock = ManualClock()
    fake = FakeMPU6050(seed=5, clock=clock.now_ns, bias_walk_dps_rt_s=0.05)
    wake(fake, clock)
    start = fake.true_gyro_bias_dps.copy()
    clock.advance(100.0)
    fake.read_byte_data(ADDR, 0x3A)
    assert np.abs(fake.true_gyro_bias_dps - start).max() > 0.05


def test_injected_errors_vanish_and_wrong_address() -> None:
    clock = ManualClock()
    fake = FakeMPU6050(clock=clock.now_ns)
    fake.inject_errors(2)
    for _ in range(2):
        with pytest.raises(OSError) as e:
            fake.read_byte_data(ADDR, 0x75)
        assert e.value.errno == errno.EREMOTEIO
    assert fake.read_byte_data(ADDR, 0x75) == 0x68
    with pytest.raises(OSError):
        fake.read_byte_data(0x69, 0x75)  # nobody at 0x69
    fake.vanish()
    with pytest.raises(OSError):
        fake.read_raw()
    wake_ok = FakeMPU6050(clock=clock.now_ns)
    assert wake_ok.errors_raised == 0
    fake.reappear(power_cycled=True)
    assert fake.read_byte_data(ADDR, 0x6B) == 0x40
    assert fake.errors_raised == 4


def test_error_rate_is_seeded_and_roughly_right() -> None:
    clock = ManualClock()
    fake = FakeMPU6050(seed=1, clock=clock.now_ns)
    fake.set_error_rate(0.2)
    fails = 0
    for _ in range(2000):
        try:
            fake.read_byte_data(ADDR, 0x75)
        except OSError:
            fails += 1
    assert 300 < fails < 500


def test_access_during_reset_nacks() -> None:
    clock = ManualClock()
    fake = FakeMPU6050(clock=clock.now_ns, reset_busy_s=0.03)
    fake.write_byte_data(ADDR, 0x6B, 0x80)
    with pytest.raises(OSError):
        fake.read_byte_data(ADDR, 0x75)
    clock.advance(0.05)
    assert fake.read_byte_data(ADDR, 0x75) == 0x68


def test_write_history_and_violations() -> None:
    clock = ManualClock()
    fake = FakeMPU6050(clock=clock.now_ns)
    fake.write_byte_data(ADDR, 0x1B, 0x08)
    fake.write_byte_data(ADDR, 0x75, 0x00)  # read-only
    fake.write_byte_data(ADDR, 0x1B, 0x09)  # reserved bit 0
    fake.write_i2c_block_data(ADDR, 0x19, [4, 3])
    assert fake.writes_to(0x1B) == [0x08, 0x09]
    assert [(w.reg, w.value) for w in fake.register_writes][-2:] == [(0x19, 4), (0x1A, 3)]
    assert len(fake.violations) == 2
    assert fake.read_byte_data(ADDR, 0x75) == 0x68  # the read-only write was ignored


def test_read_raw_matches_burst_and_firmware_init() -> None:
    clock = ManualClock()
    fake = quiet_fake(clock)
    fake.init_like_firmware(fs_sel=1, dlpf_cfg=3, smplrt_div=4)
    assert fake.sample_rate_hz == pytest.approx(200.0)
    fake.set_motion(gyro_rad_s=(0, 0, math.radians(10)))
    clock.advance(0.01)
    accel, gyro, temp = fake.read_raw()
    assert gyro == (0, 0, round(10 * 65.5))
    assert accel == (0, 0, 2048)  # ±16 g, as firmware_iface/firmware/src/imu_avr.c sets it
    assert [*accel, temp, *gyro] == burst(fake)


def test_motion_fn_is_sampled_with_the_dlpf_delay() -> None:
    clock = ManualClock()
    fake = quiet_fake(clock)
    wake(fake, clock, fs=0)
    seen: list[int] = []

    def motion(t_ns: int):
        seen.append(t_ns)
        return (0.0, 0.0, 0.0), (0.0, 0.0, STANDARD_GRAVITY_M_S2)

    fake.set_motion_fn(motion)
    t_before = clock.now_ns()
    clock.advance(0.0051)
    fake.read_byte_data(ADDR, 0x3A)
    assert len(seen) == 1
    assert seen[0] == pytest.approx(t_before + 5_000_000 - 4_800_000, abs=1000)
