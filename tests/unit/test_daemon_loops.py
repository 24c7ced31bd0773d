"""RateLoop: ticks on an absolute grid, skips whole periods after a stall, changes rate.

A loaded machine may wake a tick late by more than a period; the loop then skips to the
grid, so these tests check "on the grid" (multiples of the period), never wall time.
"""

from __future__ import annotations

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
