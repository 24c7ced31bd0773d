"""Fixtures that keep the tests honest (after python-zeroconf's).

- Any test that leaves a new thread running fails (a leaked grab thread or reader).
- Any asyncio test whose event loop is blocked for longer than BLOCKING_LIMIT_S fails:
  pyproject sets ``asyncio_debug = true``, so asyncio times every callback, and we turn
  its "slow callback" report into a failure — unless the whole process was stalled at
  the time: a probe thread (tests/host_stalls.py) that sleeps 10 ms at a time and notes
  each wake-up that came far too late (the VM or the scheduler held every thread, not a
  blocking call on the loop; a blocking call that releases the GIL — sleep, I/O — leaves
  the probe on time).
"""

from __future__ import annotations

import asyncio
import asyncio.base_events
import logging
import re
import threading
import time
from collections.abc import Iterator

import pytest

from tests.host_stalls import BLOCKING_LIMIT_S, HostStalls

THREAD_EXIT_GRACE_S = 2.0  # threads get this long to finish after a test before it fails


_original_set_debug = asyncio.base_events.BaseEventLoop.set_debug


def _set_debug_with_limit(self: asyncio.base_events.BaseEventLoop, enabled: bool) -> None:
    _original_set_debug(self, enabled)
    self.slow_callback_duration = BLOCKING_LIMIT_S


# pytest-asyncio enables debug on every test loop; this sets our limit at the same moment.
asyncio.base_events.BaseEventLoop.set_debug = _set_debug_with_limit  # type: ignore[method-assign]


STALL_PROBE_PERIOD_S = 0.01
PROCESS_STALLS = HostStalls(sample_s=STALL_PROBE_PERIOD_S, keep=256)
PROCESS_STALLS.start_thread("test-stall-probe")


class _SlowCallbackCatcher(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.reports: list[str] = []
        self.stalls: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        message = record.getMessage()
        took = re.search(r" took ([0-9.]+) seconds", message)
        if took is None:  # not asyncio's slow-callback warning
            return
        # The probe's wake-up may come just after the report: give it a moment.
        end = time.monotonic()
        time.sleep(2 * STALL_PROBE_PERIOD_S)
        if PROCESS_STALLS.covered(end, float(took.group(1))):
            self.stalls.append(message)
        else:
            self.reports.append(message)


@pytest.fixture(autouse=True)
def _fail_on_leaked_threads() -> Iterator[None]:
    before = set(threading.enumerate())
    yield
    deadline = time.monotonic() + THREAD_EXIT_GRACE_S
    while True:
        leaked = [
            t
            for t in threading.enumerate()
            if t not in before
            and t.is_alive()
            and not t.name.startswith(("asyncio_", "ThreadPoolExecutor"))
        ]
        if not leaked or time.monotonic() > deadline:
            break
        time.sleep(0.02)
    if leaked:
        pytest.fail(f"test leaked threads: {[t.name for t in leaked]}")


@pytest.fixture(autouse=True)
def _fail_on_blocked_loop() -> Iterator[None]:
    catcher = _SlowCallbackCatcher()
    logger = logging.getLogger("asyncio")
    logger.addHandler(catcher)
    try:
        yield
    finally:
        logger.removeHandler(catcher)
    if catcher.reports:
        pytest.fail("event loop was blocked: " + "; ".join(catcher.reports))
    for message in catcher.stalls:  # said, not failed: the whole process was held
        print(f"process stall (not a blocked loop): {message[:160]}")
