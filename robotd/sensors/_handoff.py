"""Wake asyncio waiters from a producer thread without ever blocking the event loop.

A grab or I2C thread calls :meth:`Notifier.notify` after it published new data (under its
own lock); coroutines ``await notifier.wait(timeout)`` and then look at the data again. Only
``loop.call_soon_threadsafe`` crosses the thread boundary, and only when someone waits, so
a producer with no consumer costs one lock per item.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading


class Notifier:
    """Thread-to-asyncio wake-up: any thread notifies, any loop waits."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._waiters: list[tuple[asyncio.AbstractEventLoop, asyncio.Future[None]]] = []

    def notify(self) -> None:
        """Wake every coroutine now waiting (callable from any thread)."""
        with self._lock:
            waiters, self._waiters = self._waiters, []
        for loop, fut in waiters:
            # A closed loop raises RuntimeError; its waiter is gone with it.
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(_resolve, fut)

    async def wait(self, timeout_s: float | None) -> bool:
        """Wait for the next :meth:`notify`; False when ``timeout_s`` passed first.

        Callers must re-check their condition after registering (see :meth:`waiter`) to avoid
        missing a notify that came between the check and the wait.
        """
        fut = self.waiter()
        return await self.wait_for(fut, timeout_s)

    def waiter(self) -> asyncio.Future[None]:
        """Register a future that the next :meth:`notify` resolves (call on the loop)."""
        loop = asyncio.get_running_loop()
        fut: asyncio.Future[None] = loop.create_future()
        with self._lock:
            self._waiters.append((loop, fut))
        return fut

    async def wait_for(self, fut: asyncio.Future[None], timeout_s: float | None) -> bool:
        """Await a future from :meth:`waiter`; False on timeout (the waiter is dropped)."""
        try:
            async with asyncio.timeout(timeout_s):
                await asyncio.shield(fut)
            return True
        except TimeoutError:
            self._discard(fut)
            return False
        except asyncio.CancelledError:
            self._discard(fut)
            raise

    def _discard(self, fut: asyncio.Future[None]) -> None:
        with self._lock:
            self._waiters = [(lp, f) for lp, f in self._waiters if f is not fut]
        if not fut.done():
            fut.cancel()


def _resolve(fut: asyncio.Future[None]) -> None:
    if not fut.done():
        fut.set_result(None)
