"""The simulation clock: real time (``robotd sim``) or as fast as possible (datasets, tests).

Times are ``time.monotonic_ns()``-style integers (``t_ns``). In real time the clock *is*
the monotonic clock and :meth:`SimClock.tick` sleeps to keep pace; as fast as possible it
starts at the monotonic time of its creation and only moves when ticked, so a simulated
minute takes as long as the computation does and results do not depend on machine speed.
"""

from __future__ import annotations

import asyncio
import time

NS_PER_S = 1_000_000_000


class SimClock:
    """Simulated time; ``realtime=False`` runs as fast as possible.

    Args:
        realtime: pace ticks against the wall clock (True) or not at all (False).
        start_ns: the initial time in the fast mode (default: ``time.monotonic_ns()``).
    """

    def __init__(self, realtime: bool, *, start_ns: int | None = None) -> None:
        self.realtime = bool(realtime)
        self._start_ns = time.monotonic_ns() if start_ns is None else int(start_ns)
        self._sim_ns = self._start_ns  # the time the simulation has reached
        self.late_ticks = 0  # real time only: ticks that found the clock already past them

    def now_ns(self) -> int:
        """Current time: the monotonic clock (real time) or the simulated time (fast)."""
        return time.monotonic_ns() if self.realtime else self._sim_ns

    @property
    def t_s(self) -> float:
        """Seconds of simulated time since the clock was made."""
        return (self._sim_ns - self._start_ns) / NS_PER_S

    def _advance(self, dt_s: float) -> int:
        if not dt_s >= 0:
            raise ValueError(f"a clock tick must be >= 0 s, got {dt_s}")
        self._sim_ns += round(dt_s * NS_PER_S)
        return self._sim_ns

    def tick(self, dt_s: float) -> int:
        """Advance the simulation by ``dt_s``; in real time, sleep until then. Returns t_ns."""
        target = self._advance(dt_s)
        if self.realtime:
            wait = (target - time.monotonic_ns()) / NS_PER_S
            if wait > 0:
                time.sleep(wait)
            else:
                self.late_ticks += 1
        return target

    async def tick_async(self, dt_s: float) -> int:
        """:meth:`tick` for asyncio code: never blocks the loop (fast mode yields once)."""
        target = self._advance(dt_s)
        if self.realtime:
            wait = (target - time.monotonic_ns()) / NS_PER_S
            if wait > 0:
                await asyncio.sleep(wait)
            else:
                self.late_ticks += 1
                await asyncio.sleep(0)
        else:
            await asyncio.sleep(0)
        return target
