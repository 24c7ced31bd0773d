"""Time-ordered hand-off of odometry and gyro samples to the EKF.

The filter takes measurements in any order (history + replay), but replay is costly: a
gyro batch from the IMU's FIFO arrives 5-15 ms after it was sensed, odometry arrives
fresh, and feeding them as they come makes the filter replay ~10 events per sample.
So samples wait here and go to the filter in time order; what the daemon publishes and
steers by is still the estimate *now* (the filter predicts forward from the last applied
sample), so every millisecond a sample waits here is a millisecond of prediction.

Each sample names its stream (``imu``, ``odometry``), and each stream delivers its own
samples in time order. So a sample can go in as soon as every stream has delivered one
at least as new: the *watermark* is the newest sample time of the slowest stream. That
waits exactly as long as the late stream is late, and not longer: after the event loop
stalls, every stream's backlog arrives at once and the watermark moves straight to the
present. (An earlier version waited 1.5 x the largest lateness seen, capped at 150 ms; a
loaded machine kept it at the cap, and the filter predicted 150 ms ahead all the time.)

A stream that falls more than MAX_DELAY_S behind the newest sample of any stream (the
IMU unplugged, a dead serial link) is not waited for. A vision fix (one inference late)
first flushes everything up to its capture time, so it lands in order too.

A sample that still comes after later ones were applied (the machine stalled) is
dropped and counted, not replayed: under overload a replay per sample costs more than
the samples arrive, and the filter would fall further behind with every one. Losing a
few of 200 gyro or 100 odometry samples a second costs almost nothing.
"""

from __future__ import annotations

import heapq
import itertools
import time
from collections.abc import Callable
from typing import Any, Final

MAX_DELAY_S: Final = 0.15  # how far a stream may lag before it is not waited for (< 1 s history)
MAX_QUEUED: Final = 2000  # ~4 s of 500 samples/s: a stalled loop flushes rather than grows
DEFAULT_STREAM: Final = "default"


class MeasurementFeed:
    """Queues ``fn(t_ns, *args)`` calls and applies them in ``t_ns`` order."""

    def __init__(
        self,
        *,
        max_delay_s: float = MAX_DELAY_S,
        clock_ns: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self.max_delay_ns = int(max_delay_s * 1e9)
        self._clock_ns = clock_ns
        self._heap: list[tuple[int, int, Callable[..., Any], tuple[Any, ...]]] = []
        self._seq = itertools.count()
        self._newest: dict[str, int] = {}  # stream -> its newest sample time (ns)
        self.applied_until_ns = -(1 << 62)
        self.wait_ns = 0  # how far the last flush stayed behind the clock (ns)
        self.pushed = 0
        self.applied = 0
        self.dropped = 0

    def __len__(self) -> int:
        return len(self._heap)

    def push(
        self, t_ns: int, fn: Callable[..., Any], *args: Any, stream: str = DEFAULT_STREAM
    ) -> bool:
        """Queue ``fn(t_ns, *args)`` (an EKF update) of ``stream`` for time order; False if
        dropped (later samples of some stream were applied already)."""
        self.pushed += 1
        if t_ns <= self.applied_until_ns:
            self.dropped += 1  # later samples are in already; see the module docstring
            return False
        self._newest[stream] = max(t_ns, self._newest.get(stream, t_ns))
        heapq.heappush(self._heap, (t_ns, next(self._seq), fn, args))
        if len(self._heap) > MAX_QUEUED:
            self.flush(self._heap[len(self._heap) // 2][0])
        return True

    def watermark_ns(self) -> int:
        """The time up to which every live stream has delivered (ns)."""
        now = self._clock_ns()
        if not self._newest:
            return now - self.max_delay_ns
        newest = max(self._newest.values())
        live = [t for t in self._newest.values() if newest - t <= self.max_delay_ns]
        return max(min(live), now - self.max_delay_ns)

    def flush(self, until_ns: int | None = None) -> int:
        """Apply every queued call with ``t_ns <= until_ns`` (default: the watermark)."""
        limit = self.watermark_ns() if until_ns is None else until_ns
        if until_ns is None:
            self.wait_ns = max(0, self._clock_ns() - limit)
        heap, n = self._heap, 0
        while heap and heap[0][0] <= limit:
            t_ns, _seq, fn, args = heapq.heappop(heap)
            fn(t_ns, *args)
            n += 1
            self.applied_until_ns = max(self.applied_until_ns, t_ns)
        self.applied += n
        return n

    def flush_all(self) -> int:
        """Apply everything queued (before a set_pose or the heading button at 'now')."""
        return self.flush(1 << 62)
