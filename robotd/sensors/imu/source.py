"""The IMU source base: generic delivery of gyro samples to asyncio consumers.

:class:`ImuSource` does the generic work (python-can's ``BusABC`` split):
bias calibration at start-up, the eq. 7 heading, the queue of timestamped
:class:`GyroSample` for asyncio consumers, rates, health state and stats. Backends only call
:meth:`ImuSource._publish` with :class:`ImuReading` batches, from any thread.

Backends: :class:`robotd.sensors.imu.mpu6050_source.Mpu6050Source` (the smbus2 driver in a
thread) and :class:`robotd.sensors.imu.mcu.McuImuSource` (relayed by the microcontroller).
"""

from __future__ import annotations

import asyncio
import collections
import logging
import math
import threading
from collections.abc import AsyncIterator, Iterable
from dataclasses import dataclass
from typing import Any

from robotd.errors import SensorTimeoutError
from robotd.resource import StartedContext
from robotd.sensors._handoff import Notifier
from robotd.sensors.clock import MONOTONIC, Clock, rate_hz
from robotd.sensors.imu.accel import PlanarAccel, planar_accel
from robotd.sensors.imu.calibration import BiasCalibrator, CalibrationResult
from robotd.sensors.imu.heading import HeadingEstimator
from robotd.sensors.imu.mpu6050 import ImuReading

log = logging.getLogger(__name__)

QUEUE_S = 2.0  # samples kept for a slow consumer before the oldest are dropped
DEGRADED_HOLD_S = 1.0  # "degraded" for this long after the last I2C error
FAIL_AFTER_S = 0.25  # no sample for this long: "failed"


@dataclass(frozen=True)
class GyroSample:
    """One gyro sample for the rest of the daemon.

    ``rate_rad_s`` is dθ_f/dt in OUR convention (CCW positive, z_sign applied, bias removed);
    ``heading_rad`` is θ_f of eq. 7 after this sample; ``t_ns`` is when it was sensed
    (``time.monotonic_ns`` scale, DLPF delay removed); ``accel`` the accelerometer's
    robot-frame planar reading of the same instant (:mod:`robotd.sensors.imu.accel`), the
    EKF's bump and slip cue.
    """

    t_ns: int
    rate_rad_s: float
    heading_rad: float | None = None
    temp_c: float | None = None
    accel: PlanarAccel | None = None


