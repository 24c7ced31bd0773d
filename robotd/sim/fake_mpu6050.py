"""A register-level fake MPU6050 behind the smbus2 ``SMBus`` methods the driver uses.

It is a model of the chip, not of our driver: the register addresses and bit fields below
are written from the InvenSense register map (RM-MPU-6000A-00 rev 4.2) independently of
``robotd.sensors.imu.mpu6050_regs``, so a wrong address or bit in the driver shows up as a
chip that does not do what the driver expected, and as an entry in :attr:`register_writes`
that a test can assert on (gpiozero ``MockPin`` style history: a fake is a faithful,
scriptable model of the hardware).

What it models:
- reset values (all 0 except PWR_MGMT_1 = 0x40, asleep; WHO_AM_I configurable, clones answer
  0x98/0x72/0x70), DEVICE_RESET with a busy time during which the chip NACKs (errno 121),
  SIGNAL_PATH_RESET, the SLEEP bit, CLKSEL (internal oscillator off by a few % versus the
  PLL; 7 = stopped), TEMP_DIS;
- sample timing: gyro output 8 kHz with DLPF_CFG 0/7 else 1 kHz, divided by 1 + SMPLRT_DIV;
  the DLPF as its datasheet group delay and as the bandwidth of the white noise;
- FS_SEL / AFS_SEL scale, int16 saturation, noise, per-axis bias, bias random walk and a
  bias temperature coefficient, the temperature sensor;
- data registers updated between bus transactions (a 14-byte burst is one instant; byte-wise
  reads can mix samples, as on the chip), INT_STATUS (DATA_RDY, FIFO_OFLOW; cleared on read),
  the 1024-byte FIFO in register order with overflow dropping the oldest bytes;
- injected I2C errors: bursts of OSError(121), a random error rate, a vanished device, a
  wrong address.

What it does NOT model: the DLPF's frequency response beyond its delay, self-test, the
auxiliary I2C master, motion interrupts, cycle mode, accelerometer-derived clocks, bus timing.
"""

from __future__ import annotations

import collections
import errno
import math
import os
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from robotd.const import STANDARD_GRAVITY_M_S2

# Registers (datasheet names).
SMPLRT_DIV, CONFIG, GYRO_CONFIG, ACCEL_CONFIG = 0x19, 0x1A, 0x1B, 0x1C
FIFO_EN, INT_PIN_CFG, INT_ENABLE, INT_STATUS = 0x23, 0x37, 0x38, 0x3A
ACCEL_XOUT_H, TEMP_OUT_H, GYRO_XOUT_H = 0x3B, 0x41, 0x43
SIGNAL_PATH_RESET, USER_CTRL, PWR_MGMT_1, PWR_MGMT_2 = 0x68, 0x6A, 0x6B, 0x6C
FIFO_COUNTH, FIFO_COUNTL, FIFO_R_W, WHO_AM_I = 0x72, 0x73, 0x74, 0x75

# Writable registers and the bits that are not reserved.
_WRITABLE: dict[int, int] = {
    SMPLRT_DIV: 0xFF, CONFIG: 0x3F, GYRO_CONFIG: 0xF8, ACCEL_CONFIG: 0xF8, FIFO_EN: 0xFF,
    INT_PIN_CFG: 0xFE, INT_ENABLE: 0x59, SIGNAL_PATH_RESET: 0x07, USER_CTRL: 0x77,
    PWR_MGMT_1: 0xEF, PWR_MGMT_2: 0xFF, FIFO_R_W: 0xFF,
    **{r: 0xFF for r in range(0x0D, 0x11)},  # self-test trim (R/W, not modelled)
    **{r: 0xFF for r in range(0x24, 0x37)},  # I2C master (not modelled)
    **{r: 0xFF for r in range(0x63, 0x68)},
}  # fmt: skip
FIFO_SIZE = 1024
GYRO_LSB_PER_DPS = (131.0, 65.5, 32.8, 16.4)  # FS_SEL 0..3
ACCEL_LSB_PER_G = (16384.0, 8192.0, 4096.0, 2048.0)  # AFS_SEL 0..3
# DLPF_CFG 0..6: gyro bandwidth (Hz) and delay (s), accel bandwidth (Hz).
GYRO_BW_HZ = (256.0, 188.0, 98.0, 42.0, 20.0, 10.0, 5.0, 256.0)
GYRO_DELAY_S = (0.00098, 0.0019, 0.0028, 0.0048, 0.0083, 0.0134, 0.0186, 0.00098)
ACCEL_BW_HZ = (260.0, 184.0, 94.0, 44.0, 21.0, 10.0, 5.0, 260.0)
_MAX_CATCHUP = 200  # samples generated after a long gap; older ones could only overflow the FIFO
_NOISE_BLOCK = 1024


