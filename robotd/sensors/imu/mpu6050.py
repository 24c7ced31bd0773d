"""The MPU6050 driver over an smbus2-like bus: identity, configuration, burst and FIFO reads.

Blocking by nature (every call is an I2C transaction): it runs in the IMU thread of
:class:`robotd.sensors.imu.source.Mpu6050Source`, never on the event loop. The bus is
injected (``smbus2.SMBus`` on the robot, :class:`robotd.sim.fake_mpu6050.FakeMPU6050` in the
simulator and the tests).

Start-up, in this order (each step is a register write the tests check):
identity (WHO_AM_I) -> DEVICE_RESET, wait -> SIGNAL_PATH_RESET, wait -> wake with CLKSEL=1
(PLL on gyro X; the datasheet's recommendation, not the internal oscillator) -> SMPLRT_DIV,
CONFIG (DLPF, read-modify-write), GYRO_CONFIG, ACCEL_CONFIG in one 4-byte block write, read
back -> interrupts and FIFO.

Transient I2C errors (OSError errno 121 EREMOTEIO and its relatives, common with bad wiring
and when the motors start) are retried ``retries`` times and counted; a transaction that
still fails raises :class:`I2cTransientError`, which the source treats as "degraded".
"""

from __future__ import annotations

import contextlib
import errno
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, TypeVar

import robotd.sensors.imu.mpu6050_regs as R
from robotd.const import STANDARD_GRAVITY_M_S2
from robotd.errors import HardwareError
from robotd.sensors.clock import MONOTONIC, Clock
from robotd.sensors.devices import error_from_oserror
from robotd.sensors.imu.sampleclock import SampleClockTracker

log = logging.getLogger(__name__)

RESET_WAIT_S = 0.1  # datasheet/app note: 100 ms after DEVICE_RESET and after SIGNAL_PATH_RESET
WAKE_WAIT_S = 0.05  # gyro start-up is 30 ms typical; let the PLL lock before sampling
I2C_RETRIES = 3
I2C_RETRY_WAIT_S = 0.0005
# errno values a flaky bus or a glitching chip produce; anything else is a real fault.
TRANSIENT_ERRNOS = frozenset(
    {errno.EREMOTEIO, errno.EIO, errno.ETIMEDOUT, errno.EAGAIN, errno.ENXIO}
)
STALL_PERIODS = 20  # no sample for this many periods: check whether the chip reset itself

T = TypeVar("T")


class SMBusLike(Protocol):
    """The smbus2.SMBus methods this driver uses."""

    def read_byte_data(self, i2c_addr: int, register: int, force: bool | None = None) -> int: ...
    def write_byte_data(
        self, i2c_addr: int, register: int, value: int, force: bool | None = None
    ) -> None: ...
    def read_i2c_block_data(
        self, i2c_addr: int, register: int, length: int, force: bool | None = None
    ) -> list[int]: ...
    def write_i2c_block_data(
        self, i2c_addr: int, register: int, data: list[int], force: bool | None = None
    ) -> None: ...
    def close(self) -> None: ...


class I2cTransientError(HardwareError):
    """A transaction failed even after the retries (bus noise, loose wire, vanished chip)."""


class ChipResetError(HardwareError):
    """The chip went back to its reset state (a brown-out): it must be configured again."""


@dataclass(frozen=True)
class ImuReading:
    """One sample: chip axes, SI units, bias NOT removed; ``t_ns`` is when it was sensed."""

    t_ns: int
    gyro_rad_s: tuple[float, float, float]
    accel_m_s2: tuple[float, float, float]
    temp_c: float | None


@dataclass
class DriverStats:
    """Counters of the bus and the FIFO."""

    transactions: int = 0
    i2c_errors: int = 0  # every failed attempt
    i2c_retried_ok: int = 0  # transactions that succeeded on a retry
    i2c_failed: int = 0  # transactions that failed all attempts
    fifo_overflows: int = 0
    fifo_resyncs: int = 0  # FIFO reset because its byte count stopped being whole frames
    samples: int = 0
    missed_samples: int = 0  # data-ready mode: samples overwritten before we read them
    last_error: str = ""
    errno_counts: dict[int, int] = field(default_factory=dict)


def open_smbus(bus_number: int) -> Any:
    """``smbus2.SMBus(bus_number)`` with the /dev errors turned into clear ones."""
    import smbus2

    path = f"/dev/i2c-{bus_number}"
    try:
        return smbus2.SMBus(bus_number)
    except OSError as err:
        raise error_from_oserror(path, "i2c", err) from err


