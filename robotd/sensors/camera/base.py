"""The one camera interface: a grab thread keeping only the newest frame, for asyncio.

:class:`FrameSource` does the generic work: the grab thread, the newest
frame with its capture timestamp, the hand-off to coroutines, frame age, reconnect with
backoff, stats. Backends fill four small hooks:

- ``_precheck()``: fast checks run by :meth:`start` on the caller's thread, so a missing
  /dev node or file fails at once with a clear error;
- ``_open()`` / ``_release()``: acquire and drop the device (in the grab thread);
- ``_grab()``: block for the next frame and return ``(image, t_ns, source_t_s)``, or None
  for "nothing new yet"; raise :class:`DeviceGoneError` to make the base reconnect and
  :class:`EndOfStream` when a recording is over.

With ``lossless=True`` the grab thread waits until the consumer took each frame (replaying a
recording as fast as it is read, every frame); otherwise a slow consumer only ever sees the
newest frame and older ones are counted as ``overwritten``.
"""

from __future__ import annotations

import asyncio
import collections
import logging
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np

from robotd.errors import HardwareError, RobotdError, SensorTimeoutError
from robotd.resource import StartedContext
from robotd.sensors._handoff import Notifier
from robotd.sensors.clock import MONOTONIC, Clock, rate_hz, wait_on

log = logging.getLogger(__name__)

RECONNECT_BACKOFF_MIN_S = 0.1
RECONNECT_BACKOFF_MAX_S = 2.0
JOIN_TIMEOUT_S = 3.0


@dataclass(frozen=True)
class Frame:
    """One image (BGR uint8, HxWx3), when it was captured (monotonic ns), its number.

    ``source_t_s`` is the frame's time inside a recording (file source), else None.
    """

    image: np.ndarray
    t_ns: int
    seq: int
    source_t_s: float | None = None


class EndOfStream(RobotdError):
    """A recording has no more frames (file source without ``loop``)."""


class DeviceGoneError(HardwareError):
    """The device disappeared or stopped answering; the source reconnects."""


class CameraFormatError(HardwareError):
    """The camera refuses the requested pixel format, resolution or frame rate."""