@dataclass(frozen=True)
class RegisterWrite:
    """One byte the chip received: when (ns on its clock), which register, what value."""

    t_ns: int
    reg: int
    value: int


Motion = tuple[Sequence[float], Sequence[float]]


@dataclass(frozen=True)
class ChipModel:
    """The analog side (datasheet typicals); any field can be passed to :class:`FakeMPU6050`."""

    bias_max_dps: float = 3.0  # initial zero-rate offset drawn within ± this (spec: ±20 °/s)
    gyro_noise_dps_rt_hz: float = 0.005  # rate noise spectral density
    bias_walk_dps_rt_s: float = 0.0006  # bias random walk (bias instability ~ 20 °/h)
    bias_tempco_dps_per_c: float = 0.02
    gyro_scale_error: float = 0.0
    accel_noise_g_rt_hz: float = 0.0004
    accel_bias_g: tuple[float, float, float] = (0.01, -0.02, 0.03)
    internal_osc_error: float = 0.03  # sample clock error, CLKSEL = 0 (spec: -5..+5 % at 25 °C)
    pll_osc_error: float = 0.002  # with a gyro PLL reference (spec: -1..+1 %)


class FakeMPU6050:
    """An MPU6050 on an I2C bus, driven by :meth:`set_motion` (chip axes, SI units).

    ``clock`` returns ns (share a ``ManualClock.now_ns`` with the driver for simulated time).
    The gyro bias defaults to a seeded value within ±``bias_max_dps`` per axis; the other
    keywords are :class:`ChipModel` fields (noise, drift, oscillator errors).
    """

    def __init__(
        self,
        seed: int = 0,
        *,
        address: int = 0x68,
        who_am_i: int = 0x68,
        clock: Callable[[], int] = time.monotonic_ns,
        gyro_bias_dps: Sequence[float] | None = None,
        temperature_c: float = 25.0,
        reset_busy_s: float = 0.03,
        **model: Any,
    ) -> None:
        self.model = ChipModel(**model)  # TypeError names an unknown keyword
        self.address, self.who_am_i, self.reset_busy_s = address, who_am_i, reset_busy_s
        self._clock = clock
        self._rng = np.random.default_rng(seed)
        self._err_rng = np.random.default_rng(seed + 7919)
        bias_max = self.model.bias_max_dps
        initial = (
            self._rng.uniform(-bias_max, bias_max, 3) if gyro_bias_dps is None else gyro_bias_dps
        )
        self.gyro_bias_dps = np.asarray(initial, dtype=np.float64)
        self.temperature_c = self._temp_ref_c = temperature_c
        self._lock = threading.RLock()
        self._motion_fn: Callable[[int], Motion] | None = None
        self._gyro_rad_s = np.zeros(3)
        self._accel_m_s2 = np.array([0.0, 0.0, STANDARD_GRAVITY_M_S2])
        self._bias_walk = np.zeros(3)
        self._noise = np.empty((0, 9))
        self._noise_i = 0
        # History and fault state.
        self.register_writes: list[RegisterWrite] = []
        # (start register, length) of the latest reads; bounded, the daemon runs for hours.
        self.register_reads: collections.deque[tuple[int, int]] = collections.deque(maxlen=4096)
        self.violations: list[str] = []
        self.transactions = 0
        self.samples_generated = 0
        self.errors_raised = 0
        self._inject: list[tuple[int, int | None]] = []  # (errno, only at this register)
        self._error_rate = 0.0
        self._error_errno = errno.EREMOTEIO
        self._vanished = False
        self.closed = False
        self._power_on_reset()

    # --- physics and faults (the test's side) ---------------------------------------------
    def set_motion(
        self,
        gyro_rad_s: Sequence[float] = (0.0, 0.0, 0.0),
        accel_m_s2: Sequence[float] = (0.0, 0.0, STANDARD_GRAVITY_M_S2),
    ) -> None:
        """The true angular rate (rad/s) and specific force (m/s², gravity included) now."""
        with self._lock:
            self._advance()  # samples up to now saw the old motion
            self._motion_fn = None
            self._gyro_rad_s = np.asarray(gyro_rad_s, dtype=np.float64)
            self._accel_m_s2 = np.asarray(accel_m_s2, dtype=np.float64)

    def set_motion_fn(self, fn: Callable[[int], Motion] | None) -> None:
        """Motion as a function of chip time (ns) -> (gyro rad/s, accel m/s²): exact sampling."""
        with self._lock:
            self._advance()
            self._motion_fn = fn

    def set_temperature(self, celsius: float) -> None:
        """Die temperature; the gyro bias follows with ``bias_tempco_dps_per_c``."""
        with self._lock:
            self._advance()
            self.temperature_c = celsius

    def inject_errors(
        self, count: int, err: int = errno.EREMOTEIO, *, register: int | None = None
    ) -> None:
        """The next ``count`` transactions (touching ``register``, if given) fail with ``err``."""
        with self._lock:
            self._inject.extend([(err, register)] * count)

    def set_error_rate(self, probability: float, err: int = errno.EREMOTEIO) -> None:
        """Each transaction fails with this probability (motor noise on the bus)."""
        self._error_rate, self._error_errno = probability, err

    def vanish(self) -> None:
        """The chip drops off the bus (a loose wire): every transaction NACKs until reappear()."""
        self._vanished = True

    def reappear(self, power_cycled: bool = True) -> None:
        """Back on the bus; after a power cycle it is in its reset state (asleep)."""
        with self._lock:
            self._vanished = False
            if power_cycled:
                self._power_on_reset()

    # --- assertions helpers ---------------------------------------------------------------
    def writes_to(self, reg: int) -> list[int]:
        """Every value written to ``reg``, in order."""
        return [w.value for w in self.register_writes if w.reg == reg]

    def reg(self, reg: int) -> int:
        """A register's current value, read without side effects (no FIFO pop, no clear)."""
        with self._lock:
            self._advance()
            return self._regs[reg]

    @property
    def fifo_bytes(self) -> int:
        """Bytes now in the FIFO."""
        with self._lock:
            self._advance()
            return len(self._fifo)

    @property
    def sample_rate_hz(self) -> float:
        """The chip's nominal sample rate from SMPLRT_DIV and DLPF_CFG."""
        return self._base_rate_hz() / (1 + self._regs[SMPLRT_DIV])

    @property
    def true_gyro_bias_dps(self) -> np.ndarray:
        """The gyro bias right now (initial + walk + temperature), deg/s, chip axes."""
        return (
            self.gyro_bias_dps
            + self._bias_walk
            + self.model.bias_tempco_dps_per_c * (self.temperature_c - self._temp_ref_c)
        )

    def read_raw(self) -> tuple[tuple[int, int, int], tuple[int, int, int], int]:
        """What a microcontroller's 14-byte burst would read now: (accel, gyro, temp) counts.

        For the simulated MCU's relaying; fails like a bus transaction (vanished, injected).
        """
        data = self.read_i2c_block_data(self.address, ACCEL_XOUT_H, 14)
        v = [_s16(data[i], data[i + 1]) for i in range(0, 14, 2)]
        return (v[0], v[1], v[2]), (v[4], v[5], v[6]), v[3]

    def init_like_firmware(
        self, fs_sel: int = 1, dlpf_cfg: int = 3, smplrt_div: int = 4, afs_sel: int = 3
    ) -> None:
        """The register writes a microcontroller firmware does at boot (for the sim MCU).

        Defaults match our driver and firmware_iface/firmware/src/imu_avr.c: ±500 °/s,
        DLPF 42 Hz, 200 Hz, ±16 g.
        """
        self.write_byte_data(self.address, PWR_MGMT_1, 0x80)
        self._reset_until_ns = 0  # firmware waits out the reset
        self.write_byte_data(self.address, PWR_MGMT_1, 0x01)
        self.write_byte_data(self.address, SMPLRT_DIV, smplrt_div)
        self.write_byte_data(self.address, CONFIG, dlpf_cfg & 0x07)
        self.write_byte_data(self.address, GYRO_CONFIG, (fs_sel & 3) << 3)
        self.write_byte_data(self.address, ACCEL_CONFIG, (afs_sel & 3) << 3)

    # --- smbus2.SMBus surface ---------------------------------------------------------------
    def read_byte_data(self, i2c_addr: int, register: int, force: bool | None = None) -> int:
        """One register (SMBus read byte data)."""
        with self._lock:
            self._begin(i2c_addr, register)
            self.register_reads.append((register, 1))
            return self._read(register)

    def write_byte_data(
        self, i2c_addr: int, register: int, value: int, force: bool | None = None
    ) -> None:
        """One register (SMBus write byte data)."""
        with self._lock:
            self._begin(i2c_addr, register)
            self._write(register, value & 0xFF)

    def read_i2c_block_data(
        self, i2c_addr: int, register: int, length: int, force: bool | None = None
    ) -> list[int]:
        """``length`` bytes from ``register`` on (auto-increment; FIFO_R_W does not move)."""
        if length > 32:
            raise ValueError("Desired block length over 32 bytes")  # as smbus2
        with self._lock:
            self._begin(i2c_addr, register)
            self.register_reads.append((register, length))
            out = []
            reg = register
            for _ in range(length):
                out.append(self._read(reg, in_burst=True))
                if reg != FIFO_R_W:
                    reg = (reg + 1) & 0xFF
            return out

    def write_i2c_block_data(
        self, i2c_addr: int, register: int, data: Sequence[int], force: bool | None = None
    ) -> None:
        """Bytes to consecutive registers from ``register``."""
        if len(data) > 32:
            raise ValueError("Data length cannot exceed 32 bytes")
        with self._lock:
            self._begin(i2c_addr, register)
            for i, value in enumerate(data):
                self._write(register if register == FIFO_R_W else register + i, value & 0xFF)

    def close(self) -> None:
        """Release the (fake) bus; idempotent."""
        self.closed = True

    def __enter__(self) -> FakeMPU6050:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # --- the chip ---------------------------------------------------------------------------
    def _power_on_reset(self) -> None:
        self._regs = bytearray(256)
        self._regs[PWR_MGMT_1] = 0x40
        self._regs[WHO_AM_I] = self.who_am_i
        self._fifo = bytearray()
        self._fifo_last = 0
        self._next_sample_ns: int | None = None
        self._reset_until_ns = 0

    def _begin(self, addr: int, register: int) -> None:
        self.transactions += 1
        now = self._clock()
        fail = None
        if self._vanished or addr != self.address or now < self._reset_until_ns:
            fail = errno.EREMOTEIO  # nobody acknowledges the address
        elif self._inject and self._inject[0][1] in (None, register):
            fail = self._inject.pop(0)[0]
        elif self._error_rate and self._err_rng.random() < self._error_rate:
            fail = self._error_errno
        if fail is not None:
            self.errors_raised += 1
            raise OSError(fail, f"{os.strerror(fail)} (fake MPU6050)")
        self._advance()

    def _read(self, reg: int, in_burst: bool = False) -> int:
        if reg == FIFO_R_W:
            if self._fifo:
                self._fifo_last = self._fifo.pop(0)
            else:
                self.violations.append("read FIFO_R_W while the FIFO was empty")
            return self._fifo_last
        if reg in (FIFO_COUNTH, FIFO_COUNTL):
            n = len(self._fifo)
            return (n >> 8) & 0xFF if reg == FIFO_COUNTH else n & 0xFF
        value = self._regs[reg]
        if reg == INT_STATUS or self._regs[INT_PIN_CFG] & 0x10:  # INT_RD_CLEAR: any read clears
            self._regs[INT_STATUS] = 0
        return value

    def _write(self, reg: int, value: int) -> None:
        self.register_writes.append(RegisterWrite(self._clock(), reg, value))
        mask = _WRITABLE.get(reg)
        if mask is None:
            self.violations.append(f"write 0x{value:02X} to read-only/unknown register 0x{reg:02X}")
            return
        if value & ~mask:
            self.violations.append(f"write 0x{value:02X} to 0x{reg:02X} sets reserved bits")
        if reg == PWR_MGMT_1 and value & 0x80:
            self._power_on_reset()
            self._reset_until_ns = self._clock() + round(self.reset_busy_s * 1e9)
            return
        if reg == SIGNAL_PATH_RESET:
            self._regs[ACCEL_XOUT_H : GYRO_XOUT_H + 6] = bytes(14)  # selected paths read 0
            return
        if reg == FIFO_R_W:
            self._push_fifo(bytes([value]))
            return
        if reg == USER_CTRL and value & 0x04:  # FIFO_RESET, self-clearing
            self._fifo.clear()
            value &= ~0x04
        if reg == PWR_MGMT_1 and (value & 0x07) == 6:
            self.violations.append("CLKSEL = 6 is reserved")
        self._regs[reg] = value & mask
        if reg in (SMPLRT_DIV, CONFIG, PWR_MGMT_1):  # the sample clock restarts
            running = self._sampling()
            self._next_sample_ns = self._clock() + round(self._period_ns()) if running else None

    def _sampling(self) -> bool:
        pm = self._regs[PWR_MGMT_1]
        return not (pm & 0x40) and not (pm & 0x20) and (pm & 0x07) in (0, 1, 2, 3)

    def _base_rate_hz(self) -> float:
        return 8000.0 if (self._regs[CONFIG] & 0x07) in (0, 7) else 1000.0

    def _period_ns(self) -> float:
        clksel = self._regs[PWR_MGMT_1] & 0x07
        err = self.model.internal_osc_error if clksel == 0 else self.model.pll_osc_error
        return 1e9 * (1 + self._regs[SMPLRT_DIV]) / (self._base_rate_hz() * (1.0 + err))

    def _advance(self) -> None:
        if not self._sampling():
            self._next_sample_ns = None
            return
        now = self._clock()
        period = self._period_ns()
        if self._next_sample_ns is None:
            self._next_sample_ns = now + round(period)
            return
        if now < self._next_sample_ns:
            return
        n = 1 + int((now - self._next_sample_ns) // period)
        if n > _MAX_CATCHUP:
            skipped = n - _MAX_CATCHUP
            self._walk_bias(skipped * period / 1e9)
            if self._fifo_on():
                self._push_fifo(bytes(FIFO_SIZE))  # those samples overflowed the FIFO
            self._next_sample_ns += round(skipped * period)
            n = _MAX_CATCHUP
        for _ in range(n):
            self._sample(self._next_sample_ns, period)
            self._next_sample_ns += round(period)

    def _walk_bias(self, dt_s: float) -> None:
        self._bias_walk += (
            self.model.bias_walk_dps_rt_s * math.sqrt(dt_s) * self._rng.standard_normal(3)
        )

    def _noise_row(self) -> np.ndarray:
        if self._noise_i >= len(self._noise):
            self._noise = self._rng.standard_normal((_NOISE_BLOCK, 9))
            self._noise_i = 0
        row = self._noise[self._noise_i]
        self._noise_i += 1
        return row

    def _sample(self, t_ns: int, period_ns: float) -> None:
        self.samples_generated += 1
        dlpf = self._regs[CONFIG] & 0x07
        if self._motion_fn is not None:
            g, a = self._motion_fn(t_ns - round(GYRO_DELAY_S[dlpf] * 1e9))
            gyro, accel = np.asarray(g, dtype=np.float64), np.asarray(a, dtype=np.float64)
        else:
            gyro, accel = self._gyro_rad_s, self._accel_m_s2
        z = self._noise_row()
        dt_s = period_ns / 1e9
        self._bias_walk += self.model.bias_walk_dps_rt_s * math.sqrt(dt_s) * z[6:9]
        g_sigma = self.model.gyro_noise_dps_rt_hz * math.sqrt(GYRO_BW_HZ[dlpf] * math.pi / 2)
        a_sigma = self.model.accel_noise_g_rt_hz * math.sqrt(ACCEL_BW_HZ[dlpf] * math.pi / 2)
        gyro_dps = (
            np.degrees(gyro) * (1.0 + self.model.gyro_scale_error)
            + self.true_gyro_bias_dps
            + g_sigma * z[0:3]
        )
        accel_g = (
            accel / STANDARD_GRAVITY_M_S2 + np.asarray(self.model.accel_bias_g) + a_sigma * z[3:6]
        )
        g_lsb = GYRO_LSB_PER_DPS[(self._regs[GYRO_CONFIG] >> 3) & 3]
        a_lsb = ACCEL_LSB_PER_G[(self._regs[ACCEL_CONFIG] >> 3) & 3]
        acc = [_clip16(v * a_lsb) for v in accel_g]
        gyr = [_clip16(v * g_lsb) for v in gyro_dps]
        temp = self._regs[TEMP_OUT_H] << 8 | self._regs[TEMP_OUT_H + 1]
        if not self._regs[PWR_MGMT_1] & 0x08:  # TEMP_DIS clear
            temp = _clip16((self.temperature_c - 36.53) * 340.0) & 0xFFFF
        words = [*acc, temp, *gyr]
        raw = b"".join((w & 0xFFFF).to_bytes(2, "big") for w in words)
        self._regs[ACCEL_XOUT_H : ACCEL_XOUT_H + 14] = raw
        if self._regs[INT_ENABLE] & 0x01:
            self._regs[INT_STATUS] |= 0x01  # DATA_RDY_INT
        if self._fifo_on():
            sel = self._regs[FIFO_EN]
            parts = [raw[0:6] if sel & 0x08 else b"", raw[6:8] if sel & 0x80 else b""]
            parts += [raw[8 + 2 * i : 10 + 2 * i] if sel & (0x40 >> i) else b"" for i in range(3)]
            self._push_fifo(b"".join(parts))

    def _fifo_on(self) -> bool:
        return bool(self._regs[USER_CTRL] & 0x40) and bool(self._regs[FIFO_EN])

    def _push_fifo(self, data: bytes) -> None:
        self._fifo += data
        if len(self._fifo) > FIFO_SIZE:
            del self._fifo[: len(self._fifo) - FIFO_SIZE]  # the oldest bytes are lost
            if self._regs[INT_ENABLE] & 0x10:
                self._regs[INT_STATUS] |= 0x10  # FIFO_OFLOW_INT


def _clip16(x: float) -> int:
    return max(-32768, min(32767, round(x)))


def _s16(hi: int, lo: int) -> int:
    v = hi << 8 | lo
    return v - 0x10000 if v & 0x8000 else v
