"""Polling for a condition in asyncio tests (HIL and reliability)."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable
from typing import TypeVar

T = TypeVar("T")


async def wait_for_condition(
    predicate: Callable[[], bool], timeout_s: float, what: str = "condition"
) -> float:
    """Wait for ``predicate``; the seconds it took (AssertionError naming ``what`` on timeout)."""
    t0 = time.monotonic()
    while not predicate():
        if time.monotonic() - t0 > timeout_s:
            raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")
        await asyncio.sleep(0.02)
    return time.monotonic() - t0


async def within(aw: Awaitable[T], timeout_s: float) -> T:
    """``await aw``, TimeoutError after ``timeout_s`` (the awaited task is cancelled then).

    What ``asyncio.wait_for`` does, without its Python 3.11 flaw: a cancel that arrives in
    the loop turn the awaited thing completes in is swallowed, and a test's teardown then
    waits on a task that goes on (the project bans it: pyproject.toml, TID251).
    """
    async with asyncio.timeout(timeout_s):
        return await aw
