"""The monitor commands a robot whose command socket uses CURVE (docs/SECURITY.md).

The robot side is the daemon's own :class:`robotd.net.commands.CommandServer` with keys
from ``robotd keys``; the monitor side is built from the CLI options, as `robotd monitor`
builds it. Loopback only: with keys configured the server uses CURVE on any endpoint.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import aiohttp
import pytest
import zmq
import zmq.asyncio

from robotd.cli import main
from robotd.commands.keys import make_keys
from robotd.commands.monitor import curves_from_args
from robotd.errors import ConfigError
from robotd.monitor.server import MonitorServer
from robotd.net.commands import CommandServer
from robotd.net.schema import Command
from robotd.net.security import ClientCurve, CommandSecurity

REFUSED_WAIT_S = 0.5  # a refused client simply never gets a reply


class Recorder:
    """The robot's command handler: answers everything, remembers what reached it."""

    def __init__(self) -> None:
        self.seen: list[str] = []

    async def __call__(self, command: Command) -> dict[str, Any]:
        self.seen.append(command.name)
        return {}


@pytest.fixture
def keys(tmp_path: Path) -> Path:
    make_keys(tmp_path, ["base"])
    make_keys(tmp_path / "other", ["stranger"])  # a valid pair the robot never authorised
    return tmp_path


@pytest.fixture
def curves(keys: Path) -> list[ClientCurve | None]:
    """r0: the authorised monitor; r1: no keys; r2: a stranger's keys."""
    good = curves_from_args(str(keys / "base.key_secret"), [str(keys / "server.key")], 1)
    stranger = curves_from_args(
        str(keys / "other" / "stranger.key_secret"), [str(keys / "server.key")], 1
    )
    return [good[0], None, stranger[0]]


@pytest.fixture
async def robot(keys: Path) -> AsyncIterator[tuple[CommandServer, Recorder]]:
    ctx = zmq.asyncio.Context()
    rec = Recorder()
    sec = CommandSecurity(keys / "server.key_secret", keys / "clients")
    srv = CommandServer("tcp://127.0.0.1:*", rec, context=ctx, security=sec)
    task = asyncio.create_task(srv.serve())
    try:
        yield srv, rec
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        srv.close()
        ctx.destroy(linger=0)


async def _command(ws: aiohttp.ClientWebSocketResponse, req_id: int, link: str, cmd: str) -> Any:
    await ws.send_json({"type": "command", "id": req_id, "link": link, "cmd": {"cmd": cmd}})
    async with asyncio.timeout(5.0):
        while True:
            msg = json.loads((await ws.receive()).data)
            if msg["type"] == "reply" and msg["id"] == req_id:
                return msg


async def test_a_curve_robot_takes_the_monitors_command_and_refuses_one_without_keys(
    robot: tuple[CommandServer, Recorder], curves: list[ClientCurve | None]
) -> None:
    srv, rec = robot
    pubs = ("tcp://127.0.0.1:9", "tcp://127.0.0.1:10", "tcp://127.0.0.1:11")  # nobody there
    async with (
        MonitorServer(
            [(pub, srv.endpoint) for pub in pubs],
            port=0,
            status_poll_s=600.0,  # one status each at start, then quiet
            command_timeout_s=REFUSED_WAIT_S,
            curves=curves,
        ) as monitor,
        aiohttp.ClientSession() as session,
        session.ws_connect(f"{monitor.url}ws") as ws,
    ):
        hello = json.loads((await ws.receive()).data)
        assert [lk["curve"] for lk in hello["links"]] == [True, False, True]
        ok = await _command(ws, 1, "r0", "start")
        assert ok["ok"] is True and ok["reply"] == {"v": 1, "ok": True}
        plain = await _command(ws, 2, "r1", "stop")
        assert plain["ok"] is False and "no reply" in plain["error"]
        assert "--curve-client-key" in plain["error"]  # the operator is told what is missing
        stranger = await _command(ws, 3, "r2", "stop")
        assert stranger["ok"] is False and "cmd_curve_clients" in stranger["error"]
    assert [c for c in rec.seen if c != "status"] == ["start"], "a refused command got through"
    assert srv.security.refused >= 1  # the stranger's key, refused by the ZAP handler


def test_curve_options_pair_with_robots_in_order(keys: Path) -> None:
    out = curves_from_args(str(keys / "base.key_secret"), ["", str(keys / "server.key")], 3)
    assert out[0] is None and isinstance(out[1], ClientCurve) and len(out) == 2
    assert (
        out[1].client_public == (keys / "clients" / "base.key").read_text().split('"')[1].encode()
    )
    assert curves_from_args(None, [], 2) == []
    with pytest.raises(ConfigError, match="2 --curve-server-key for 1 --connect"):
        curves_from_args(str(keys / "base.key_secret"), ["a", "b"], 1)


def _monitor(*extra: str) -> list[str]:
    return ["monitor", "--connect", "tcp://127.0.0.1:5556", *extra]


@pytest.mark.parametrize(
    ("argv", "why"),
    [
        (("--curve-server-key", "{k}/server.key"), "--curve-server-key needs --curve-client-key"),
        (("--curve-client-key", "{k}/base.key_secret"), "--curve-client-key needs the robot"),
        (
            ("--curve-client-key", "{k}/nope.key_secret", "--curve-server-key", "{k}/server.key"),
            "--curve-client-key = '{k}/nope.key_secret': no such file; `robotd keys",
        ),
        (
            ("--curve-client-key", "{k}/base.key", "--curve-server-key", "{k}/server.key"),
            "holds no secret key",
        ),
        (
            ("--curve-client-key", "{k}/base.key_secret", "--curve-server-key", "{k}/junk.key"),
            "--curve-server-key = '{k}/junk.key': not a CURVE certificate",
        ),
        (
            ("--curve-client-key", "{k}/base.key_secret", "--curve-server-key", "{k}/short.key"),
            "a key must be 40 Z85 characters",
        ),
    ],
)
def test_a_missing_or_bad_key_file_is_one_line_and_exit_78(
    keys: Path, capsys: pytest.CaptureFixture[str], argv: tuple[str, ...], why: str
) -> None:
    (keys / "junk.key").write_text("not a certificate\n")
    (keys / "short.key").write_text('metadata\ncurve\n    public-key = "abc"\n')
    assert main(_monitor(*(a.format(k=keys) for a in argv))) == 78
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert "robotd monitor: configuration error" in err and why.format(k=keys) in err
