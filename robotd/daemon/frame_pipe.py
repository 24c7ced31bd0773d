"""Frame requests to the simulator's child process over a pipe, each answer tagged.

The daemon's camera thread asks the child for the frame at a capture time; the child
renders it into shared memory and answers. A request that times out (a loaded machine,
the child still starting) leaves its answer on the way; an untagged protocol would take
that late answer for the next request's, and from then on read every frame one request
early — while the child may still be writing it into the shared memory. So each request
carries a number, the answer echoes it, and late answers are dropped: by the time the
matching one arrives the child has finished writing and waits for the next request.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from robotd.sensors.camera.base import DeviceGoneError

Answer = tuple[str, str | None]  # ("ok", None) or ("error", what went wrong)


class FrameRequester:
    """Parent side: :meth:`ask` for one frame; ``what`` names the camera in errors."""

    def __init__(self, conn: Any, what: str) -> None:
        self._conn = conn
        self._what = what
        self._seq = 0
        self.late_answers = 0  # answers to requests that had timed out, dropped

    def ask(self, t_ns: int, timeout_s: float) -> Answer:
        """Request the frame at ``t_ns``; its answer within ``timeout_s`` s.

        Raises DeviceGoneError when none comes in time or the child is gone.
        """
        self._seq += 1
        seq = self._seq
        deadline = time.monotonic() + timeout_s
        try:
            self._conn.send((seq, t_ns))
            while True:
                left = deadline - time.monotonic()
                if left <= 0 or not self._conn.poll(left):
                    raise DeviceGoneError(f"{self._what}: no frame from the simulator")
                got, status, detail = self._conn.recv()
                if got == seq:
                    return status, detail
                self.late_answers += 1
        except (EOFError, OSError) as err:
            raise DeviceGoneError(f"{self._what}: simulator gone ({err})") from err


def answer_one(conn: Any, render_into: Callable[[int], None], poll_s: float = 0.1) -> bool:
    """Child side: answer the next request, if one comes within ``poll_s`` s.

    ``render_into(t_ns)`` draws the frame into the shared memory; an exception from it is
    answered as an error (the parent's camera reports it). Returns False once the parent
    is gone (the caller stops).
    """
    try:
        if not conn.poll(poll_s):
            return True
        seq, t_ns = conn.recv()
    except (EOFError, OSError):
        return False
    try:
        render_into(t_ns)
        answer: Answer = ("ok", None)
    except Exception as err:
        answer = ("error", f"{type(err).__name__}: {err}")
    try:
        conn.send((seq, *answer))
    except (EOFError, OSError):
        return False
    return True
