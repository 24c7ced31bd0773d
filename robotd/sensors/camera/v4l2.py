"""The omni camera over V4L2 through OpenCV (``cv2.VideoCapture(dev, cv2.CAP_V4L2)``).

The pixel format is asked for explicitly (MJPG by default: at 640x360@30 a USB 2 camera
often cannot deliver raw YUYV, and without asking OpenCV takes whatever the driver picked),
then the resolution and the frame rate; what the driver accepted is read back and a camera
that refuses the format or the resolution is a :class:`CameraFormatError` saying what it
offers and how to list its modes. A refused frame rate is only a warning (many UVC cameras
report it loosely).

Capture timestamps come from the V4L2 buffer (``CAP_PROP_POS_MSEC``, which UVC stamps on
CLOCK_MONOTONIC, the ``time.monotonic_ns`` clock) when that is plausible, else from the
host clock right after ``read()``. ``read()`` can keep "succeeding" after an unplug and the
backend can block for its select timeout, so the grab checks the /dev node before each read,
treats a repeated buffer timestamp as no new frame, shortens OpenCV's select timeout, and
reconnects (waiting for the node to come back) when frames stop.
"""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Callable
from typing import Any

import numpy as np

from robotd.errors import HardwareError
from robotd.sensors.camera.base import CameraFormatError, DeviceGoneError, FrameSource
from robotd.sensors.clock import MONOTONIC, Clock
from robotd.sensors.devices import check_node, missing_error

# OpenCV's V4L2 backend waits this many seconds in select() for a frame (default 10). It
# reads the variable once, at the first V4L2 capture, so set it before any is made.
os.environ.setdefault("OPENCV_VIDEOIO_V4L_SELECT_TIMEOUT", "1")

import cv2  # after the environment variable, on purpose

log = logging.getLogger(__name__)

BUFFERS = 2  # V4L2 buffers: the grab thread drains them, so more would only add latency
FAILED_READS_BEFORE_RECONNECT = 5
# Buffer timestamps older than this versus now are not on our clock (some drivers use REALTIME).
TIMESTAMP_PLAUSIBLE_S = 1.0

CaptureFactory = Callable[[Any, int], Any]  # (device path or index, API) -> capture


def video_index(device: str) -> int | None:
    """N for a node that is (or links to) /dev/videoN, else None."""
    real = os.path.realpath(device)
    m = re.fullmatch(r"/dev/video(\d+)", real)
    return int(m.group(1)) if m else None


def fourcc_to_str(code: float) -> str:
    """``CAP_PROP_FOURCC`` (a float) as its four characters."""
    c = int(code)
    return "".join(chr((c >> (8 * i)) & 0xFF) for i in range(4)) if c > 0 else "?"


