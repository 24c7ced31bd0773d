"""Fixtures that keep the tests honest (STYLE.md point 6, after python-zeroconf).

- Any test that leaves a new thread running fails (a leaked grab thread or reader).
- Any asyncio test whose event loop is blocked for longer than BLOCKING_LIMIT_S fails:
  pyproject sets ``asyncio_debug = true``, so asyncio times every callback, and we turn
  its "slow callback" report into a failure.
"""

from __future__ import annotations

import asyncio
import asyncio.base_events
import logging
import threading
import time
from collections.abc import Iterator

import pytest

# asyncio's default is 0.1 s. The guard is for blocking calls (sleep, sync I/O, inference
# on the loop), which take far longer; on a shared 2-core machine the scheduler alone can
# hold a callback 0.1-0.2 s of wall time, so the limit sits above that noise.
BLOCKING_LIMIT_S = 0.25
THREAD_EXIT_GRACE_S = 2.0  # threads get this long to finish after a test before it fails


_original_set_debug = asyncio.base_events.BaseEventLoop.set_debug


def _set_debug_with_limit(self: asyncio.base_events.BaseEventLoop, enabled: bool) -> None:
    _original_set_debug(self, enabled)
    self.slow_callback_duration = BLOCKING_LIMIT_S


# pytest-asyncio enables debug on every test loop; this sets our limit at the same moment.
asyncio.base_events.BaseEventLoop.set_debug = _set_debug_with_limit  # type: ignore[method-assign]


class _SlowCallbackCatcher(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.reports: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        message = record.getMessage()
        if "took" in message and "seconds" in message:  # asyncio's slow-callback warning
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
