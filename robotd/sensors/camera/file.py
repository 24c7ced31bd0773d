"""Replay a recording: a video file (anything OpenCV's FFmpeg reads) or a folder of images.

``speed`` 1.0 replays at the recorded rate, 2.0 twice as fast, 0 as fast as the consumer
reads (then every frame is delivered: lossless). A frame's ``t_ns`` is when it was
presented (host clock) and ``source_t_s`` its time in the recording (the container's
timestamp, or index / fps for an image folder).
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from robotd.errors import ConfigError, HardwareError
from robotd.sensors.camera.base import EndOfStream, FrameSource
from robotd.sensors.clock import MONOTONIC, Clock, wait_on

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")


class FileFrameSource(FrameSource):
    """Frames from ``path`` (video file or image folder), paced by ``speed``.

    Args:
        fps: the rate of an image folder, or of a video whose container has none.
        loop: start again at the end instead of ending the stream.
        lossless: deliver every frame (default: when ``speed`` is 0).
    """

    name = "file"

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        speed: float = 1.0,
        loop: bool = False,
        fps: float = 30.0,
        lossless: bool | None = None,
        max_frame_age_s: float = 0.5,
        clock: Clock = MONOTONIC,
    ) -> None:
        if speed < 0:
            raise ValueError(f"speed {speed}: must be >= 0 (0 = as fast as read)")
        super().__init__(
            max_frame_age_s=max_frame_age_s if speed else float("inf"),
            clock=clock,
            lossless=(speed == 0) if lossless is None else lossless,
            reconnect=False,
        )
        self.path = Path(path)
        self.speed = speed
        self.loop = loop
        self.default_fps = fps
        self.fps = fps
        self._cap: cv2.VideoCapture | None = None
        self._images: list[Path] = []
        self._index = 0
        self._t0_ns = 0
        self._src0_s = 0.0
        self._loop_offset_s = 0.0
        self._last_src_s = -1.0
        self.frame_count = 0

    def _precheck(self) -> None:
        if not self.path.exists():
            raise ConfigError(
                f"camera.path = {str(self.path)!r} does not exist; give a video file or a folder "
                "of frames for backend=file"
            )

    def _open(self) -> None:
        if self.path.is_dir():
            self._images = sorted(
                p for p in self.path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES
            )
            if not self._images:
                raise ConfigError(
                    f"camera.path {self.path} holds no {'/'.join(IMAGE_SUFFIXES)} images"
                )
            self.frame_count = len(self._images)
        else:
            cap = cv2.VideoCapture(str(self.path))
            if not cap.isOpened():
                raise HardwareError(f"OpenCV cannot decode {self.path} (not a video it knows?)")
            fps = float(cap.get(cv2.CAP_PROP_FPS))
            self.fps = fps if fps > 0 else self.default_fps
            self.frame_count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
            self._cap = cap
        self._index = 0
        self._t0_ns = self.clock.now_ns()
        self._src0_s = 0.0
        self._loop_offset_s = 0.0
        self._last_src_s = -1.0

    def _read(self) -> tuple[np.ndarray, float] | None:
        """The next image and its time in the recording, None at the end."""
        if self._cap is None:
            if self._index >= len(self._images):
                return None
            image = cv2.imread(str(self._images[self._index]), cv2.IMREAD_COLOR)
            if image is None:
                raise HardwareError(f"cannot read image {self._images[self._index]}")
            src = self._index / self.fps
        else:
            ok, image = self._cap.read()
            if not ok or image is None:
                return None
            pos_ms = float(self._cap.get(cv2.CAP_PROP_POS_MSEC))  # of the frame just read
            src = pos_ms / 1000.0 if pos_ms >= 0 else self._index / self.fps
        self._index += 1
        return image, src

    def _rewind(self) -> None:
        self._loop_offset_s = self._last_src_s + 1.0 / self.fps
        self._index = 0
        if self._cap is not None:
            self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0)

    def _grab(self) -> tuple[np.ndarray, int, float | None] | None:
        got = self._read()
        if got is None:
            if not self.loop or self._index == 0:
                raise EndOfStream(f"{self.path}: end of recording after {self._index} frames")
            self._rewind()
            got = self._read()
            if got is None:
                raise EndOfStream(f"{self.path}: cannot rewind")
        image, src = got
        src += self._loop_offset_s
        self._last_src_s = src
        if self.speed > 0:
            due_ns = self._t0_ns + round((src - self._src0_s) / self.speed * 1e9)
            if wait_on(self.clock, self._stop, (due_ns - self.clock.now_ns()) / 1e9):
                return None
        return image, self.clock.now_ns(), src

    def _release(self) -> None:
        cap, self._cap = self._cap, None
        if cap is not None:
            cap.release()
