"""The simulated camera: a render callable, called in the grab thread at the camera rate.

``render(t_ns)`` returns the BGR image of the world at ``t_ns`` (the daemon passes a closure
over World + OmniRenderer, issue 5); that ``t_ns`` is the frame's capture time. Rendering
runs in the grab thread like a real camera's capture, never on the event loop.

``realtime=True`` paces frames at ``fps`` on the clock (a frame that comes due while the
previous render is still running is skipped and counted as ``late``); ``realtime=False``
renders the next frame as soon as the previous one was taken (lossless, for fast
simulation), stamping each with the clock's time.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from robotd.errors import HardwareError
from robotd.sensors.camera.base import FrameSource
from robotd.sensors.clock import MONOTONIC, Clock, wait_on

RenderFn = Callable[[int], np.ndarray]


class SimFrameSource(FrameSource):
    """Frames from ``render(t_ns)`` at ``fps``."""

    name = "sim"

    def __init__(
        self,
        render: RenderFn,
        fps: float = 30.0,
        *,
        realtime: bool = True,
        max_frame_age_s: float = 0.5,
        clock: Clock = MONOTONIC,
    ) -> None:
        if fps <= 0:
            raise ValueError(f"fps {fps}: must be > 0")
        super().__init__(
            max_frame_age_s=max_frame_age_s if realtime else float("inf"),
            clock=clock,
            lossless=not realtime,
            reconnect=False,
        )
        self.render = render
        self.fps = fps
        self.realtime = realtime
        self.period_ns = round(1e9 / fps)
        self._due_ns = 0
        self.late = 0

    def _open(self) -> None:
        self._due_ns = self.clock.now_ns()

    def _grab(self) -> tuple[np.ndarray, int, float | None] | None:
        if self.realtime:
            if wait_on(self.clock, self._stop, (self._due_ns - self.clock.now_ns()) / 1e9):
                return None
            t_ns = self._due_ns
            self._due_ns += self.period_ns
            now = self.clock.now_ns()
            if now >= self._due_ns:  # the render (or the OS) fell behind: skip, keep the grid
                missed = (now - self._due_ns) // self.period_ns + 1
                self.late += int(missed)
                self._due_ns += int(missed) * self.period_ns
                t_ns = now
        else:
            t_ns = self.clock.now_ns()
        image = self.render(t_ns)
        if not isinstance(image, np.ndarray) or image.ndim != 3 or image.dtype != np.uint8:
            raise HardwareError(
                f"sim camera: render() must return an HxWx3 uint8 array, got "
                f"{type(image).__name__} {getattr(image, 'shape', '')} {getattr(image, 'dtype', '')}"
            )
        return image, t_ns, None

    @property
    def stats(self) -> dict[str, object]:
        """Base stats plus frames that came due while rendering was behind."""
        return {**super().stats, "late": self.late}
