"""robotd.net.commands.send_when_ready: a send the socket refuses at first goes out once a
peer is there, and a deadline around it still ends it."""

from __future__ import annotations

import asyncio
import socket

import pytest
import zmq
import zmq.asyncio

from robotd.net.commands import send_when_ready


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def test_a_refused_send_goes_out_once_a_peer_listens() -> None:
    ctx = zmq.asyncio.Context()
    ep = f"tcp://127.0.0.1:{_free_port()}"
    req = ctx.socket(zmq.REQ)
    req.setsockopt(zmq.IMMEDIATE, 1)  # no queue before the connection: sends are refused
    req.setsockopt(zmq.LINGER, 0)
    req.connect(ep)
    rep = ctx.socket(zmq.REP)
    rep.setsockopt(zmq.LINGER, 0)
    try:
        with pytest.raises(zmq.Again):
            await req.send(b"x", flags=zmq.DONTWAIT)  # the state the helper must wait out
        sending = asyncio.create_task(send_when_ready(req, b"hello"))
        await asyncio.sleep(0.1)
        assert not sending.done()
        rep.bind(ep)
        async with asyncio.timeout(5.0):
            await sending
            assert await rep.recv() == b"hello"
    finally:
        req.close(linger=0)
        rep.close(linger=0)
        ctx.term()


async def test_a_deadline_ends_a_send_nobody_takes() -> None:
    ctx = zmq.asyncio.Context()
    req = ctx.socket(zmq.REQ)
    req.setsockopt(zmq.IMMEDIATE, 1)
    req.setsockopt(zmq.LINGER, 0)
    req.connect(f"tcp://127.0.0.1:{_free_port()}")
    try:
        with pytest.raises(TimeoutError):
            async with asyncio.timeout(0.2):
                await send_when_ready(req, b"lost")
    finally:
        req.close(linger=0)
        ctx.term()
