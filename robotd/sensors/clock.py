"""The clock the sensor code reads and sleeps on, injectable so tests run in simulated time.

Every sensor timestamp is a ``time.monotonic_ns()`` int, taken at acquisition. The driver
threads take a :class:`Clock` so that a test (or the non-realtime simulator) can hand them a
:class:`ManualClock` whose ``sleep`` advances time instantly: 60 s of gyro integration then
runs in well under a second, and the fake chip (which reads the same clock) produces
exactly the samples the elapsed simulated time implies.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from typing import Protocol, runtime_checkable


@runtime_checkable
class Clock(Protocol):
    """A monotonic nanosecond clock with a sleep."""

    def now_ns(self) -> int:
        """Current time, ns on the ``time.monotonic_ns`` scale."""
        ...

    def sleep(self, seconds: float) -> None:
        """Block the calling thread for ``seconds`` of this clock's time."""
        ...


class MonotonicClock:
    """The real clock: ``time.monotonic_ns`` and ``time.sleep``."""

    def now_ns(self) -> int:
        """``time.monotonic_ns()``."""
        return time.monotonic_ns()

    def sleep(self, seconds: float) -> None:
        """``time.sleep`` (non-positive durations return at once)."""
        if seconds > 0:
            time.sleep(seconds)


MONOTONIC = MonotonicClock()


class ManualClock:
    """Simulated time: ``sleep`` and :meth:`advance` move it forward, nothing else does.

    Thread-safe; ``sleep`` never blocks for real, so code driven by it runs as fast as the
    CPU allows.
    """

    def __init__(self, start_ns: int = 1_000_000_000) -> None:
        self._t_ns = int(start_ns)
        self._lock = threading.Lock()

    def now_ns(self) -> int:
        """The simulated time, ns."""
        with self._lock:
            return self._t_ns

    def advance(self, seconds: float) -> int:
        """Move time forward by ``seconds`` (>= 0); returns the new time in ns."""
        if seconds < 0:
            raise ValueError(f"a clock cannot go back ({seconds} s)")
        with self._lock:
            self._t_ns += round(seconds * 1e9)
            return self._t_ns

    def sleep(self, seconds: float) -> None:
        """Advance by ``seconds`` at once (non-positive: no change)."""
        if seconds > 0:
            self.advance(seconds)


def rate_hz(times_ns: Sequence[int]) -> float:
    """Events per second over ``times_ns`` (ascending ns timestamps); 0.0 until there are two."""
    if len(times_ns) < 2:
        return 0.0
    span_s = (times_ns[-1] - times_ns[0]) / 1e9
    return (len(times_ns) - 1) / span_s if span_s > 0 else 0.0


def wait_on(clock: Clock, stop: threading.Event, seconds: float) -> bool:
    """Sleep ``seconds`` on ``clock`` but wake early when ``stop`` is set; True if stopped.

    With the real clock this waits on the event (so ``close()`` is prompt); with a simulated
    clock it advances the clock and only checks the event.
    """
    if isinstance(clock, MonotonicClock):
        return stop.wait(seconds) if seconds > 0 else stop.is_set()
    clock.sleep(seconds)
    return stop.is_set()
