"""RateLoop: ticks on an absolute grid, skips whole periods after a stall, changes rate.

A loaded machine may wake a tick late by more than a period; the loop then skips to the
grid, so these tests check "on the grid" (multiples of the period), never wall time.
"""

from __future__ import annotations

import asyncio
import itertools
import time

import pytest

from robotd.daemon.loops import RateLoop


async def _ticks(loop: RateLoop, n: int, on_tick=None) -> list[int]:
    out: list[int] = []
    async for t in loop:
        out.append(t)
        if on_tick is not None:
            on_tick(len(out))
        if len(out) == n:
            return out
    return out


async def test_ticks_lie_on_the_grid() -> None:
    loop = RateLoop(200.0)
    ticks = await _ticks(loop, 10)
    gaps = [b - a for a, b in itertools.pairwise(ticks)]
    assert all(g > 0 and g % 5_000_000 == 0 for g in gaps), gaps
    assert sum(g // 5_000_000 for g in gaps) == 9 + loop.skipped
    assert loop.ticks == 10 and loop.jitter.summary()["n"] == 10


async def test_a_stall_skips_periods_instead_of_bursting() -> None:
    offset = [0]
    loop = RateLoop(100.0, clock_ns=lambda: time.monotonic_ns() + offset[0])

    def stall(n: int) -> None:
        if n == 2:
            offset[0] += 55_000_000  # the clock jumps 5.5 periods, as after a stall

    ticks = await _ticks(loop, 4, stall)
    assert loop.skipped >= 4  # slots 30, 40, 50, 60 ms are gone; 70 ms runs (late)
    gaps = [b - a for a, b in itertools.pairwise(ticks)]
    assert all(g % 10_000_000 == 0 for g in gaps)  # still on the grid
    assert gaps[1] >= 50_000_000  # one jump over the stalled periods, no burst of ticks


async def test_set_rate_takes_effect_from_the_next_tick() -> None:
    loop = RateLoop(100.0)
    ticks = await _ticks(loop, 4, lambda n: loop.set_rate(400.0) if n == 2 else None)
    assert (ticks[2] - ticks[1]) % 2_500_000 == 0 and (ticks[3] - ticks[2]) % 2_500_000 == 0
    assert loop.period_ns == 2_500_000


def test_rate_must_be_positive() -> None:
    with pytest.raises(ValueError, match="> 0 Hz"):
        RateLoop(0.0)
    with pytest.raises(ValueError, match="> 0 Hz"):
        RateLoop(10.0).set_rate(-1.0)


async def test_spinning_never_wakes_before_the_deadline_and_yields_meanwhile() -> None:
    loop = RateLoop(100.0, spin_s=0.002)
    others = [0]

    async def neighbour() -> None:  # another task on the loop: it must keep running
        while True:
            others[0] += 1
            await asyncio.sleep(0)

    task = asyncio.create_task(neighbour())
    try:
        late_ms: list[float] = []
        async for tick in loop:
            late_ms.append((time.monotonic_ns() - tick) / 1e6)
            if len(late_ms) == 10:
                break
    finally:
        task.cancel()
    assert min(late_ms) >= 0.0  # the spin waits the deadline out, never returns early
    assert loop.spins > 0  # the last 2 ms were spun, not slept
    assert others[0] >= loop.spins // 2  # and the neighbour ran while we spun


def test_spin_must_be_shorter_than_a_period() -> None:
    with pytest.raises(ValueError, match="spin_s"):
        RateLoop(100.0, spin_s=0.01)


async def test_clear_ahead_steps_aside_for_a_tick_that_is_due() -> None:
    """Work that would hold the event loop across a deadline starts after that tick."""
    # 100 ms period: a 15 ms descheduling of this test must not make the next tick due.
    loop = RateLoop(10.0)
    order: list[str] = []
    first = asyncio.Event()

    async def ticker() -> None:
        async for _ in loop:
            order.append("tick")
            first.set()
            if loop.ticks == 3:
                return

    task = asyncio.create_task(ticker())
    await first.wait()
    # Right after a tick the next one is ~100 ms away: no waiting for a 5 ms block.
    t0 = time.monotonic()
    await loop.clear_ahead(0.005)
    assert time.monotonic() - t0 < 0.05 and loop.deferrals == 0
    # With a budget longer than the gap, the caller resumes only after the tick ran.
    before = loop.ticks
    await loop.clear_ahead(0.15)
    order.append("work")
    assert loop.ticks == before + 1 and loop.deferrals == 1
    assert order[-2:] == ["tick", "work"]
    await task


async def test_clear_ahead_does_not_wait_forever_for_a_stopped_loop() -> None:
    loop = RateLoop(100.0)
    await _ticks(loop, 1)  # a deadline is set, but no one iterates any more
    t0 = time.monotonic()
    await loop.clear_ahead(0.05)
    assert time.monotonic() - t0 < 0.5  # two periods, not forever
