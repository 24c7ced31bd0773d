"""The link's receive side: the bounded message queue and the reply futures."""

from __future__ import annotations

import asyncio

import pytest

from firmware_iface import messages as m
from firmware_iface.errors import LinkDownError
from firmware_iface.link_rx import ReplyWaiters, RxQueue


def _ack(token: int) -> m.HeartbeatAck:
    return m.HeartbeatAck(token=token, mcu_time_us=1000 + token)


def _identity(nonce: int) -> m.Identity:
    return m.Identity(
        nonce=nonce, fw_major=1, fw_minor=0, fw_patch=0, board=1, ticks_per_rev=1024,
        watchdog_timeout_ms=200, capabilities=0, reset_cause=0,
    )  # fmt: skip


async def test_a_full_queue_drops_the_oldest_and_says_so() -> None:
    q = RxQueue(2)
    assert [q.put(_ack(i)) for i in range(4)] == [False, False, True, True]
    assert q.drain() == [_ack(2), _ack(3)]
    assert q.get_nowait() is None


async def test_close_wakes_every_consumer_after_the_queued_messages() -> None:
    q = RxQueue(4)
    q.put(_ack(1))
    waiters = [asyncio.create_task(q.get(timeout_s=1.0)) for _ in range(3)]
    await asyncio.sleep(0)
    q.close()
    results = await asyncio.gather(*waiters, return_exceptions=True)
    assert results[0] == _ack(1)
    assert all(isinstance(r, LinkDownError) for r in results[1:])
    assert q.get_nowait() is None and q.get_nowait() is None  # the end mark stays
    assert [msg async for msg in q.iterate()] == []


async def test_iterate_yields_in_order_until_closed() -> None:
    q = RxQueue(8)
    for i in range(3):
        q.put(_ack(i))
    q.close()
    assert [msg async for msg in q.iterate()] == [_ack(0), _ack(1), _ack(2)]
    with pytest.raises(TimeoutError):
        await RxQueue(1).get(timeout_s=0.01)


async def test_a_reply_resolves_only_the_request_with_its_type_and_key() -> None:
    replies = ReplyWaiters()
    with replies.expect(m.HeartbeatAck, 7) as fut7, replies.expect(m.HeartbeatAck, 8) as fut8:
        replies.resolve(_ack(7), 9)  # another token: nobody waits for it
        replies.resolve(_identity(7), 7)  # same key, other type
        assert not fut7.done() and not fut8.done()
        replies.resolve(_ack(7), 7)
        replies.resolve(_ack(7), 7)  # a duplicate answer is ignored
        assert fut7.result() == _ack(7) and not fut8.done()
        replies.cancel_all()
        assert fut8.cancelled()
    with replies.expect(m.HeartbeatAck, 7) as again:
        pass
    replies.resolve(_ack(7), 7)  # the request is gone: its future is not completed
    assert not again.done()
