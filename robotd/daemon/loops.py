"""Fixed-rate loops on the event loop that keep to an absolute schedule and measure jitter.

:class:`RateLoop` wakes at ``t0 + k * period`` (not "period after the last wake"), so a
late tick does not push every later one back; if it falls more than one period behind it
skips ahead instead of bursting. Each wake's lateness is the loop's jitter.

asyncio's timer resolution is the selector's: epoll rounds its timeout up to whole
milliseconds, so a wake is up to 1 ms late before any scheduling delay. That fits the
2 ms jitter budget of the control loop; spinning to do better would cost ~10 % of a core.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable

from robotd.daemon.health import LatencyStats


class RateLoop:
    """``async for tick_ns in RateLoop(hz)``: one iteration per period, on schedule.

    ``tick_ns`` is the scheduled time (``time.monotonic_ns``). :attr:`jitter` holds the
    lateness of each wake in ms; :attr:`skipped` counts periods dropped after a stall.
    """

    def __init__(self, hz: float, *, clock_ns: Callable[[], int] = time.monotonic_ns) -> None:
        if not hz > 0:
            raise ValueError(f"rate must be > 0 Hz, got {hz}")
        self._clock_ns = clock_ns
        self.period_ns = int(1e9 / hz)
        self.jitter = LatencyStats()
        self.skipped = 0
        self.ticks = 0
        self.last_tick_ns: int | None = None
        self._next_ns: int | None = None

    def set_rate(self, hz: float) -> None:
        """Change the rate from the next tick on."""
        if not hz > 0:
            raise ValueError(f"rate must be > 0 Hz, got {hz}")
        self.period_ns = int(1e9 / hz)
        if self._next_ns is not None and self.last_tick_ns is not None:
            self._next_ns = self.last_tick_ns + self.period_ns

    def __aiter__(self) -> RateLoop:
        return self

    async def __anext__(self) -> int:
        now = self._clock_ns()
        if self._next_ns is None:
            self._next_ns = now
        deadline = self._next_ns
        if now < deadline:
            await asyncio.sleep((deadline - now) / 1e9)
        else:
            await asyncio.sleep(0)  # always yield: a behind-schedule loop must not starve others
        woke = self._clock_ns()
        self.jitter.add_ms((woke - deadline) / 1e6)
        behind = (woke - deadline) // self.period_ns
        if behind >= 1:  # stalled for whole periods: skip them instead of bursting
            self.skipped += int(behind)
            deadline += int(behind) * self.period_ns
        self._next_ns = deadline + self.period_ns
        self.last_tick_ns = deadline
        self.ticks += 1
        return deadline
