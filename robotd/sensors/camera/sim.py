"""The simulated camera: a render callable, called in the grab thread at the camera rate.

``render(t_ns)`` returns the BGR image of the world at ``t_ns`` (the daemon passes a closure
over World + OmniRenderer); that ``t_ns`` is the frame's capture time. Rendering
runs in the grab thread like a real camera's capture, never on the event loop.

``realtime=True`` paces frames at ``fps`` on the clock (a frame that comes due while the
previous render is still running is skipped and counted as ``late``); ``realtime=False``
renders the next frame as soon as the previous one was taken (lossless, for fast
simulation), stamping each with the clock's time.

``render_ahead`` (real time only) models the camera, not the simulator: a real camera's
frame is in the driver's hands a transfer-and-decode time after its capture, however
long a renderer would take to draw it. So the frame due at ``t`` is rendered a little
before ``t`` (the lead follows the measured render time), of the world as it will be at
``t`` (the render callable is asked for ``t``), and handed over at ``t + delivery_s``.
Without it the simulator's render time (3-5 ms on the dev machine) would count as
camera latency, which no real camera has.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Final

import numpy as np

from robotd.errors import HardwareError
from robotd.sensors.camera.base import FrameSource
from robotd.sensors.clock import MONOTONIC, Clock, wait_on

RenderFn = Callable[[int], np.ndarray]
RENDER_GUESS_NS: Final = 5_000_000  # before the first render is measured
RENDER_EWMA: Final = 0.1  # weight of the newest render time in the estimate
LEAD_MARGIN: Final = 2.5  # start this many render times early: load makes renders vary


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
        render_ahead: bool = False,
        delivery_s: float = 0.0,
    ) -> None:
        if fps <= 0:
            raise ValueError(f"fps {fps}: must be > 0")
        if not 0.0 <= delivery_s < 1.0 / fps:
            raise ValueError(f"delivery_s {delivery_s}: must be in [0, one frame period)")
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
        self.render_ahead = render_ahead and realtime
        self.delivery_ns = round(delivery_s * 1e9)
        self._render_ns = RENDER_GUESS_NS  # running estimate of one render
        self.delivered_late = 0  # ahead renders that missed t + delivery_s

    def _open(self) -> None:
        self._due_ns = self.clock.now_ns()

    def _lead_ns(self) -> int:
        """How long before its capture time a frame's render starts."""
        lead = int(self._render_ns * LEAD_MARGIN) - self.delivery_ns
        return max(0, min(lead, self.period_ns // 2))

    def _grab_ahead(self) -> tuple[np.ndarray, int, float | None] | None:
        due = self._due_ns
        if wait_on(self.clock, self._stop, (due - self._lead_ns() - self.clock.now_ns()) / 1e9):
            return None
        self._due_ns += self.period_ns
        start = self.clock.now_ns()
        if start >= due + self.delivery_ns:  # the OS held us past the frame: skip it
            missed = max(0, (start - self._due_ns) // self.period_ns + 1)
            self.late += int(missed) + 1
            self._due_ns += int(missed) * self.period_ns
            return self._grab_ahead()
        image = self.render(due)
        took = self.clock.now_ns() - start
        self._render_ns += int((took - self._render_ns) * RENDER_EWMA)  # follows load changes
        hand_over = due + self.delivery_ns
        if self.clock.now_ns() > hand_over:
            self.delivered_late += 1
        elif wait_on(self.clock, self._stop, (hand_over - self.clock.now_ns()) / 1e9):
            return None
        return self._checked(image), due, None

    def _checked(self, image: object) -> np.ndarray:
        if not isinstance(image, np.ndarray) or image.ndim != 3 or image.dtype != np.uint8:
            raise HardwareError(
                f"sim camera: render() must return an HxWx3 uint8 array, got "
                f"{type(image).__name__} {getattr(image, 'shape', '')} {getattr(image, 'dtype', '')}"
            )
        return image

    def _grab(self) -> tuple[np.ndarray, int, float | None] | None:
        if self.render_ahead:
            return self._grab_ahead()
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
        return self._checked(self.render(t_ns)), t_ns, None

    @property
    def stats(self) -> dict[str, object]:
        """Base stats plus frames that came due while rendering was behind."""
        return {
            **super().stats,
            "late": self.late,
            "delivered_late": self.delivered_late,
            "render_ms": self._render_ns / 1e6,
        }
