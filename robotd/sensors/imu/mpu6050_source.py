"""The MPU6050 backend: the blocking smbus2 driver in its own thread at the IMU rate.

Each loop iteration (:meth:`Mpu6050Source.step`) configures the chip if needed, polls it
once and publishes what arrived; I2C errors that survive the driver's retries mark the
source degraded, FAIL_AFTER_S without a good read marks it failed and reconfigures the chip
with backoff; a chip that reset itself (brown-out) is reconfigured at once. Nothing here
runs on the event loop.
"""

from __future__ import annotations

import logging
import threading
from typing import Any

from robotd.errors import HardwareError
from robotd.sensors.clock import wait_on
from robotd.sensors.imu.mpu6050 import ChipResetError, I2cTransientError, Mpu6050
from robotd.sensors.imu.source import FAIL_AFTER_S, ImuSource

log = logging.getLogger(__name__)

REINIT_BACKOFF_MIN_S = 0.05
REINIT_BACKOFF_MAX_S = 2.0
MIN_POLL_INTERVAL_S = 0.004  # Python can't usefully poll faster; the FIFO holds the rest


class Mpu6050Source(ImuSource):
    """The MPU6050 driver in a thread at the IMU rate; samples to asyncio consumers.

    Args:
        driver: a configured-on-start :class:`Mpu6050` (its clock is used).
        z_sign, bias_calibration_s: config ``imu``.
    """

    backend = "mpu6050"

    def __init__(self, driver: Mpu6050, *, z_sign: int = -1, bias_calibration_s: float = 1.0):
        super().__init__(
            z_sign=z_sign,
            rate_hz=driver.rate_hz,
            bias_calibration_s=bias_calibration_s,
            clock=driver.clock,
        )
        self.driver = driver
        self.accel_range_g = driver.accel_range_g
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._configured = False
        self._last_good_ns = 0
        self._backoff_s = REINIT_BACKOFF_MIN_S
        self._retry_at_ns = 0  # configure again not before this (backoff)
        self.reinits = 0
        fifo_interval = 1.0 / driver.rate_hz
        self.poll_interval_s = (
            max(fifo_interval, MIN_POLL_INTERVAL_S) if driver.use_fifo else 0.5 / driver.rate_hz
        )

    def start(self) -> None:
        """Start the IMU thread (configure, calibrate, stream); idempotent, non-blocking."""
        if self._thread is None and not self._closed:
            self._thread = threading.Thread(target=self._run, name="robotd-imu", daemon=True)
            self._thread.start()

    def step(self) -> int:
        """One iteration of the thread's loop (configure if needed, poll once, publish).

        The thread calls this; a simulator running in simulated time may call it directly
        instead of :meth:`start`. Returns the samples queued. Raises only fatal HardwareError.
        """
        now = self.clock.now_ns()
        if not self._configured:
            if now < self._retry_at_ns:
                return 0
            try:
                self.driver.configure()
            except I2cTransientError as err:
                self._state = "failed" if self._ready.is_set() else self._state
                self._transient(err)
                self._retry_at_ns = self.clock.now_ns() + round(self._backoff_s * 1e9)
                self._backoff_s = min(REINIT_BACKOFF_MAX_S, self._backoff_s * 2)
                return 0
            self._configured = True
            self._backoff_s = REINIT_BACKOFF_MIN_S
            self._last_good_ns = self.clock.now_ns()
            if self._ready.is_set():
                self._state = "ok"
            elif self._calibrator is None:
                self._set_ready()
            return 0
        try:
            readings = self.driver.poll()
        except ChipResetError as err:
            log.warning("IMU: %s", err)
            self._reinit(err)
            return 0
        except I2cTransientError as err:
            self._transient(err)
            if (now - self._last_good_ns) / 1e9 > FAIL_AFTER_S:
                log.warning("IMU: no good read for %.2f s; reconfiguring (%s)",
                            (now - self._last_good_ns) / 1e9, err)  # fmt: skip
                self._reinit(err)
            return 0
        self._last_good_ns = now
        return self._publish(readings)

    def _transient(self, err: Exception) -> None:
        self._note_error()

    def _reinit(self, err: Exception) -> None:
        self._configured = False
        self.reinits += 1
        self._note_error()
        if self._ready.is_set():
            self._state = "failed"

    @property
    def last_error(self) -> str:
        """The last problem seen (fatal error, else the driver's last I2C error)."""
        return super().last_error or self.driver.stats.last_error

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                t0 = self.clock.now_ns()
                self.step()
                spent = (self.clock.now_ns() - t0) / 1e9
                if wait_on(self.clock, self._stop, self.poll_interval_s - spent):
                    break
        except HardwareError as err:  # wrong chip, not our bus: nothing to retry
            log.error("IMU: %s", err)
            self._fail(err)
        except Exception as err:  # a bug must still surface to wait_ready/get
            log.exception("IMU thread crashed")
            self._fail(HardwareError(f"IMU thread crashed: {err!r}"))

    @property
    def stats(self) -> dict[str, Any]:
        """Base stats plus the driver's bus and FIFO counters."""
        d = self.driver.stats
        return {
            **super().stats,
            "rate_hz_configured": self.driver.rate_hz,
            "who_am_i": self.driver.who_am_i,
            "i2c_errors": d.i2c_errors,
            "i2c_retried_ok": d.i2c_retried_ok,
            "i2c_failed": d.i2c_failed,
            "fifo_overflows": d.fifo_overflows,
            "fifo_resyncs": d.fifo_resyncs,
            "missed_samples": d.missed_samples,
            "reinits": self.reinits,
        }

    def close(self) -> None:
        """Stop the thread, put the chip to sleep, close the bus; idempotent."""
        if self._closed:
            return
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        super().close()
        self.driver.close()
