"""Polling for a condition in asyncio tests (HIL and reliability)."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable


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