class V4l2FrameSource(FrameSource):
    """A V4L2 camera node (``/dev/videoN`` or a udev name like ``/dev/robotd-camera``).

    ``capture_factory(device, api)`` builds the capture (``cv2.VideoCapture`` by default;
    tests inject a scriptable one); it is called with the path, and with the index N when
    the path (a udev symlink) resolves to /dev/videoN but does not open by name.
    """

    name = "v4l2"

    def __init__(
        self,
        device: str,
        *,
        width: int = 640,
        height: int = 360,
        fps: float = 30.0,
        fourcc: str = "MJPG",
        max_frame_age_s: float = 0.5,
        capture_factory: CaptureFactory | None = None,
        clock: Clock = MONOTONIC,
    ) -> None:
        super().__init__(max_frame_age_s=max_frame_age_s, clock=clock)
        if len(fourcc) != 4:
            raise ValueError(f"camera.fourcc {fourcc!r}: must be four characters, e.g. 'MJPG'")
        self.device = device
        self.width, self.height, self.fps, self.fourcc = width, height, fps, fourcc
        self._factory: CaptureFactory = capture_factory or cv2.VideoCapture
        self._cap: Any = None
        self._failed_reads = 0
        self._last_buffer_ms = -1.0
        self._last_new_ns = 0
        self.actual: dict[str, Any] = {}

    def _precheck(self) -> None:
        check_node(self.device, "camera")

    def _open(self) -> None:
        check_node(self.device, "camera")  # on reconnect: wait for the node to come back
        cap = self._factory(self.device, cv2.CAP_V4L2)
        index = video_index(self.device)
        if not cap.isOpened() and index is not None:
            # Some OpenCV builds open V4L2 only by index ("can't be used to capture by
            # name"): resolve the udev name to /dev/videoN and try N.
            cap.release()
            cap = self._factory(index, cv2.CAP_V4L2)
        if not cap.isOpened():
            cap.release()
            raise HardwareError(
                f"V4L2 could not open camera {self.device}: is it a capture node (a UVC camera "
                "also makes a metadata node that cannot capture; `v4l2-ctl --list-devices`), "
                f"or is another process using it (`fuser {self.device}`)?"
            )
        cap.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter.fourcc(*self.fourcc))
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.width)
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.height)
        cap.set(cv2.CAP_PROP_FPS, self.fps)
        cap.set(cv2.CAP_PROP_BUFFERSIZE, BUFFERS)
        got_fourcc = fourcc_to_str(cap.get(cv2.CAP_PROP_FOURCC))
        got_w = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        got_h = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        got_fps = float(cap.get(cv2.CAP_PROP_FPS))
        self.actual = {"fourcc": got_fourcc, "width": got_w, "height": got_h, "fps": got_fps}
        if got_fourcc != self.fourcc or (got_w, got_h) != (self.width, self.height):
            cap.release()
            raise CameraFormatError(
                f"camera {self.device} refused {self.fourcc} {self.width}x{self.height} @ "
                f"{self.fps:g} fps: it gives {got_fourcc} {got_w}x{got_h}; list what it offers "
                f"with `v4l2-ctl -d {self.device} --list-formats-ext` and set camera.fourcc, "
                "camera.width and camera.height to one of those modes"
            )
        if got_fps > 0 and abs(got_fps - self.fps) > 0.5:
            log.warning("camera %s: %g fps asked, driver says %g", self.device, self.fps, got_fps)
        self._cap = cap
        self._failed_reads = 0
        self._last_buffer_ms = -1.0
        self._last_new_ns = self.clock.now_ns()

    def _grab(self) -> tuple[np.ndarray, int, float | None] | None:
        if not os.path.exists(self.device):
            raise DeviceGoneError(str(missing_error(self.device, "camera")))
        ok, image = self._cap.read()
        now = self.clock.now_ns()
        if not ok or image is None:
            self._failed_reads += 1
            if self._failed_reads >= FAILED_READS_BEFORE_RECONNECT:
                raise DeviceGoneError(f"camera {self.device}: {self._failed_reads} reads failed")
            return None
        self._failed_reads = 0
        buffer_ms = float(self._cap.get(cv2.CAP_PROP_POS_MSEC))
        if buffer_ms > 0 and buffer_ms == self._last_buffer_ms:
            # The same buffer again: read() "succeeds" with an old frame after an unplug.
            if (now - self._last_new_ns) / 1e9 > 2 * self.max_frame_age_s:
                raise DeviceGoneError(f"camera {self.device}: frames stopped changing")
            return None
        self._last_buffer_ms = buffer_ms
        self._last_new_ns = now
        t_ns = now
        buffer_ns = round(buffer_ms * 1e6)
        if 0 < now - buffer_ns < TIMESTAMP_PLAUSIBLE_S * 1e9:
            t_ns = buffer_ns  # exposure end as the driver stamped it, before decode and wake-up
        return image, t_ns, None

    def _release(self) -> None:
        cap, self._cap = self._cap, None
        if cap is not None:
            try:
                cap.release()
            except Exception:  # releasing a vanished device may complain; nothing to do
                log.debug("camera %s: release failed", self.device, exc_info=True)

    @property
    def stats(self) -> dict[str, Any]:
        """Base stats plus the mode the driver accepted."""
        return {**super().stats, "device": self.device, "mode": self.actual}
