"""Time-ordered hand-off of odometry and gyro samples to the EKF.

The filter takes measurements in any order (history + replay), but replay is costly: a
gyro batch from the IMU's FIFO arrives 5-15 ms after it was sensed, odometry arrives
fresh, and feeding them as they come makes the filter replay ~10 events per sample.
So samples wait here and go to the filter in time order; what the daemon publishes is
still the estimate *now* (the filter predicts forward from the last applied sample).
The wait adapts: 1.5 x the largest lateness of recent samples, between REORDER_DELAY_S
and MAX_DELAY_S. A vision fix (one inference late) first flushes everything up to its
capture time, so it lands in order too.

A sample that still comes after later ones were applied (the machine stalled) is
dropped and counted, not replayed: under overload a replay per sample costs more than
the samples arrive, and the filter would fall further behind with every one. Losing a
few of 200 gyro or 100 odometry samples a second costs almost nothing.
"""

from __future__ import annotations

import heapq
import itertools
import time
from collections import deque
from collections.abc import Callable
from typing import Any, Final

REORDER_DELAY_S: Final = 0.025  # > FIFO batch (5 ms) + DLPF delay (5 ms) + hand-off jitter
MAX_DELAY_S: Final = 0.15  # well inside the filter's 1 s history
LATENESS_WINDOW: Final = 400  # samples (~1.3 s) over which the largest lateness is taken
RECOMPUTE_EVERY: Final = 100  # pushes between re-judging the wait downwards
MAX_QUEUED: Final = 2000  # ~4 s of 500 samples/s: a stalled loop flushes rather than grows


class MeasurementFeed:
    """Queues ``fn(t_ns, *args)`` calls and applies them in ``t_ns`` order."""

    def __init__(
        self,
        *,
        delay_s: float = REORDER_DELAY_S,
        clock_ns: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self.min_delay_ns = self.delay_ns = int(delay_s * 1e9)
        self.max_delay_ns = max(self.min_delay_ns, int(MAX_DELAY_S * 1e9))
        self._lateness: deque[int] = deque(maxlen=LATENESS_WINDOW)
        self._clock_ns = clock_ns
        self._heap: list[tuple[int, int, Callable[..., Any], tuple[Any, ...]]] = []
        self._seq = itertools.count()
        self.applied_until_ns = -(1 << 62)
        self.pushed = 0
        self.applied = 0
        self.dropped = 0

    def __len__(self) -> int:
        return len(self._heap)

    def push(self, t_ns: int, fn: Callable[..., Any], *args: Any) -> bool:
        """Queue ``fn(t_ns, *args)`` (an EKF update) for time order; False if dropped."""
        self.pushed += 1
        if t_ns <= self.applied_until_ns:
            self.dropped += 1  # later samples are in already; see the module docstring
            return False
        lateness = self._clock_ns() - t_ns
        self._lateness.append(lateness)
        if lateness * 3 // 2 > self.delay_ns:  # wait longer at once
            self.delay_ns = min(self.max_delay_ns, lateness * 3 // 2)
        elif self.pushed % RECOMPUTE_EVERY == 0:  # and shorter again once it calms down
            wanted = max(self._lateness) * 3 // 2
            self.delay_ns = min(self.max_delay_ns, max(self.min_delay_ns, wanted))
        heapq.heappush(self._heap, (t_ns, next(self._seq), fn, args))
        if len(self._heap) > MAX_QUEUED:
            self.flush(self._heap[len(self._heap) // 2][0])
        return True

    def flush(self, until_ns: int | None = None) -> int:
        """Apply every queued call with ``t_ns <= until_ns`` (default: now - delay)."""
        limit = self._clock_ns() - self.delay_ns if until_ns is None else until_ns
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
