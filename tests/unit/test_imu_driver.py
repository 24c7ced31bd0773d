"""The MPU6050 driver against the fake chip: register writes, identity, reads, errors."""

from __future__ import annotations

import errno
import itertools
import logging
import math

import pytest

from robotd.const import STANDARD_GRAVITY_M_S2
from robotd.errors import HardwareError
from robotd.sensors.clock import ManualClock
from robotd.sensors.imu.mpu6050 import ChipResetError, I2cTransientError, Mpu6050
from robotd.sim.fake_mpu6050 import FakeMPU6050

# The datasheet start-up as (register, value), independent of the driver's constants.
EXPECTED_STARTUP = [
    (0x6B, 0x80),  # PWR_MGMT_1: DEVICE_RESET
    (0x68, 0x07),  # SIGNAL_PATH_RESET: gyro, accel, temp
    (0x6B, 0x01),  # PWR_MGMT_1: awake, CLKSEL = 1 (PLL on gyro X)
    (0x19, 0x04),  # SMPLRT_DIV: 1 kHz / (1 + 4) = 200 Hz
    (0x1A, 0x03),  # CONFIG: DLPF_CFG 3
    (0x1B, 0x08),  # GYRO_CONFIG: FS_SEL 1, ±500 °/s
    (0x1C, 0x18),  # ACCEL_CONFIG: AFS_SEL 3, ±16 g
    (0x38, 0x11),  # INT_ENABLE: FIFO_OFLOW_EN | DATA_RDY_EN
    (0x23, 0xF8),  # FIFO_EN: temp, gyro x/y/z, accel
    (0x6A, 0x44),  # USER_CTRL: FIFO_EN | FIFO_RESET
]


def make(clock: ManualClock | None = None, *, fake_kw=None, **driver_kw):
    clock = clock or ManualClock()
    fake = FakeMPU6050(seed=1, clock=clock.now_ns, **(fake_kw or {}))
    return clock, fake, Mpu6050(fake, clock=clock, **driver_kw)


def assert_datasheet_startup(fake: FakeMPU6050) -> None:
    """What a correct driver must have written; used on a deliberately broken driver too."""
    writes = [(w.reg, w.value) for w in fake.register_writes]
    assert writes == EXPECTED_STARTUP
    assert fake.violations == []


def test_startup_register_writes() -> None:
    _, fake, drv = make()
    drv.configure()
    assert_datasheet_startup(fake)
    assert fake.reg(0x6B) == 0x01 and fake.sample_rate_hz == pytest.approx(200.0)


def test_a_wrong_register_write_is_caught() -> None:
    class InternalOscillatorDriver(Mpu6050):
        """The classic mistake: wake with PWR_MGMT_1 = 0x00 (internal 8 MHz oscillator)."""

        def write_reg(self, reg: int, value: int) -> None:
            super().write_reg(reg, 0x00 if (reg, value) == (0x6B, 0x01) else value)

    clock = ManualClock()
    fake = FakeMPU6050(clock=clock.now_ns)
    drv = InternalOscillatorDriver(fake, clock=clock)
    with pytest.raises(HardwareError, match="did not keep its configuration"):
        drv.configure()  # its own read-back catches it on the chip...
    with pytest.raises(AssertionError):
        assert_datasheet_startup(fake)  # ...and so does the write history


@pytest.mark.parametrize(
    ("rate", "dlpf", "rng", "div", "gyro_config"),
    [
        (200, 3, 250, 4, 0x00),
        (500, 3, 1000, 1, 0x10),
        (1000, 2, 2000, 0, 0x18),
        (200, 0, 500, 39, 0x08),
    ],
)
def test_rate_dlpf_and_full_scale_from_config(rate, dlpf, rng, div, gyro_config) -> None:
    _, fake, drv = make(rate_hz=rate, dlpf_cfg=dlpf, gyro_range_dps=rng)
    drv.configure()
    assert fake.writes_to(0x19) == [div]
    assert fake.writes_to(0x1A) == [dlpf]
    assert fake.writes_to(0x1B) == [gyro_config]
    assert fake.sample_rate_hz == pytest.approx(rate)
    assert drv.rate_hz == pytest.approx(rate)