class Mpu6050:
    """Chip-level driver; see the module docstring. Call from one thread only.

    Args:
        bus: an ``smbus2.SMBus`` (or the fake).
        address: 0x68 (AD0 low) or 0x69.
        rate_hz: wanted sample rate; the nearest the divider allows is used (``rate_hz`` attr).
        gyro_range_dps: 250, 500, 1000 or 2000.
        accel_range_g: 2, 4, 8 or 16 (±g). Collisions between robots reach tens of g for a
            few milliseconds; at ±16 g most of them still read as a number (and the
            resolution, 0.005 m/s², stays far below the chip's 0.03 m/s² noise).
        dlpf_cfg: CONFIG DLPF_CFG 0..6.
        use_fifo: read through the FIFO (robust to a late thread) or poll DATA_RDY.
    """

    def __init__(
        self,
        bus: SMBusLike,
        *,
        address: int = 0x68,
        rate_hz: float = 200.0,
        gyro_range_dps: int = 500,
        accel_range_g: int = 16,
        dlpf_cfg: int = 3,
        use_fifo: bool = True,
        clock: Clock = MONOTONIC,
        retries: int = I2C_RETRIES,
    ) -> None:
        if not 0 <= dlpf_cfg <= 6:
            raise ValueError(f"dlpf_cfg {dlpf_cfg}: must be 0..6")
        self.bus = bus
        self.address = address
        self.gyro_range = R.GyroRange.from_dps(gyro_range_dps)
        self.dlpf_cfg = dlpf_cfg
        base = R.gyro_output_rate_hz(dlpf_cfg)
        self.smplrt_div = max(0, min(255, round(base / rate_hz) - 1))
        self.rate_hz = base / (1 + self.smplrt_div)
        self.period_ns = 1e9 / self.rate_hz
        self.use_fifo = use_fifo
        self.clock = clock
        self.retries = retries
        self.stats = DriverStats()
        self.who_am_i: int | None = None
        self._gyro_scale = math.radians(1.0) / self.gyro_range.lsb_per_dps  # rad/s per count
        self.accel_range = R.AccelRange.from_g(accel_range_g)
        self.accel_range_g = float(accel_range_g)
        self._accel_scale = STANDARD_GRAVITY_M_S2 / self.accel_range.lsb_per_g
        self._delay_ns = round(R.DLPF_GYRO_DELAY_S[dlpf_cfg] * 1e9)
        self._clock_track = SampleClockTracker(self.period_ns)
        self._last_stamp: int | None = None
        self._no_data_since: int | None = None  # data-ready: last poll that saw no sample
        self._last_sample_ns: int | None = None
        self._fifo_dirty = False
        if abs(self.rate_hz - rate_hz) > 0.01 * rate_hz:
            log.warning("MPU6050: %.1f Hz asked, %.1f Hz is the nearest the divider gives",
                        rate_hz, self.rate_hz)  # fmt: skip
        if R.DLPF_GYRO_BANDWIDTH_HZ[dlpf_cfg] > self.rate_hz / 2:
            log.warning("MPU6050: DLPF %d (%.0f Hz) is above Nyquist at %.0f Hz: aliasing",
                        dlpf_cfg, R.DLPF_GYRO_BANDWIDTH_HZ[dlpf_cfg], self.rate_hz)  # fmt: skip

    # --- bus transactions with retry ------------------------------------------------------
    def _xfer(self, what: str, fn: Callable[..., T], *args: Any) -> T:
        for attempt in range(self.retries + 1):
            self.stats.transactions += 1
            try:
                result = fn(self.address, *args)
            except OSError as err:
                if err.errno not in TRANSIENT_ERRNOS:
                    raise HardwareError(
                        f"MPU6050 at 0x{self.address:02X}: {what} failed: {err}"
                    ) from err
                self.stats.i2c_errors += 1
                code = err.errno or 0
                self.stats.errno_counts[code] = self.stats.errno_counts.get(code, 0) + 1
                self.stats.last_error = f"{what}: {err}"
                if attempt < self.retries:
                    self.clock.sleep(I2C_RETRY_WAIT_S)
                    continue
                self.stats.i2c_failed += 1
                raise I2cTransientError(
                    f"MPU6050 at 0x{self.address:02X}: {what} failed {self.retries + 1} times "
                    f"({err}); check the wiring (SDA/SCL, ground, pull-ups) and imu.address"
                ) from err
            if attempt:
                self.stats.i2c_retried_ok += 1
            return result
        raise AssertionError("unreachable")

    def read_reg(self, reg: int) -> int:
        """One register."""
        return self._xfer(f"read 0x{reg:02X}", self.bus.read_byte_data, reg)

    def write_reg(self, reg: int, value: int) -> None:
        """One register."""
        self._xfer(f"write 0x{reg:02X}", self.bus.write_byte_data, reg, value & 0xFF)

    def read_block(self, reg: int, length: int) -> list[int]:
        """``length`` (<= 32) bytes from ``reg``."""
        return self._xfer(
            f"read {length} from 0x{reg:02X}", self.bus.read_i2c_block_data, reg, length
        )

    # --- start-up -------------------------------------------------------------------------
    def identify(self) -> int:
        """Read WHO_AM_I; warn for known clones, raise for anything else.

        Raises:
            HardwareError: another chip (or none) answers at this address.
        """
        who = self.read_reg(R.WHO_AM_I)
        self.who_am_i = who
        if who == R.WHO_AM_I_MPU6050:
            return who
        if who in R.WHO_AM_I_CLONES:
            log.warning("MPU6050 at 0x%02X answers WHO_AM_I 0x%02X: %s; carrying on with the "
                        "MPU6050 register map", self.address, who, R.WHO_AM_I_CLONES[who])  # fmt: skip
            return who
        raise HardwareError(
            f"no MPU6050 at I2C address 0x{self.address:02X}: WHO_AM_I (0x75) reads 0x{who:02X}, "
            f"expected 0x68 (clones: 0x98, 0x72, 0x70); check your wiring and imu.address "
            f"(0x68 with AD0 low, 0x69 high; `i2cdetect -y BUS` lists what answers)"
        )

    def configure(self) -> None:
        """Identify, reset, wake on the PLL, set rate/DLPF/scales, start the FIFO or DATA_RDY.

        Raises:
            HardwareError: wrong chip, or the chip did not keep the configuration.
            I2cTransientError: the bus kept failing.
        """
        self.identify()
        self.write_reg(R.PWR_MGMT_1, R.PWR_MGMT_1_DEVICE_RESET)
        self.clock.sleep(RESET_WAIT_S)
        self.write_reg(R.SIGNAL_PATH_RESET, R.SIGNAL_PATH_RESET_ALL)
        self.clock.sleep(RESET_WAIT_S)
        self.write_reg(R.PWR_MGMT_1, int(R.ClockSource.PLL_GYRO_X))  # SLEEP cleared
        self.clock.sleep(WAKE_WAIT_S)
        config = self.read_reg(R.CONFIG)
        config = (config & ~R.CONFIG_DLPF_MASK & 0xFF) | self.dlpf_cfg
        block = [
            self.smplrt_div,
            config,
            int(self.gyro_range) << R.GYRO_CONFIG_FS_SHIFT,
            int(self.accel_range) << R.ACCEL_CONFIG_FS_SHIFT,
        ]
        # SMPLRT_DIV, CONFIG, GYRO_CONFIG, ACCEL_CONFIG are consecutive: one transaction sets
        # the rate and the DLPF together (the rate's base clock depends on DLPF_CFG).
        self._xfer("write config", self.bus.write_i2c_block_data, R.SMPLRT_DIV, block)
        back = self.read_block(R.SMPLRT_DIV, 4)
        power = self.read_reg(R.PWR_MGMT_1)
        if back != block or power & (R.PWR_MGMT_1_SLEEP | R.PWR_MGMT_1_CLKSEL_MASK) != 1:
            raise HardwareError(
                f"MPU6050 at 0x{self.address:02X} did not keep its configuration (wrote "
                f"{_hex(block)} + PWR_MGMT_1 0x01 at 0x19, reads {_hex(back)} + 0x{power:02X}): "
                "a clone with another register map, or a glitching bus; check the wiring"
            )
        if self.use_fifo:
            self.write_reg(R.INT_ENABLE, R.INT_ENABLE_FIFO_OFLOW | R.INT_ENABLE_DATA_RDY)
            self.write_reg(R.FIFO_EN, R.FIFO_EN_ALL_14)
            self.write_reg(R.USER_CTRL, R.USER_CTRL_FIFO_EN | R.USER_CTRL_FIFO_RESET)
        else:
            self.write_reg(R.INT_ENABLE, R.INT_ENABLE_DATA_RDY)
        self.read_reg(R.INT_STATUS)  # clear anything latched during set-up
        self._clock_track.reset()
        self._last_stamp = None
        self._last_sample_ns = self.clock.now_ns()
        self._fifo_dirty = False

    # --- data -----------------------------------------------------------------------------
    def _decode(self, data: list[int], t_ns: int) -> ImuReading:
        ax, ay, az, temp, gx, gy, gz = R.decode_burst(data)
        g, a = self._gyro_scale, self._accel_scale
        self.stats.samples += 1
        return ImuReading(
            t_ns=t_ns,
            gyro_rad_s=(gx * g, gy * g, gz * g),
            accel_m_s2=(ax * a, ay * a, az * a),
            temp_c=temp / R.TEMP_LSB_PER_C + R.TEMP_OFFSET_C,
        )

    def read_burst(self) -> ImuReading:
        """The current data registers as one 14-byte burst (one sampling instant)."""
        t_read = self.clock.now_ns()
        data = self.read_block(R.ACCEL_XOUT_H, R.BURST_LENGTH)
        return self._decode(data, t_read - self._delay_ns)

    def temperature_c(self) -> float:
        """Die temperature (°C), from TEMP_OUT_H/L."""
        hi, lo = self.read_block(R.ACCEL_XOUT_H + 6, 2)
        v = hi << 8 | lo
        return (v - 0x10000 if v & 0x8000 else v) / R.TEMP_LSB_PER_C + R.TEMP_OFFSET_C

    def poll(self) -> list[ImuReading]:
        """Every sample that arrived since the last poll (possibly none).

        Raises:
            I2cTransientError: the bus failed (the FIFO is resynchronised on the next poll).
            ChipResetError: no samples for a while and the chip reads as freshly reset.
        """
        t_read = self.clock.now_ns()
        out = self._poll_fifo(t_read) if self.use_fifo else self._poll_data_ready(t_read)
        if out:
            self._last_sample_ns = t_read
        elif self._last_sample_ns is not None and (
            t_read - self._last_sample_ns > STALL_PERIODS * self.period_ns
        ):
            self._last_sample_ns = t_read
            power = self.read_reg(R.PWR_MGMT_1)
            if power & R.PWR_MGMT_1_SLEEP or power & R.PWR_MGMT_1_CLKSEL_MASK != 1:
                raise ChipResetError(
                    f"MPU6050 stopped sampling and reads PWR_MGMT_1 0x{power:02X} (reset or "
                    "asleep): a brown-out, often when the motors start; reconfiguring"
                )
        return out

    def _reset_fifo(self) -> None:
        self.write_reg(R.USER_CTRL, R.USER_CTRL_FIFO_EN | R.USER_CTRL_FIFO_RESET)
        self._clock_track.reset()
        self._fifo_dirty = False

    def _poll_fifo(self, t_read: int) -> list[ImuReading]:
        if self._fifo_dirty:
            self.stats.fifo_resyncs += 1
            self._reset_fifo()
            return []
        status = self.read_reg(R.INT_STATUS)
        t_count = self.clock.now_ns()  # every counted frame was sensed before this
        hi, lo = self.read_block(R.FIFO_COUNTH, 2)
        count = hi << 8 | lo
        if status & R.INT_STATUS_FIFO_OFLOW or count >= R.FIFO_SIZE_BYTES:
            # The chip dropped the oldest bytes, so frames no longer start on a boundary.
            self.stats.fifo_overflows += 1
            self._reset_fifo()
            return []
        if count % R.BURST_LENGTH:
            self.stats.fifo_resyncs += 1
            self._reset_fifo()
            return []
        n = count // R.BURST_LENGTH
        per_read = R.SMBUS_BLOCK_MAX // R.BURST_LENGTH  # two frames per transaction
        data: list[int] = []
        try:
            for start in range(0, n, per_read):
                k = min(per_read, n - start)
                data += self.read_block(R.FIFO_R_W, k * R.BURST_LENGTH)
        except I2cTransientError:
            self._fifo_dirty = True  # part of a frame may have been consumed
            raise
        if n == 0:
            return []
        stamps = [t - self._delay_ns for t in self._clock_track.stamp(n, t_count)]
        return [
            self._decode(data[i * R.BURST_LENGTH : (i + 1) * R.BURST_LENGTH], stamps[i])
            for i in range(n)
        ]

    def _poll_data_ready(self, t_read: int) -> list[ImuReading]:
        status = self.read_reg(R.INT_STATUS)
        if not status & R.INT_STATUS_DATA_RDY:
            self._no_data_since = t_read
            return []
        data = self.read_block(R.ACCEL_XOUT_H, R.BURST_LENGTH)
        track = self._clock_track
        k = 1
        if self._last_stamp is not None:  # samples overwritten before a late poll
            k = max(1, round((t_read - track.period_ns / 2 - self._last_stamp) / track.period_ns))
            self.stats.missed_samples += k - 1
        # The sample is newer than the last poll that saw none; only the newest is readable.
        stamp = track.stamp(k, t_read, first_after_ns=self._no_data_since)[-1]
        self._no_data_since = None
        self._last_stamp = stamp
        return [self._decode(data, stamp - self._delay_ns)]

    def close(self) -> None:
        """Put the chip to sleep (best effort) and close the bus; idempotent."""
        bus, self.bus = self.bus, None  # type: ignore[assignment]
        if bus is None:
            return
        with contextlib.suppress(OSError):  # a vanished chip cannot be put to sleep
            bus.write_byte_data(self.address, R.PWR_MGMT_1, R.PWR_MGMT_1_SLEEP | 1)
        bus.close()


def _hex(values: list[int]) -> str:
    return "[" + " ".join(f"{v:02X}" for v in values) + "]"
