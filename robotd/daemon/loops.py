"""Fixed-rate loops on the event loop that keep to an absolute schedule and measure jitter.

:class:`RateLoop` wakes at ``t0 + k * period`` (not "period after the last wake"), so a
late tick does not push every later one back; if it falls more than one period behind it
skips ahead instead of bursting. Each wake's lateness is the loop's jitter.

asyncio's timer resolution is the selector's: epoll rounds its timeout up to whole
milliseconds, so a plain wake is up to 1 ms late before any scheduling delay — half the
control loop's 2 ms jitter budget. ``spin_s`` buys that millisecond back: the loop sleeps
until ``spin_s`` before the deadline and then yields to the event loop (``sleep(0)``,
other tasks keep running) until the deadline passes. It costs about half of ``spin_s``
of CPU per tick (~5 % of a core at 100 Hz with 1 ms), so only the control loop uses it.

A tick can also be late because another task's step holds the event loop when its
deadline comes: asyncio cannot preempt. :meth:`RateLoop.clear_ahead` lets a task with a
known block of loop-side work (the CNN fix: EKF catch-up and update, two messages; about
a millisecond) step aside when a tick is due within that time, and start right after
the tick instead.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Callable

from robotd.daemon.health import LatencyStats


class RateLoop:
    """``async for tick_ns in RateLoop(hz)``: one iteration per period, on schedule.

    ``tick_ns`` is the scheduled time (``time.monotonic_ns``). :attr:`jitter` holds the
    lateness of each wake in ms; :attr:`skipped` counts periods dropped after a stall.
    """

    def __init__(
        self,
        hz: float,
        *,
        clock_ns: Callable[[], int] = time.monotonic_ns,
        spin_s: float = 0.0,
    ) -> None:
        if not hz > 0:
            raise ValueError(f"rate must be > 0 Hz, got {hz}")
        if not 0.0 <= spin_s < 1.0 / hz:
            raise ValueError(f"spin_s {spin_s}: must be in [0, one period = {1.0 / hz} s)")
        self._clock_ns = clock_ns
        self.spin_ns = int(spin_s * 1e9)
        self.spins = 0  # yields spent waiting out the last spin_s, all ticks
        self.period_ns = int(1e9 / hz)
        self.jitter = LatencyStats()
        self.skipped = 0
        self.ticks = 0
        self.last_tick_ns: int | None = None
        self._next_ns: int | None = None
        self._waiters: list[asyncio.Future[None]] = []  # clear_ahead callers: wake after a tick
        self.deferrals = 0  # clear_ahead calls that waited for a tick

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
            coarse_ns = deadline - now - self.spin_ns
            if coarse_ns > 0:
                await asyncio.sleep(coarse_ns / 1e9)
            while self.spin_ns and self._clock_ns() < deadline:
                self.spins += 1
                await asyncio.sleep(0)  # other tasks run; we come back within microseconds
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
        if self._waiters:  # they resume after this tick's work (call_soon order)
            for fut in self._waiters:
                if not fut.done():
                    fut.set_result(None)
            self._waiters.clear()
        return deadline

    async def clear_ahead(self, budget_s: float) -> None:
        """Return at once if no tick is due within ``budget_s``, else after that tick.

        For a caller about to hold the event loop for about ``budget_s``. Waits at most two
        periods (a loop that stopped ticking must not stall the caller).
        """
        nxt = self._next_ns
        if nxt is None or nxt - self._clock_ns() > budget_s * 1e9:
            return
        fut: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        self._waiters.append(fut)
        self.deferrals += 1
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(2 * self.period_ns / 1e9):
                await fut