class ImuSource(StartedContext):
    """Base of the IMU backends: calibration, heading, delivery, stats. A context manager."""

    backend = "base"
    accel_range_g = 16.0  # the accelerometer's full scale as configured (± g)

    def __init__(
        self,
        *,
        z_sign: int = -1,
        rate_hz: float = 200.0,
        bias_calibration_s: float = 1.0,
        clock: Clock = MONOTONIC,
    ) -> None:
        self.clock = clock
        self.rate_hz = rate_hz
        self.heading = HeadingEstimator(z_sign)
        self.calibration: CalibrationResult | None = None
        self.bias_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._calibrator = BiasCalibrator(bias_calibration_s) if bias_calibration_s > 0 else None
        self._lock = threading.Lock()
        self._queue: collections.deque[GyroSample] = collections.deque(
            maxlen=max(16, int(QUEUE_S * rate_hz))
        )
        self._notifier = Notifier()
        self._ready = threading.Event()
        self._latest: GyroSample | None = None
        self._state = "starting"
        self._error: BaseException | None = None
        self._last_error_ns: int | None = None
        self._closed = False
        self.delivered = 0
        self.dropped = 0
        self.last_temp_c: float | None = None
        self._recent: collections.deque[int] = collections.deque(maxlen=max(16, int(rate_hz)))

    # --- for backends -----------------------------------------------------------------------
    def _publish(self, readings: Iterable[ImuReading]) -> int:
        """Calibrate on, or convert and queue, each reading; returns how many were queued."""
        queued = 0
        for r in readings:
            self.last_temp_c = r.temp_c
            if self._calibrator is not None:
                result = self._calibrator.add(r.t_ns, r.gyro_rad_s, r.accel_m_s2, r.temp_c)
                if result is not None:
                    self._finish_calibration(result)
                else:
                    self._state = "calibrating"
                continue
            gz = r.gyro_rad_s[2]
            heading = self.heading.update(r.t_ns, gz)
            rest = self.calibration.accel_mean_m_s2 if self.calibration is not None else None
            acc = planar_accel(
                r.accel_m_s2, self.heading.z_sign, range_g=self.accel_range_g,
                **({} if rest is None else {"rest_mean_m_s2": rest}),
            )  # fmt: skip
            sample = GyroSample(r.t_ns, self.heading.rate_of(gz), heading, r.temp_c, acc)
            with self._lock:
                if len(self._queue) == self._queue.maxlen:
                    self.dropped += 1
                self._queue.append(sample)
                self._latest = sample
                self._recent.append(r.t_ns)
            queued += 1
        if queued:
            self.delivered += queued
            self._notifier.notify()
        return queued

    def _finish_calibration(self, result: CalibrationResult) -> None:
        self.calibration = result
        self.set_bias(result.bias_rad_s)
        self._calibrator = None
        if not result.still:
            log.warning("IMU: the robot moved during the gyro bias calibration (gyro spread "
                        "%.2f °/s); using the quietest window; the heading will drift faster: "
                        "restart with the robot still", result.gyro_std_dps)  # fmt: skip
            self._note_error()
        self._set_ready()

    def _set_ready(self) -> None:
        if self._state in ("starting", "calibrating"):
            self._state = "ok"
        self._ready.set()
        self._notifier.notify()

    def _note_error(self) -> None:
        self._last_error_ns = self.clock.now_ns()

    def _fail(self, err: BaseException) -> None:
        self._error = err
        self._state = "failed"
        self._ready.set()
        self._notifier.notify()

    # --- for consumers ----------------------------------------------------------------------
    def set_bias(self, bias_rad_s: tuple[float, float, float]) -> None:
        """The gyro bias to remove, chip axes, rad/s (start-up calibration or the EKF's)."""
        self.bias_rad_s = (float(bias_rad_s[0]), float(bias_rad_s[1]), float(bias_rad_s[2]))
        self.heading.set_bias(self.bias_rad_s[2])

    def start(self) -> None:
        """Begin producing samples (non-blocking; idempotent)."""
        if self._calibrator is None:
            self._set_ready()

    @property
    def state(self) -> str:
        """starting, calibrating, ok, degraded (errors within the last second), failed, closed."""
        if self._closed:
            return "closed"
        latest = self._latest
        if (
            self._state == "ok"
            and latest is not None
            and (self.clock.now_ns() - latest.t_ns) / 1e9 > FAIL_AFTER_S
        ):
            return "failed"  # samples stopped coming (a stuck thread, a silent MCU)
        if self._state == "ok" and self._last_error_ns is not None:
            if (self.clock.now_ns() - self._last_error_ns) / 1e9 < DEGRADED_HOLD_S:
                return "degraded"
            if self.calibration is not None and not self.calibration.still:
                return "degraded"
        return self._state

    async def wait_ready(self, timeout_s: float) -> None:
        """Wait until calibrated and streaming.

        Raises:
            HardwareError: the backend failed to start (the cause, e.g. the wrong chip).
            SensorTimeoutError: not ready within ``timeout_s``.
        """
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while True:
            fut = self._notifier.waiter()
            if self._error is not None:
                raise self._error
            if self._ready.is_set():
                return
            left = deadline - loop.time()
            if left <= 0 or not await self._notifier.wait_for(fut, left):
                raise SensorTimeoutError(
                    f"IMU ({self.backend}) not ready after {timeout_s:.1f} s "
                    f"(state {self.state}; {self.last_error or 'no error seen'})"
                )

    async def get(self, timeout_s: float = 0.5) -> GyroSample:
        """The next sample in order (waits up to ``timeout_s``).

        Raises:
            SensorTimeoutError: nothing within ``timeout_s``.
            HardwareError: the backend failed for good.
        """
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while True:
            fut = self._notifier.waiter()
            with self._lock:
                if self._queue:
                    return self._queue.popleft()
            if self._error is not None:
                raise self._error
            left = deadline - loop.time()
            if left <= 0 or not await self._notifier.wait_for(fut, left):
                raise SensorTimeoutError(
                    f"no gyro sample for {timeout_s:.2f} s from the IMU ({self.backend}, state "
                    f"{self.state}; {self.last_error or 'no error seen'})"
                )

    def drain(self) -> list[GyroSample]:
        """Every queued sample, oldest first, without waiting."""
        with self._lock:
            out = list(self._queue)
            self._queue.clear()
        return out

    async def samples(self, timeout_s: float = 0.5) -> AsyncIterator[GyroSample]:
        """``async for s in imu.samples()``: every sample, until :meth:`close`."""
        while not self._closed:
            yield await self.get(timeout_s)

    def latest(self) -> GyroSample | None:
        """The newest sample (not consumed)."""
        with self._lock:
            return self._latest

    @property
    def last_error(self) -> str:
        """The last problem seen, for health (empty when none)."""
        return "" if self._error is None else str(self._error)

    @property
    def measured_rate_hz(self) -> float:
        """Sample rate over the recent samples' timestamps (0 until there are two)."""
        with self._lock:
            return rate_hz(self._recent)

    @property
    def stats(self) -> dict[str, Any]:
        """For ``health``: state, rates, counts, bias, heading."""
        latest = self.latest()
        age = None if latest is None else (self.clock.now_ns() - latest.t_ns) / 1e9
        return {
            "backend": self.backend,
            "state": self.state,
            "rate_hz": self.measured_rate_hz,
            "samples": self.delivered,
            "dropped": self.dropped,
            "last_sample_age_s": age,
            "heading_rad": self.heading.heading_rad,
            "bias_dps": [math.degrees(b) for b in self.bias_rad_s],
            "temp_c": self.last_temp_c,
            "calibration": None if self.calibration is None else self.calibration.as_dict(),
            "gaps": self.heading.gaps,
            "last_error": self.last_error,
        }

    def close(self) -> None:
        """Stop; idempotent. Waiting consumers get SensorTimeoutError at their timeout."""
        self._closed = True
        self._notifier.notify()