@pytest.mark.parametrize(("g", "accel_config", "lsb_per_g"), [(2, 0x00, 16384), (16, 0x18, 2048)])
def test_accel_full_scale_from_config(g, accel_config, lsb_per_g) -> None:
    clock, fake, drv = make(accel_range_g=g)
    drv.configure()
    assert fake.writes_to(0x1C) == [accel_config]
    assert drv.accel_range_g == g
    fake.set_motion(accel_m_s2=(0.0, 0.0, STANDARD_GRAVITY_M_S2))
    clock.advance(0.05)
    # Within the seeded chip's offset and scale error; a wrong scale would be x2 to x8 off.
    assert drv.poll()[-1].accel_m_s2[2] == pytest.approx(STANDARD_GRAVITY_M_S2, abs=0.5)
    with pytest.raises(ValueError, match="must be one of 2, 4, 8, 16"):
        Mpu6050(fake, clock=clock, accel_range_g=3)


def test_config_is_read_modify_write() -> None:
    class ChipWithExtSync(FakeMPU6050):
        """A board that strapped FSYNC: EXT_SYNC_SET = 1 survives the reset (for the test)."""

        def _power_on_reset(self) -> None:
            super()._power_on_reset()
            self._regs[0x1A] = 0x08

    clock = ManualClock()
    fake = ChipWithExtSync(clock=clock.now_ns)
    Mpu6050(fake, clock=clock, dlpf_cfg=3).configure()
    assert fake.writes_to(0x1A) == [0x0B]  # EXT_SYNC bits kept, DLPF bits set
    reads = list(fake.register_reads)
    assert (0x1A, 1) in reads


def test_data_ready_mode_writes() -> None:
    _, fake, drv = make(use_fifo=False)
    drv.configure()
    assert fake.writes_to(0x38) == [0x01]
    assert fake.writes_to(0x23) == [] and fake.writes_to(0x6A) == []


def test_clone_who_am_i_warns_but_works(caplog: pytest.LogCaptureFixture) -> None:
    _, _fake, drv = make(fake_kw={"who_am_i": 0x98})
    with caplog.at_level(logging.WARNING):
        drv.configure()
    assert "0x98" in caplog.text
    assert drv.who_am_i == 0x98


def test_unknown_chip_says_check_your_wiring() -> None:
    _, _, drv = make(fake_kw={"who_am_i": 0x12})
    with pytest.raises(HardwareError, match=r"0x12.*check your wiring and imu.address"):
        drv.configure()


def test_wrong_address_fails_after_retries() -> None:
    _, _fake, drv = make(address=0x69)
    with pytest.raises(I2cTransientError, match="check the wiring"):
        drv.configure()
    assert drv.stats.i2c_errors == 4 and drv.stats.i2c_failed == 1
    assert drv.stats.errno_counts == {errno.EREMOTEIO: 4}


def test_transient_errors_are_retried_and_counted() -> None:
    _, fake, drv = make()
    fake.inject_errors(3)
    drv.configure()
    assert drv.stats.i2c_errors == 3 and drv.stats.i2c_retried_ok == 1
    assert_datasheet_startup(fake)


def test_other_os_errors_are_not_retried() -> None:
    _, fake, drv = make()
    fake.inject_errors(1, err=errno.EBADF)
    with pytest.raises(HardwareError, match=r"WHO_AM_I|0x75") as info:
        drv.configure()
    assert not isinstance(info.value, I2cTransientError)
    assert isinstance(info.value.__cause__, OSError)


def test_fifo_poll_delivers_evenly_stamped_scaled_samples() -> None:
    clock, fake, drv = make(fake_kw={"gyro_bias_dps": (0.0, 0.0, 0.0)})
    drv.configure()
    fake.set_motion(gyro_rad_s=(0.0, 0.0, 1.5))
    out = []
    for _ in range(20):
        clock.advance(0.005)
        out += drv.poll()
    assert 18 <= len(out) <= 20
    steps = {b.t_ns - a.t_ns for a, b in itertools.pairwise(out)}
    assert all(abs(s - 5_000_000) < 50_000 for s in steps)
    assert out[-1].t_ns < clock.now_ns()
    gz = [r.gyro_rad_s[2] for r in out[2:]]
    assert sum(gz) / len(gz) == pytest.approx(1.5, abs=0.01)
    assert out[-1].accel_m_s2[2] == pytest.approx(STANDARD_GRAVITY_M_S2, abs=0.5)
    assert out[-1].temp_c == pytest.approx(25.0, abs=0.1)


