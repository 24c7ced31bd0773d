"""Where an :class:`~firmware_iface.link.McuLink` puts what the MCU sends.

Two destinations, both filled from the transport's callback on the event loop (so
neither may block):

- :class:`RxQueue`, the bounded queue consumers read every decoded message from; a
  stalled consumer loses the oldest messages, never the newest, and a closed queue
  wakes every waiting consumer;
- :class:`ReplyWaiters`, the futures of requests waiting for one particular answer
  (IDENTITY with our nonce, HEARTBEAT_ACK with our token, CONFIG_ACK).
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator, Iterator

from firmware_iface import messages as m
from firmware_iface.errors import LinkDownError

ReplyKey = tuple[type[m.Message], int | None]  # (reply type, nonce or token)


class RxQueue:
    """Bounded FIFO of MCU messages; ``None`` inside it is the end-of-link mark."""

    def __init__(self, maxsize: int) -> None:
        self._queue: asyncio.Queue[m.Message | None] = asyncio.Queue(maxsize=maxsize)

    def put(self, msg: m.Message) -> bool:
        """Queue ``msg``; when full, drop the oldest first. Returns True if one was dropped."""
        dropped = self._queue.full()
        if dropped:
            self._queue.get_nowait()
        self._queue.put_nowait(msg)
        return dropped

    def close(self) -> None:
        """Mark the end: consumers get LinkDownError once the queue is drained of messages."""
        with contextlib.suppress(asyncio.QueueFull):
            self._queue.put_nowait(None)  # wakes a consumer blocked in get()

    async def get(self, timeout_s: float | None = None) -> m.Message:
        """The next message. Raises TimeoutError, or LinkDownError once closed."""
        async with asyncio.timeout(timeout_s):  # wait_for loses a cancel on Python 3.11
            msg = await self._queue.get()
        if msg is None:
            self._queue.put_nowait(None)  # keep waking other consumers
            raise LinkDownError("MCU link closed")
        return msg

    def get_nowait(self) -> m.Message | None:
        """The next queued message, or None when none is waiting (never blocks)."""
        try:
            msg = self._queue.get_nowait()
        except asyncio.QueueEmpty:
            return None
        if msg is None:
            self._queue.put_nowait(None)
        return msg

    def drain(self) -> list[m.Message]:
        """Every queued message, oldest first."""
        out = []
        while (msg := self.get_nowait()) is not None:
            out.append(msg)
        return out

    async def iterate(self) -> AsyncIterator[m.Message]:
        """Every message until the queue is closed."""
        while True:
            try:
                yield await self.get()
            except LinkDownError:
                return


class ReplyWaiters:
    """Futures keyed by (reply type, key): one outstanding request per key."""

    def __init__(self) -> None:
        self._waiters: dict[ReplyKey, asyncio.Future[m.Message]] = {}

    @contextlib.contextmanager
    def expect(
        self, reply: type[m.Message], key: int | None
    ) -> Iterator[asyncio.Future[m.Message]]:
        """A future that :meth:`resolve` completes with the matching reply; forgotten on exit."""
        fut: asyncio.Future[m.Message] = asyncio.get_running_loop().create_future()
        self._waiters[(reply, key)] = fut
        try:
            yield fut
        finally:
            self._waiters.pop((reply, key), None)

    def resolve(self, msg: m.Message, key: int | None) -> None:
        """Complete the request waiting for ``msg``'s type and ``key``, if there is one."""
        fut = self._waiters.get((type(msg), key))
        if fut is not None and not fut.done():
            fut.set_result(msg)

    def cancel_all(self) -> None:
        """Cancel every waiting request (the port went away)."""
        for fut in self._waiters.values():
            fut.cancel()
