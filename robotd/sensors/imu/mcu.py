"""The second IMU backend: MPU6050 samples read by the microcontroller and relayed over serial.

The adapter contract with the MCU link (firmware_iface) is one call per relayed sample::

    imu.feed(mcu_t, gyro_counts=(gx, gy, gz), accel_counts=(ax, ay, az), temp_counts=t)

with the raw int16 counts the firmware read in its 14-byte burst and the MCU's own timestamp
(``tick_hz`` ticks, wrapping at ``wrap_bits``; default µs in a uint32). The host receive time
is taken on the call (or passed as ``rx_t_ns``). Call it from the link's asyncio task or its
reader thread; it never blocks.

MCU time is mapped to host ``monotonic_ns`` by :class:`McuClockMapper`: the offset is the
smallest (receive − MCU) difference seen, since the transport only ever adds delay, relaxed
upward slowly so a slow MCU crystal is followed; an MCU reboot (time jumping back) restarts it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import robotd.sensors.imu.mpu6050_regs as R
from robotd.const import STANDARD_GRAVITY_M_S2
from robotd.sensors.clock import MONOTONIC, Clock
from robotd.sensors.imu.mpu6050 import ImuReading
from robotd.sensors.imu.source import ImuSource

# Crystal tolerance is ~±50 ppm = 50 µs/s; following 200 µs/s covers it with margin and
# still lets one late packet raise the offset by only 1 µs per 5 ms sample.
OFFSET_RELAX_NS_PER_S = 200_000
REBOOT_JUMP_S = 1.0  # MCU time going back more than this: the MCU restarted


class McuClockMapper:
    """MCU ticks (wrapping) -> host ``monotonic_ns``."""

    def __init__(self, *, tick_hz: float = 1e6, wrap_bits: int = 32) -> None:
        self.tick_ns = 1e9 / tick_hz
        self.wrap = 1 << wrap_bits
        self._last_ticks: int | None = None
        self._epoch = 0  # wraps seen, in ticks
        self._offset_ns: float | None = None
        self._last_rx_ns = 0
        self.reboots = 0
        self.max_delay_ns = 0.0

    def to_host_ns(self, mcu_ticks: int, rx_ns: int) -> int:
        """Host time of an MCU timestamp received at ``rx_ns``."""
        ticks = int(mcu_ticks) % self.wrap
        if self._last_ticks is not None and ticks < self._last_ticks:
            forward_s = (ticks + self.wrap - self._last_ticks) * self.tick_ns / 1e9
            if forward_s < REBOOT_JUMP_S:
                self._epoch += self.wrap  # the counter wrapped
            else:  # time went back: the MCU restarted, its clock starts again
                self.reboots += 1
                self._epoch, self._offset_ns = 0, None
        self._last_ticks = ticks
        mcu_ns = (self._epoch + ticks) * self.tick_ns
        d = rx_ns - mcu_ns
        if self._offset_ns is None or d < self._offset_ns:
            self._offset_ns = d
        else:
            relax = OFFSET_RELAX_NS_PER_S * (rx_ns - self._last_rx_ns) / 1e9
            self._offset_ns = min(d, self._offset_ns + relax)
        self._last_rx_ns = rx_ns
        self.max_delay_ns = max(self.max_delay_ns, d - self._offset_ns)
        return round(mcu_ns + self._offset_ns)


class McuImuSource(ImuSource):
    """Gyro samples relayed by the MCU, delivered like the direct driver's.

    Args:
        gyro_range_dps / accel_range_g: the full scales the firmware configured.
        z_sign, rate_hz, bias_calibration_s: config ``imu``.
        tick_hz, wrap_bits: the MCU timestamp's unit and width.
        dlpf_cfg: the firmware's DLPF setting, whose delay is removed from the timestamps.
    """

    backend = "mcu"

    def __init__(
        self,
        *,
        gyro_range_dps: int = 500,
        accel_range_g: int = 16,
        z_sign: int = -1,
        rate_hz: float = 200.0,
        bias_calibration_s: float = 1.0,
        dlpf_cfg: int = 3,
        tick_hz: float = 1e6,
        wrap_bits: int = 32,
        clock: Clock = MONOTONIC,
    ) -> None:
        super().__init__(
            z_sign=z_sign, rate_hz=rate_hz, bias_calibration_s=bias_calibration_s, clock=clock
        )
        accel = {
            2: R.AccelRange.G_2,
            4: R.AccelRange.G_4,
            8: R.AccelRange.G_8,
            16: R.AccelRange.G_16,
        }
        if accel_range_g not in accel:
            raise ValueError(f"accel full scale {accel_range_g} g: must be 2, 4, 8 or 16")
        self._gyro_scale = math.radians(1.0) / R.GyroRange.from_dps(gyro_range_dps).lsb_per_dps
        self._accel_scale = STANDARD_GRAVITY_M_S2 / accel[accel_range_g].lsb_per_g
        self.accel_range_g = float(accel_range_g)
        self._delay_ns = round(R.DLPF_GYRO_DELAY_S[dlpf_cfg] * 1e9)
        self.mapper = McuClockMapper(tick_hz=tick_hz, wrap_bits=wrap_bits)
        self.fed = 0
        self._started = False

    def start(self) -> None:
        """Accept samples from now on (non-blocking; idempotent)."""
        self._started = True
        super().start()

    def feed(
        self,
        mcu_t: int,
        gyro_counts: Sequence[int],
        accel_counts: Sequence[int],
        temp_counts: int | None = None,
        *,
        rx_t_ns: int | None = None,
    ) -> int:
        """One relayed sample (raw int16 counts, chip axes); returns 1 if queued, else 0.

        Before :meth:`start` or after :meth:`close` samples are ignored.
        """
        if not self._started or self._closed:
            return 0
        rx = self.clock.now_ns() if rx_t_ns is None else rx_t_ns
        self.fed += 1
        t_ns = self.mapper.to_host_ns(mcu_t, rx) - self._delay_ns
        g, a = self._gyro_scale, self._accel_scale
        temp = None if temp_counts is None else temp_counts / R.TEMP_LSB_PER_C + R.TEMP_OFFSET_C
        reading = ImuReading(
            t_ns=t_ns,
            gyro_rad_s=(gyro_counts[0] * g, gyro_counts[1] * g, gyro_counts[2] * g),
            accel_m_s2=(accel_counts[0] * a, accel_counts[1] * a, accel_counts[2] * a),
            temp_c=temp,
        )
        return self._publish([reading])

    @property
    def stats(self) -> dict[str, object]:
        """Base stats plus the clock mapping's."""
        return {
            **super().stats,
            "fed": self.fed,
            "mcu_reboots": self.mapper.reboots,
            "max_transport_delay_s": self.mapper.max_delay_ns / 1e9,
        }