def test_timestamps_remove_the_dlpf_delay() -> None:
    clock, fake, drv = make(fake_kw={"gyro_bias_dps": (0, 0, 0), "gyro_noise_dps_rt_hz": 0.0})
    drv.configure()
    t_step = clock.now_ns() + 200_000_000
    fake.set_motion_fn(
        lambda t: ((0.0, 0.0, 1.0 if t >= t_step else 0.0), (0.0, 0.0, STANDARD_GRAVITY_M_S2))
    )
    out = []
    for _ in range(80):
        clock.advance(0.005)
        out += drv.poll()
    first_on = next(r for r in out if r.gyro_rad_s[2] > 0.5)
    assert abs(first_on.t_ns - t_step) <= 5_000_000  # within one sample period


def test_fifo_overflow_is_detected_and_recovered() -> None:
    clock, fake, drv = make()
    drv.configure()
    clock.advance(0.02)
    assert drv.poll()
    clock.advance(1.0)  # nobody polled: 200 frames do not fit the 1024-byte FIFO
    assert drv.poll() == []
    assert drv.stats.fifo_overflows == 1
    assert fake.writes_to(0x6A)[-1] == 0x44  # FIFO reset
    clock.advance(0.02)
    again = drv.poll()
    assert len(again) in (3, 4, 5)
    # aligned frames again
    assert all(abs(r.accel_m_s2[2] - STANDARD_GRAVITY_M_S2) < 0.5 for r in again)


def test_error_in_fifo_read_resyncs() -> None:
    clock, fake, drv = make()
    drv.configure()
    clock.advance(0.02)
    drv.poll()
    clock.advance(0.02)
    fake.inject_errors(2)  # the INT_STATUS read fails twice, the third attempt works
    good = drv.poll()
    assert good and drv.stats.i2c_errors == 2 and drv.stats.i2c_retried_ok == 1
    clock.advance(0.02)
    fake.inject_errors(4, register=0x74)  # a FIFO data read fails all its attempts
    with pytest.raises(I2cTransientError):
        drv.poll()
    clock.advance(0.02)
    assert drv.poll() == []  # the first poll after a failure resets the FIFO
    assert drv.stats.fifo_resyncs == 1
    clock.advance(0.02)
    assert all(abs(r.accel_m_s2[2] - STANDARD_GRAVITY_M_S2) < 0.5 for r in drv.poll())


def test_data_ready_poll_and_missed_samples() -> None:
    clock, _fake, drv = make(use_fifo=False)
    drv.configure()
    got = []
    for _ in range(40):
        clock.advance(0.0025)  # half a period
        got += drv.poll()
    assert 19 <= len(got) <= 21
    assert drv.stats.missed_samples == 0
    clock.advance(0.0151)  # three periods late
    assert len(drv.poll()) == 1
    assert drv.stats.missed_samples == 2


def test_chip_reset_is_detected() -> None:
    clock, fake, drv = make()
    drv.configure()
    clock.advance(0.02)
    drv.poll()
    fake.vanish()
    fake.reappear(power_cycled=True)  # a brown-out: registers back to reset, asleep
    with pytest.raises(ChipResetError, match="PWR_MGMT_1 0x40"):
        for _ in range(30):
            clock.advance(0.005)
            drv.poll()


def test_burst_read_and_temperature() -> None:
    clock, fake, drv = make(fake_kw={"temperature_c": 31.0})
    drv.configure()
    fake.set_motion(gyro_rad_s=(0.1, -0.2, 0.3))
    clock.advance(0.01)
    r = drv.read_burst()
    assert r.gyro_rad_s[1] == pytest.approx(
        -0.2 + math.radians(fake.true_gyro_bias_dps[1]), abs=0.01
    )
    assert drv.temperature_c() == pytest.approx(31.0, abs=0.01)


def test_close_puts_the_chip_to_sleep_and_is_idempotent() -> None:
    _, fake, drv = make()
    drv.configure()
    drv.close()
    drv.close()
    assert fake.writes_to(0x6B)[-1] == 0x41 and fake.closed