class FrameSource(StartedContext):
    """Base of the camera backends. A context manager (sync or async); ``close`` idempotent."""

    name = "base"

    def __init__(
        self,
        *,
        max_frame_age_s: float = 0.5,
        clock: Clock = MONOTONIC,
        lossless: bool = False,
        reconnect: bool = True,
    ) -> None:
        self.max_frame_age_s = max_frame_age_s
        self.clock = clock
        self.lossless = lossless
        self.reconnect = reconnect
        self._lock = threading.Condition()
        self._notifier = Notifier()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._latest: Frame | None = None
        self._taken_seq = -1  # newest seq handed out by next_frame
        self._seq = 0
        self._state = "idle"
        self._error: BaseException | None = None
        self._ended = False
        self._closed = False
        self.frames = 0
        self.overwritten = 0
        self.opens = 0
        self.reconnects = 0
        self.last_error = ""
        self._recent: collections.deque[int] = collections.deque(maxlen=30)

    # --- hooks --------------------------------------------------------------------------------
    def _precheck(self) -> None:
        """Fast checks on the caller's thread (raise a clear error)."""

    def _open(self) -> None:
        raise NotImplementedError

    def _grab(self) -> tuple[np.ndarray, int, float | None] | None:
        raise NotImplementedError

    def _release(self) -> None:
        """Drop the device (must not raise)."""

    # --- lifecycle ----------------------------------------------------------------------------
    def start(self) -> None:
        """Check the source and start the grab thread (non-blocking; idempotent).

        Raises:
            DeviceNotFoundError, DevicePermissionError, ConfigError: from ``_precheck``.
        """
        if self._thread is not None or self._closed:
            return
        self._precheck()
        self._state = "starting"
        self._thread = threading.Thread(
            target=self._run, name=f"robotd-camera-{self.name}", daemon=True
        )
        self._thread.start()

    def close(self) -> None:
        """Stop the grab thread and release the device; idempotent."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        with self._lock:
            self._lock.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=JOIN_TIMEOUT_S)
            if self._thread.is_alive():
                log.warning(
                    "camera %s: grab thread still blocked after %.0f s", self.name, JOIN_TIMEOUT_S
                )
        self._notifier.notify()

    # --- the grab thread --------------------------------------------------------------------
    def _run(self) -> None:
        backoff = RECONNECT_BACKOFF_MIN_S
        opened = False
        try:
            while not self._stop.is_set():
                if not opened:
                    try:
                        self._open()
                    except CameraFormatError as err:  # a config problem: retrying won't help
                        self._fail(err)
                        return
                    except HardwareError as err:
                        if not self.reconnect:
                            self._fail(err)
                            return
                        self.last_error = str(err)
                        self._state = "reconnecting"
                        if wait_on(self.clock, self._stop, backoff):
                            break
                        backoff = min(RECONNECT_BACKOFF_MAX_S, backoff * 2)
                        continue
                    opened = True
                    self.opens += 1
                    self._state = "ok"
                    backoff = RECONNECT_BACKOFF_MIN_S
                try:
                    got = self._grab()
                except EndOfStream:
                    self._ended = True
                    self._state = "ended"
                    self._notifier.notify()
                    break
                except DeviceGoneError as err:
                    self._release()
                    opened = False
                    self.last_error = str(err)
                    log.warning("camera %s: %s; reconnecting", self.name, err)
                    if not self.reconnect:
                        self._fail(err)
                        return
                    self.reconnects += 1
                    self._state = "reconnecting"
                    continue
                if got is not None:
                    self._publish(*got)
        except Exception as err:
            log.exception("camera %s: grab thread failed", self.name)
            self._fail(
                err
                if isinstance(err, HardwareError)
                else HardwareError(f"camera {self.name}: {err!r}")
            )
        finally:
            if opened:
                self._release()

    def _publish(self, image: np.ndarray, t_ns: int, source_t_s: float | None) -> None:
        with self._lock:
            if self._latest is not None and self._latest.seq > self._taken_seq:
                self.overwritten += 1
            frame = Frame(image, t_ns, self._seq, source_t_s)
            self._seq += 1
            self._latest = frame
            self.frames += 1
            self._recent.append(t_ns)
        self._notifier.notify()
        if self.lossless:
            with self._lock:
                while self._taken_seq < frame.seq and not self._stop.is_set():
                    self._lock.wait(0.1)

    def _fail(self, err: BaseException) -> None:
        self._error = err
        self.last_error = str(err)
        self._state = "failed"
        self._notifier.notify()

    # --- consumers ----------------------------------------------------------------------------
    def latest(self) -> Frame | None:
        """The newest frame (whether or not it was taken before)."""
        with self._lock:
            return self._latest

    def _take_newer(self) -> Frame | None:
        with self._lock:
            f = self._latest
            if f is None or f.seq <= self._taken_seq:
                return None
            self._taken_seq = f.seq
            self._lock.notify_all()  # a lossless grab thread waits for this
            return f

    async def next_frame(self, timeout_s: float = 1.0) -> Frame:
        """The newest frame not yet returned by this method.

        Raises:
            SensorTimeoutError: no new frame within ``timeout_s`` (the message says why if known).
            EndOfStream: a recording ended and every frame was returned.
            HardwareError: the source failed for good (e.g. CameraFormatError).
        """
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while True:
            fut = self._notifier.waiter()
            frame = self._take_newer()
            if frame is not None:
                return frame
            if self._error is not None:
                raise self._error
            if self._ended:
                raise EndOfStream(f"camera {self.name}: the recording has no more frames")
            left = deadline - loop.time()
            if left <= 0 or not await self._notifier.wait_for(fut, left):
                raise SensorTimeoutError(
                    f"no frame from camera {self.name} for {timeout_s:.2f} s (state {self.state}"
                    + (f"; {self.last_error}" if self.last_error else "")
                    + ")"
                )

    def age_s(self) -> float | None:
        """Seconds since the newest frame was captured (None before the first)."""
        f = self.latest()
        return None if f is None else (self.clock.now_ns() - f.t_ns) / 1e9

    @property
    def state(self) -> str:
        """idle, starting, ok, stale (newest frame too old), reconnecting, ended, failed, closed."""
        if self._closed:
            return "closed"
        if self._state == "ok":
            age = self.age_s()
            if age is not None and age > self.max_frame_age_s:
                return "stale"
        return self._state

    @property
    def measured_fps(self) -> float:
        """Frame rate over the recent capture timestamps."""
        with self._lock:
            return rate_hz(self._recent)

    @property
    def stats(self) -> dict[str, Any]:
        """For ``health``."""
        return {
            "backend": self.name,
            "state": self.state,
            "fps": self.measured_fps,
            "frames": self.frames,
            "overwritten": self.overwritten,
            "age_s": self.age_s(),
            "opens": self.opens,
            "reconnects": self.reconnects,
            "last_error": self.last_error,
        }
