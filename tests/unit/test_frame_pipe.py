"""robotd.daemon.frame_pipe: a late answer is never taken for the next request's."""

from __future__ import annotations

import multiprocessing as mp
import threading
import time

import pytest

from robotd.daemon.frame_pipe import FrameRequester, answer_one
from robotd.sensors.camera.base import DeviceGoneError


class SlowChild:
    """The child's loop in a thread: renders take ``delays`` s in turn; records the times."""

    def __init__(self, conn, delays: list[float]) -> None:
        self.delays = delays
        self.drawn: list[int] = []
        self.stop = threading.Event()

        def render_into(t_ns: int) -> None:
            time.sleep(self.delays.pop(0) if self.delays else 0.0)
            if t_ns < 0:
                raise ValueError("no such time")
            self.drawn.append(t_ns)

        def loop() -> None:
            while not self.stop.is_set() and answer_one(conn, render_into, poll_s=0.01):
                pass

        self.thread = threading.Thread(target=loop, daemon=True)
        self.thread.start()


def test_a_timed_out_request_does_not_answer_the_next() -> None:
    parent, child = mp.Pipe()
    sim = SlowChild(child, [0.3, 0.0])
    req = FrameRequester(parent, "test camera")
    try:
        with pytest.raises(DeviceGoneError, match="test camera: no frame"):
            req.ask(1, timeout_s=0.05)  # the child is still drawing frame 1
        # Untagged, the late "ok" for frame 1 would be taken for frame 2 at once.
        assert req.ask(2, timeout_s=2.0) == ("ok", None)
        assert sim.drawn == [1, 2]  # frame 2 was drawn before its answer came
        assert req.late_answers == 1
    finally:
        sim.stop.set()
        sim.thread.join(2.0)


def test_a_render_error_is_answered_and_a_gone_child_is_device_gone() -> None:
    parent, child = mp.Pipe()
    sim = SlowChild(child, [])
    req = FrameRequester(parent, "test camera")
    status, detail = req.ask(-1, timeout_s=2.0)
    assert status == "error" and detail == "ValueError: no such time"
    sim.stop.set()
    sim.thread.join(2.0)
    child.close()
    with pytest.raises(DeviceGoneError, match="test camera"):
        req.ask(3, timeout_s=0.5)
