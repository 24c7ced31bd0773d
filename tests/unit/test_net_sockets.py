"""The PUB socket and the command REP server over real TCP sockets on free ports."""

from __future__ import annotations

import asyncio
import contextlib
import json
from collections.abc import AsyncIterator
from typing import Any

import pytest
import zmq
import zmq.asyncio

from robotd.errors import CommandError, ConfigError
from robotd.net.commands import ZMQ_MAXMSGSIZE_BYTES, CommandServer, request
from robotd.net.publisher import Publisher
from robotd.net.schema import Command, CommandLimits
from tests.waiting import wait_for_condition, within

ANY_PORT = "tcp://127.0.0.1:*"


@pytest.fixture
async def ctx() -> AsyncIterator[zmq.asyncio.Context]:
    context = zmq.asyncio.Context()
    yield context
    context.destroy(linger=0)


class Recorder:
    """A handler that records what reached it, so tests can assert 'nothing changed'."""

    def __init__(self) -> None:
        self.seen: list[Command] = []

    async def __call__(self, command: Command) -> dict[str, Any]:
        self.seen.append(command)
        if command.name == "start" and len(self.seen) > 5:
            raise CommandError("refused for the test")
        if command.name == "stop":
            raise RuntimeError("bug")
        return {"echo": command.name, "args": command.args}


async def test_publisher_sends_topic_and_json(ctx: zmq.asyncio.Context) -> None:
    with Publisher(ANY_PORT, context=ctx) as pub:
        sub = ctx.socket(zmq.SUB)
        sub.setsockopt(zmq.LINGER, 0)
        sub.connect(pub.endpoint)
        sub.subscribe(b"pose")
        got: list[list[bytes]] = []
        for i in range(100):  # PUB/SUB slow joiner: publish until the subscription is live
            pub.publish(b"pose", {"v": 1, "seq": i})
            pub.publish(b"health", {"v": 1})
            try:
                got.append(await within(sub.recv_multipart(), 0.05))
                break
            except TimeoutError:
                continue
        sub.close()
        assert got, "subscriber received nothing"
        topic, payload = got[0]
        assert topic == b"pose"
        assert json.loads(payload)["v"] == 1
        assert pub.sent["pose"] >= 1 and pub.sent["health"] >= 1


async def test_publisher_never_blocks_without_subscribers(ctx: zmq.asyncio.Context) -> None:
    with Publisher(ANY_PORT, context=ctx) as pub:
        for i in range(2000):
            pub.publish(b"pose", {"seq": i})
        assert pub.sent["pose"] == 2000
    pub.publish(b"pose", {"seq": 0})  # after close: ignored, not an error


def test_publisher_bind_conflict_is_a_config_error() -> None:
    ctx = zmq.asyncio.Context()
    try:
        with Publisher(ANY_PORT, context=ctx) as first, pytest.raises(ConfigError, match="bind"):
            Publisher(first.endpoint, context=ctx)
    finally:
        ctx.destroy(linger=0)


@pytest.fixture
async def server(ctx: zmq.asyncio.Context) -> AsyncIterator[tuple[CommandServer, Recorder]]:
    rec = Recorder()
    srv = CommandServer(ANY_PORT, rec, limits=CommandLimits(), context=ctx)
    task = asyncio.create_task(srv.serve())
    yield srv, rec
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    srv.close()


async def test_good_command_reaches_the_handler(server, ctx) -> None:
    srv, rec = server
    reply = await request(srv.endpoint, {"cmd": "goto", "x": 1, "y": 2}, context=ctx)
    assert reply == {"v": 1, "ok": True, "echo": "goto", "args": {"x": 1.0, "y": 2.0}}
    assert [c.name for c in rec.seen] == ["goto"]


