"""CURVE on the command socket: the authorised client is served, everyone else is refused.

Loopback only (tests never bind a network interface): with keys configured the policy
turns CURVE on for any endpoint, so 127.0.0.1 shows the same handshake a LAN would.
"""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

import pytest
import zmq
import zmq.asyncio

from robotd.commands.keys import make_keys
from robotd.net.commands import CommandServer, request
from robotd.net.schema import Command
from robotd.net.security import ClientCurve, CommandSecurity

REFUSED_WAIT_S = 1.0  # a refused client simply never gets a reply


class Recorder:
    def __init__(self) -> None:
        self.seen: list[str] = []

    async def __call__(self, command: Command) -> dict[str, Any]:
        self.seen.append(command.name)
        return {"echo": command.name}


@pytest.fixture
def keys(tmp_path: Path) -> Path:
    make_keys(tmp_path, ["base"])
    # a stranger: a valid key pair that was never authorised
    make_keys(tmp_path / "other", ["stranger"])
    return tmp_path


async def _serve(keys: Path, ctx: zmq.asyncio.Context) -> tuple[CommandServer, Recorder]:
    rec = Recorder()
    sec = CommandSecurity(keys / "server.key_secret", keys / "clients")
    srv = CommandServer("tcp://127.0.0.1:*", rec, context=ctx, security=sec)
    return srv, rec


async def test_authorised_client_is_served_and_others_are_refused(keys: Path) -> None:
    ctx = zmq.asyncio.Context()
    srv, rec = await _serve(keys, ctx)
    task = asyncio.create_task(srv.serve())
    try:
        good = ClientCurve.from_files(keys / "server.key", keys / "base.key_secret")
        reply = await request(srv.endpoint, {"cmd": "status"}, context=ctx, curve=good)
        assert reply == {"v": 1, "ok": True, "echo": "status"}

        stranger = ClientCurve.from_files(
            keys / "server.key", keys / "other" / "stranger.key_secret"
        )
        with pytest.raises(TimeoutError):
            await request(
                srv.endpoint, {"cmd": "stop"}, context=ctx, curve=stranger,
                timeout_s=REFUSED_WAIT_S,
            )  # fmt: skip
        with pytest.raises(TimeoutError):  # no CURVE at all: the handshake cannot even start
            await request(srv.endpoint, {"cmd": "stop"}, context=ctx, timeout_s=REFUSED_WAIT_S)
        # a client that knows the right *server* key but forged its own: refused as well
        forged_pub, forged_sec = zmq.curve_keypair()
        forged = ClientCurve(good.server_public, forged_pub, forged_sec)
        with pytest.raises(TimeoutError):
            await request(
                srv.endpoint, {"cmd": "stop"}, context=ctx, curve=forged,
                timeout_s=REFUSED_WAIT_S,
            )  # fmt: skip

        assert rec.seen == ["status"], "a refused client's command reached the handler"
        assert srv.security.refused >= 2  # ZAP saw both unknown keys
        # the server still serves its client afterwards
        again = await request(srv.endpoint, {"cmd": "start"}, context=ctx, curve=good)
        assert again["ok"] and rec.seen == ["status", "start"]
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        srv.close()
        ctx.destroy(linger=0)


async def test_wrong_server_key_never_talks(keys: Path) -> None:
    """A client pinned to another robot's public key cannot be fooled into talking."""
    ctx = zmq.asyncio.Context()
    srv, rec = await _serve(keys, ctx)
    task = asyncio.create_task(srv.serve())
    try:
        make_keys(keys / "robot2", [])
        wrong = ClientCurve.from_files(keys / "robot2" / "server.key", keys / "base.key_secret")
        with pytest.raises(TimeoutError):
            await request(
                srv.endpoint, {"cmd": "start"}, context=ctx, curve=wrong,
                timeout_s=REFUSED_WAIT_S,
            )  # fmt: skip
        assert rec.seen == []
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        srv.close()
        ctx.destroy(linger=0)


async def test_close_stops_the_authenticator_so_a_new_server_can_start(keys: Path) -> None:
    ctx = zmq.asyncio.Context()
    try:
        srv, _ = await _serve(keys, ctx)
        srv.close()
        srv.close()  # idempotent
        srv2, _ = await _serve(keys, ctx)  # the ZAP endpoint was released
        srv2.close()
    finally:
        ctx.destroy(linger=0)
