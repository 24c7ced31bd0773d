"""robotd.monitor.links: one robot's stream and command socket, against the fake robot."""

from __future__ import annotations

import asyncio
import contextlib
import json
import socket
from collections.abc import AsyncIterator, Callable

import pytest
import zmq.asyncio

from robotd.client.commands import CommandClient, RobotUnreachableError
from robotd.monitor.links import LINK_OFFLINE_S, LINK_STALE_S, RobotLink
from tests.browser.fake_robot import FakeRobot


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
async def ctx() -> AsyncIterator[zmq.asyncio.Context]:
    c = zmq.asyncio.Context()
    yield c
    c.destroy(linger=0)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def eventually(check: Callable[[], bool], timeout_s: float = 5.0) -> None:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while not check():
        assert loop.time() < deadline, "condition not met in time"
        await asyncio.sleep(0.01)


def pose_bytes(seq: int, **change: object) -> bytes:
    msg = FakeRobot().pose()
    msg.update(seq=seq, **change)
    return json.dumps(msg).encode()


async def test_state_follows_the_age_of_the_last_message(ctx: zmq.asyncio.Context) -> None:
    clock = Clock()
    link = RobotLink("r0", "tcp://127.0.0.1:5556", "tcp://127.0.0.1:5557", ctx, clock=clock)
    assert link.check_state() == "waiting" and link.label == "tcp://127.0.0.1:5556"
    link.handle(b"pose", pose_bytes(0))
    assert link.check_state() == "online" and link.name == "robot1"
    clock.t += LINK_STALE_S + 0.01
    assert link.check_state() == "stale"
    clock.t += LINK_OFFLINE_S
    assert link.check_state() == "offline"
    link.handle(b"health", json.dumps(FakeRobot().health()).encode())
    assert link.check_state() == "online"
    texts = [e["text"] for e in link.events]
    assert texts == [
        "robot1: waiting -> online",
        "robot1: online -> stale",
        "robot1: stale -> offline",
        "robot1: offline -> online",
    ]
    assert [e["level"] for e in link.events] == ["info", "error", "error", "info"]
    summary = link.summary()
    assert summary["state"] == "online" and summary["health"]["motion"]["enabled"] is False
    assert summary["stats"]["n_pose"] == 1 and summary["stats"]["n_health"] == 1


async def test_bad_messages_are_counted_and_told_not_swallowed(ctx: zmq.asyncio.Context) -> None:
    link = RobotLink("r0", "tcp://127.0.0.1:5556", "tcp://127.0.0.1:5557", ctx, clock=Clock())
    link.handle(b"pose", pose_bytes(0))
    for _ in range(150):
        link.handle(b"pose", pose_bytes(1, theta="north"))
    link.handle(b"pose_debug", b"whatever")  # a prefix match of our subscription, not ours
    assert link.stats.n_bad == 150 and link.stats.n_other == 1 and link.stats.n_pose == 1
    errors = [e["text"] for e in link.events if e["level"] == "error"]
    # the first and the 100th: the operator hears of it without a flood
    assert len(errors) == 2
    assert "bad pose message (#1): field 'theta' must be a number" in errors[0]
    assert "(#100)" in errors[1]
    assert link.pose is not None and link.pose["theta"] != "north"  # the good one is kept


async def test_a_truth_is_kept_for_the_page_and_a_bad_one_counted(ctx: zmq.asyncio.Context) -> None:
    from robotd.net.schema import truth_message

    link = RobotLink("r0", "tcp://127.0.0.1:5556", "tcp://127.0.0.1:5557", ctx, clock=Clock())
    truth = truth_message(robot="r0", seq=0, t=1.0, x=1.0, y=2.0, theta=0.1, source="sim")
    link.handle(b"truth", json.dumps(truth).encode())
    link.handle(b"truth", json.dumps({**truth, "source": "guess"}).encode())
    assert link.truth == truth and link.stats.n_truth == 1 and link.stats.n_bad == 1
    assert any("bad truth message (#1)" in e["text"] for e in link.events)


async def test_a_restart_is_noticed_by_seq_going_back(ctx: zmq.asyncio.Context) -> None:
    link = RobotLink("r0", "tcp://127.0.0.1:5556", "tcp://127.0.0.1:5557", ctx, clock=Clock())
    link.handle(b"pose", pose_bytes(500))
    link.handle(b"pose", pose_bytes(0))
    assert link.stats.n_restarts == 1
    assert any("restarted (seq 500 -> 0)" in e["text"] for e in link.events)


async def test_commands_get_the_daemons_reply(ctx: zmq.asyncio.Context) -> None:
    async with FakeRobot(refuse={"start": "e-stop is pressed"}) as robot:
        client = CommandClient(robot.cmd_endpoint, ctx=ctx, timeout_s=2.0)
        reply = await client.request({"cmd": "set_rate", "hz": 4.0})
        assert reply == {"v": 1, "ok": True, "hz": 4.0}
        assert robot.rate_hz == 4.0
        refused = await client.request({"cmd": "start"})
        assert refused == {"v": 1, "ok": False, "error": "e-stop is pressed"}
        bad = await client.request({"cmd": "goto", "x": 1.0})
        assert bad["ok"] is False and "missing y" in bad["error"]
        assert [c["cmd"] for c in robot.commands()] == ["set_rate", "start", "goto"]


async def test_no_reply_is_an_error_and_the_next_request_finds_a_robot_that_came_back(
    ctx: zmq.asyncio.Context,
) -> None:
    port = free_port()
    client = CommandClient(f"tcp://127.0.0.1:{port}", ctx=ctx, timeout_s=0.3)
    with pytest.raises(
        RobotUnreachableError, match=r"no reply from tcp://127.0.0.1:\d+ within 0.3 s"
    ):
        await client.request({"cmd": "status"})
    async with FakeRobot(cmd_port=port) as robot:
        # a REQ that lost its reply is wedged for good; a fresh one per request is not
        reply = await client.request({"cmd": "start"})
        assert reply["ok"] is True and robot.enabled
    assert client.n_sent == 2 and client.n_failed == 1


async def test_the_stream_comes_back_after_the_robot_restarts(ctx: zmq.asyncio.Context) -> None:
    robot = FakeRobot(rate_hz=100.0)
    await robot.start()
    link = RobotLink("r0", robot.pub_endpoint, robot.cmd_endpoint, ctx)
    task = asyncio.create_task(link.run_stream())
    try:
        await eventually(lambda: link.stats.n_pose > 5 and link.stats.n_health > 0)
        assert link.state() == "online"
        await robot.close()
        n = link.stats.n_pose
        robot.x = 6.0
        await robot.start()  # same ports
        await eventually(lambda: link.stats.n_pose > n + 5)
        assert link.pose is not None and link.pose["x"] == 6.0
        assert link.stats.n_restarts == 1 and link.stats.n_bad == 0
        await link.poll_status()
        assert link.status is not None and link.status["ok"] and link.status_error is None
        await robot.close()
        link.commands.timeout_s = 0.2
        await link.poll_status()
        assert link.status_error is not None and "no reply" in link.status_error
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        await robot.close()