@pytest.mark.parametrize(
    "raw",
    [
        b"{",
        b'"status"',
        b'{"cmd": "explode"}',
        b'{"cmd": "goto", "x": "a", "y": 0}',
        b'{"cmd": "goto", "x": -50, "y": 0}',
        b'{"cmd": "set_rate", "hz": 5000}',
        b'{"cmd": "status", "pad": "' + b"x" * 5000 + b'"}',
        b"[" * 2000 + b"]" * 2000,  # once a RecursionError that ended the serving task
        b'{"cmd": "st\xffatus"}',
        b'{"cmd": "goto", "x": Infinity, "y": 0}',
    ],
)
async def test_malformed_commands_get_an_error_and_change_nothing(server, ctx, raw) -> None:
    srv, rec = server
    reply = await request(srv.endpoint, raw, context=ctx)
    assert reply["ok"] is False
    assert reply["v"] == 1
    assert isinstance(reply["error"], str) and reply["error"]
    assert rec.seen == []
    assert srv.refused == 1
    # and the server still answers the next request
    assert (await request(srv.endpoint, {"cmd": "status"}, context=ctx))["ok"] is True


async def test_multipart_request_is_refused(server, ctx) -> None:
    srv, rec = server
    sock = ctx.socket(zmq.REQ)
    sock.setsockopt(zmq.LINGER, 0)
    sock.connect(srv.endpoint)
    await sock.send_multipart([b'{"cmd": "status"}', b"second"])
    reply = json.loads(await within(sock.recv(), 2.0))
    sock.close()
    assert reply["ok"] is False and "one frame" in reply["error"]
    assert rec.seen == []


async def test_huge_frame_is_dropped_by_zmq_and_the_server_lives_on(server, ctx) -> None:
    srv, rec = server
    sock = ctx.socket(zmq.REQ)
    sock.setsockopt(zmq.LINGER, 0)
    sock.connect(srv.endpoint)
    await sock.send(b"x" * (ZMQ_MAXMSGSIZE_BYTES + 1))
    with pytest.raises(TimeoutError):  # ZeroMQ disconnects the peer instead of buffering it
        await within(sock.recv(), 0.3)
    sock.close()
    assert rec.seen == []
    assert (await request(srv.endpoint, {"cmd": "status"}, context=ctx))["ok"] is True


async def test_handler_refusal_and_bug_become_error_replies(server, ctx, caplog) -> None:
    srv, _rec = server
    for _ in range(5):
        await request(srv.endpoint, {"cmd": "status"}, context=ctx)
    refused = await request(srv.endpoint, {"cmd": "start"}, context=ctx)
    assert refused == {"v": 1, "ok": False, "error": "start: refused for the test"}
    bug = await request(srv.endpoint, {"cmd": "stop"}, context=ctx)
    assert bug["ok"] is False and "internal error" in bug["error"] and "bug" in bug["error"]
    assert "command stop failed" in caplog.text
    assert (await request(srv.endpoint, {"cmd": "status"}, context=ctx))["ok"] is True


async def test_request_times_out_without_a_server(ctx) -> None:
    with pytest.raises(TimeoutError):
        await request("tcp://127.0.0.1:1", {"cmd": "status"}, timeout_s=0.1, context=ctx)


async def test_whatever_handling_raises_is_answered_and_the_server_serves_on(
    ctx, caplog, monkeypatch
) -> None:
    """The net under handle_request: an exception it lets out (here a parser that raises
    RecursionError, as the JSON decoder once did) is an error reply, not a dead task."""
    import robotd.net.commands as commands_module

    def broken_parse(raw: bytes, limits: CommandLimits) -> Command:
        raise RecursionError("maximum recursion depth exceeded")

    rec = Recorder()
    srv = CommandServer(ANY_PORT, rec, limits=CommandLimits(), context=ctx)
    task = asyncio.create_task(srv.serve())
    try:
        monkeypatch.setattr(commands_module, "parse_command", broken_parse)
        reply = await request(srv.endpoint, {"cmd": "status"}, context=ctx)
        assert reply == {"v": 1, "ok": False, "error": "internal error: RecursionError"}
        assert srv.internal_errors == 1 and not task.done()
        monkeypatch.undo()
        assert (await request(srv.endpoint, {"cmd": "status"}, context=ctx))["ok"] is True
        assert "could not be handled" in caplog.text
    finally:
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        srv.close()


FLOOD = 3000


