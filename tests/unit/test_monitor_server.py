"""robotd.monitor.server: HTTP, the WebSocket protocol, commands through to the robot."""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator
from typing import Any

import aiohttp
import pytest

from robotd.errors import RobotdError
from robotd.monitor.server import MonitorServer
from tests.browser.fake_robot import FakeRobot


@pytest.fixture
async def robot() -> AsyncIterator[FakeRobot]:
    async with FakeRobot(rate_hz=100.0) as r:
        yield r


@pytest.fixture
async def server(robot: FakeRobot) -> AsyncIterator[MonitorServer]:
    async with MonitorServer(
        [(robot.pub_endpoint, robot.cmd_endpoint), ("tcp://127.0.0.1:9", "tcp://127.0.0.1:9")],
        port=0,
        push_rate_hz=20.0,
        status_poll_s=0.2,
        command_timeout_s=0.3,
    ) as srv:
        yield srv


@pytest.fixture
async def session() -> AsyncIterator[aiohttp.ClientSession]:
    async with aiohttp.ClientSession() as s:
        yield s


async def receive(ws: aiohttp.ClientWebSocketResponse, kind: str, timeout_s: float = 3.0) -> Any:
    """The next message of type ``kind`` (others are skipped)."""
    async with asyncio.timeout(timeout_s):
        while True:
            msg = json.loads((await ws.receive()).data)
            if msg["type"] == kind:
                return msg


async def test_the_page_and_its_files_are_served_with_a_strict_policy(
    server: MonitorServer, session: aiohttp.ClientSession
) -> None:
    async with session.get(server.url) as r:
        assert r.status == 200 and r.content_type == "text/html"
        assert "default-src 'self'" in r.headers["Content-Security-Policy"]
        html = await r.text()
    for name in ("monitor.js", "mapview.js", "panel.js", "monitor.css"):
        assert f"/static/{name}" in html
        async with session.get(f"{server.url}static/{name}") as r:
            assert r.status == 200
            assert r.content_type in ("text/javascript", "text/css")
    async with session.get(f"{server.url}static/secret.py") as r:
        assert r.status == 404
    async with session.get(f"{server.url}api/state") as r:
        state = await r.json()
    assert state["map"]["name"] == "krsbi"
    assert [lk["id"] for lk in state["links"]] == ["r0", "r1"]


async def test_hello_then_poses_at_the_push_rate(
    server: MonitorServer, session: aiohttp.ClientSession
) -> None:
    async with session.ws_connect(f"{server.url}ws") as ws:
        hello = json.loads((await ws.receive()).data)
        assert hello["type"] == "hello" and hello["map"]["kind"] == "field"
        assert hello["trail_s"] > 0
        first = await receive(ws, "poses")
        assert first["poses"]["r0"]["robot"] == "robot1"
        loop = asyncio.get_running_loop()
        t0, seqs = loop.time(), []
        while loop.time() - t0 < 1.0:
            seqs.append((await receive(ws, "poses"))["poses"]["r0"]["seq"])
    # the robot publishes at 100 Hz; the page gets the newest pose at <= 20 Hz
    assert 5 <= len(seqs) <= 22
    assert seqs == sorted(seqs) and seqs[-1] - seqs[0] > 2 * len(seqs)


async def test_a_command_reaches_the_robot_and_the_reply_comes_back(
    server: MonitorServer, robot: FakeRobot, session: aiohttp.ClientSession
) -> None:
    async with session.ws_connect(f"{server.url}ws") as ws:
        await ws.send_json({"type": "command", "id": 7, "link": "r0", "cmd": {"cmd": "start"}})
        reply = await receive(ws, "reply")
        assert reply == {
            "type": "reply",
            "id": 7,
            "link": "r0",
            "cmd": {"cmd": "start"},
            "ok": True,
            "reply": {"v": 1, "ok": True},
        }
        assert robot.enabled
        goto = {"cmd": "goto", "x": 99.0, "y": 1.0}
        await ws.send_json({"type": "command", "id": 8, "link": "r0", "cmd": goto})
        reply = await receive(ws, "reply")
        assert reply["ok"] is False and "x = 99 m is out of range" in reply["error"]
        link = await receive(ws, "link")
        while not any("refused" in e["text"] for e in link["events"]):
            link = await receive(ws, "link")
        texts = [e["text"] for e in link["events"]]
        assert "robot1: goto refused: x = 99 m is out of range [-0.625, 7.375]" in texts


async def test_requests_outside_the_contract_are_refused_before_any_robot(
    server: MonitorServer, robot: FakeRobot, session: aiohttp.ClientSession
) -> None:
    async with session.ws_connect(f"{server.url}ws") as ws:
        for bad, why in (
            ("not json", "Expecting value"),
            (json.dumps({"type": "hello"}), "expected a 'command'"),
            (json.dumps({"type": "command", "link": "r9", "cmd": {"cmd": "start"}}), "r9"),
            (json.dumps({"type": "command", "link": "r0", "cmd": {"cmd": "format"}}), "format"),
        ):
            await ws.send_str(bad)
            reply = await receive(ws, "reply")
            assert reply["ok"] is False and reply["id"] is None and why in reply["error"]
    assert [c["cmd"] for c in robot.commands() if c["cmd"] != "status"] == []


async def test_an_unreachable_robot_is_an_error_reply(
    server: MonitorServer, session: aiohttp.ClientSession
) -> None:
    async with session.ws_connect(f"{server.url}ws") as ws:
        await ws.send_json({"type": "command", "id": 1, "link": "r1", "cmd": {"cmd": "stop"}})
        reply = await receive(ws, "reply")
    assert reply["ok"] is False and "no reply from tcp://127.0.0.1:9 within 0.3 s" in reply["error"]
    assert server.links["r1"].status_error is not None


async def test_another_sites_page_may_not_open_the_websocket(
    server: MonitorServer, session: aiohttp.ClientSession
) -> None:
    with pytest.raises(aiohttp.WSServerHandshakeError) as err:
        await session.ws_connect(f"{server.url}ws", origin="http://evil.example")
    assert err.value.status == 403
    host = server.url.split("/")[2]
    async with session.ws_connect(f"{server.url}ws", origin=f"http://{host}") as ws:
        assert json.loads((await ws.receive()).data)["type"] == "hello"


async def test_a_taken_port_is_a_clear_error(server: MonitorServer) -> None:
    other = MonitorServer([], port=server.port)
    with pytest.raises(RobotdError, match=f"cannot serve on 127.0.0.1:{server.port}.*--port"):
        await other.start()
    await other.close()
