"""robotd.client: a robot's streams as typed messages and its command socket, against the
fake robot (the monitor's test double) and a bare PUB socket."""

from __future__ import annotations

import asyncio
import json
import socket
import time

import pytest
import zmq
import zmq.asyncio

from robotd.client import (
    BadMessageError,
    Health,
    Pose,
    RobotClient,
    RobotUnreachableError,
    Truth,
    parse_message,
)
from robotd.net.schema import truth_message
from tests.browser.fake_robot import FakeRobot
from tests.waiting import within


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_messages_parse_into_their_types() -> None:
    robot = FakeRobot()
    pose = parse_message(b"pose", json.dumps(robot.pose()).encode())
    assert isinstance(pose, Pose) and len(pose.cov) == 9 and pose.robot == robot.pose()["robot"]
    truth = parse_message(
        "truth",
        json.dumps(
            truth_message(robot="r", seq=1, t=2.0, x=1, y=2, theta=3, source="sim")
        ).encode(),
    )
    assert truth == Truth("r", 1, 2.0, 1.0, 2.0, 3.0, "sim")
    health = parse_message(b"health", json.dumps(robot.health()).encode())
    assert isinstance(health, Health) and health.state in ("ok", "degraded", "failed")
    assert health.components
    with pytest.raises(BadMessageError, match="'x'"):
        parse_message(b"pose", json.dumps({**robot.pose(), "x": "left"}).encode())
    with pytest.raises(BadMessageError, match="not one this client reads"):
        parse_message(b"cnn", b"{}")


async def test_the_stream_yields_typed_messages_and_counts_bad_ones() -> None:
    ctx = zmq.asyncio.Context()
    pub = ctx.socket(zmq.PUB)
    port = pub.bind_to_random_port("tcp://127.0.0.1")
    try:
        async with RobotClient(f"tcp://127.0.0.1:{port}", context=ctx) as client:
            got: list[object] = []

            async def read() -> None:
                async for msg in client.messages("pose", "truth"):
                    got.append(msg)
                    if len(got) == 2:
                        return

            reader = asyncio.create_task(read())
            fake = FakeRobot()
            truth = truth_message(robot="r", seq=0, t=1.0, x=1, y=2, theta=0, source="sim")
            deadline = time.monotonic() + 5.0
            while not reader.done() and time.monotonic() < deadline:  # a SUB joins late
                await pub.send_multipart([b"pose", b'{"v": 1, "robot": "r", "seq": "x"}'])
                await pub.send_multipart([b"health", json.dumps(fake.health()).encode()])
                await pub.send_multipart([b"pose", json.dumps(fake.pose()).encode()])
                await pub.send_multipart([b"truth", json.dumps(truth).encode()])
                await asyncio.sleep(0.05)
            await within(reader, 1.0)
            assert [type(m) for m in got] == [Pose, Truth]  # health was not asked for
            assert client.bad >= 1 and "'seq'" in (client.last_error or "")
    finally:
        pub.close(linger=0)
        ctx.destroy(linger=0)


async def test_commands_get_the_reply_or_fail_at_their_deadline() -> None:
    robot = FakeRobot(refuse={"start": "e-stop is pressed"})
    async with robot, RobotClient(robot.pub_endpoint, robot.cmd_endpoint) as client:
        assert (await client.command({"cmd": "set_rate", "hz": 4.0}))["ok"] is True
        refused = await client.command({"cmd": "start"}, timeout_s=2.0)
        assert refused == {"v": 1, "ok": False, "error": "e-stop is pressed"}
    silent = f"tcp://127.0.0.1:{free_port()}"
    async with RobotClient(silent) as client:  # the command socket: the next port
        t0 = time.monotonic()
        with pytest.raises(RobotUnreachableError, match=r"within 0\.3 s"):
            await client.command({"cmd": "status"}, timeout_s=0.3)
        assert time.monotonic() - t0 < 2.0


def test_a_bad_endpoint_or_topic_is_refused_by_name() -> None:
    from robotd.errors import ConfigError

    with pytest.raises(ConfigError, match="tcp://HOST:PORT"):
        RobotClient("robot1:5556")
    client = RobotClient("tcp://127.0.0.1:5556")
    try:
        with pytest.raises(ValueError, match="not one of pose, health, truth"):
            asyncio.run(anext(client.messages("cnn")))  # type: ignore[arg-type]
    finally:
        client.close()