async def test_a_pipelining_peer_cannot_starve_another_peers_command(server, ctx) -> None:
    """ROUTER fair-queues its peers: with thousands of one peer's requests queued, another
    peer's command is served after a handful of them, not after the backlog."""
    srv, rec = server
    flooder = ctx.socket(zmq.DEALER)
    flooder.setsockopt(zmq.LINGER, 0)
    flooder.setsockopt(zmq.SNDHWM, 0)
    flooder.setsockopt(zmq.RCVHWM, 0)
    flooder.connect(srv.endpoint)
    for i in range(FLOOD):
        await flooder.send_multipart([b"", b'{"cmd": "status", "flood": %d}' % i])
        if i % 100 == 99:
            await asyncio.sleep(0)  # zmq.asyncio sends without suspending
    await wait_for_condition(  # the backlog is arriving at the server
        lambda: srv.served + srv.refused >= 50, 10.0, "the flood reaching the server"
    )
    before = srv.served + srv.refused
    reply = await request(srv.endpoint, {"cmd": "status"}, context=ctx, timeout_s=10.0)
    handled_meanwhile = srv.served + srv.refused - before
    assert reply["ok"] is True
    backlog = FLOOD - before
    assert backlog > 1000, f"the flood was served before the probe was sent ({before})"
    print(f"\n{handled_meanwhile} of a {backlog}-request backlog served before the probe")
    assert handled_meanwhile <= 20, (
        f"{handled_meanwhile} flood requests were served before the other peer's command"
    )
    assert [c.name for c in rec.seen] == ["status"]  # the flood is all malformed
    got = 0
    with contextlib.suppress(TimeoutError):
        while got < FLOOD:
            _empty, raw = await within(flooder.recv_multipart(), 5.0)
            assert json.loads(raw)["ok"] is False
            got += 1
            if got % 100 == 0:
                await asyncio.sleep(0)
    flooder.close(linger=0)
    assert got == FLOOD


def test_the_serving_budget_sleeps_out_a_window_once_its_share_is_spent() -> None:
    from robotd.net.commands import ServingBudget

    budget = ServingBudget(0.3, window_s=0.01)
    budget.spent(100.0, 0.002)
    assert budget.pause_s(100.0) == 0.0  # 2 of the window's 3 ms
    budget.spent(100.002, 0.0015)
    assert budget.pause_s(100.0035) == pytest.approx(0.0065)  # spent: sleep to 100.01
    budget.spent(100.011, 0.0001)  # a new window
    assert budget.pause_s(100.011) == 0.0
    assert ServingBudget(1.0).pause_s(0.0) == 0.0
    with pytest.raises(ValueError, match="share"):
        ServingBudget(0.0)


PIPELINED = 64


async def test_queued_requests_are_served_in_one_turn_of_the_loop(ctx, monkeypatch) -> None:
    """A backlog is answered a turn at a time, not a request per turn of the event loop:
    on a busy loop the latter is tens of requests a second however cheap each one is.
    The turn's cap is lifted here, so the count does not depend on the machine's speed."""
    import robotd.net.commands as commands

    monkeypatch.setattr(commands, "TURN_MAX_S", 10.0)
    srv = CommandServer(ANY_PORT, Recorder(), limits=CommandLimits(), context=ctx,
                        serving_share=1.0)  # fmt: skip
    peer = ctx.socket(zmq.DEALER)
    peer.setsockopt(zmq.LINGER, 0)
    peer.connect(srv.endpoint)
    for i in range(PIPELINED):
        await peer.send_multipart([b"", b'{"cmd": "nope", "n": %d}' % i])
    await wait_for_condition(srv._queued, 5.0, "the requests reaching the server")
    await asyncio.sleep(0.05)  # the rest of the burst arrives with the first
    turns = 0

    async def count_turns() -> None:
        nonlocal turns
        while srv.refused < PIPELINED:
            turns += 1
            await asyncio.sleep(0)

    ticker = asyncio.create_task(count_turns())
    serving = asyncio.create_task(srv.serve())
    try:
        await within(asyncio.shield(ticker), 10.0)
        turns_taken = turns
    finally:
        for task in (ticker, serving):
            task.cancel()
        await asyncio.gather(ticker, serving, return_exceptions=True)
        peer.close(linger=0)
        srv.close()
    assert turns_taken <= PIPELINED // 4, f"{PIPELINED} queued requests took {turns_taken} turns"
