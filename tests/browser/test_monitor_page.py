"""The map page in a real headless Chromium, against the fake robot (tests/browser/fake_robot.py).

The robot and `robotd monitor` each run in their own process, as they do in the field;
the test's own loop holds only Playwright and the test.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import AsyncIterator, Callable
from typing import Any

import pytest

from robotd.net.commands import request
from tests.browser import processes
from tests.browser.processes import FakeRobotProcess

pytestmark = pytest.mark.browser

WAIT_MS = 5000


@pytest.fixture
async def robot() -> AsyncIterator[FakeRobotProcess]:
    async with processes.fake_robot() as r:
        yield r


@pytest.fixture
async def monitor(robot: FakeRobotProcess) -> AsyncIterator[str]:
    """`robotd monitor` in its own process, for the fake robot; yields the page's URL."""
    async with processes.monitor(
        [(robot.pub_endpoint, robot.cmd_endpoint)], "--status-period", "0.5"
    ) as (url, _):
        yield url


async def eventually(check: Callable[[], bool], timeout_s: float = 5.0) -> None:
    deadline = asyncio.get_running_loop().time() + timeout_s
    while not check():
        assert asyncio.get_running_loop().time() < deadline, "condition not met in time"
        await asyncio.sleep(0.02)


async def robot_pose(robot: FakeRobotProcess) -> dict[str, Any]:
    """Where the robot says it is: its own answer to ``status``."""
    reply = await request(robot.cmd_endpoint, {"cmd": "status"}, timeout_s=2.0)
    return dict(reply["pose"])


async def wait_js(page: Any, expression: str, timeout_s: float = WAIT_MS / 1000) -> None:
    """Poll a JS expression until true. (page.wait_for_function evaluates strings with eval,
    which the page's Content-Security-Policy rightly forbids; page.evaluate is not eval.)"""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while not await page.evaluate(expression):
        assert loop.time() < deadline, f"{expression} not true within {timeout_s} s"
        await asyncio.sleep(0.05)


async def open_page(page: Any, url: str) -> None:
    await page.goto(url)
    await wait_js(page, "!!(window.monitor && window.monitor.connected())")


async def canvas_rgb(page: Any, x_m: float, y_m: float) -> list[int]:
    """The colour the map canvas shows at field point (x_m, y_m)."""
    return await page.evaluate(
        """([x, y]) => {
            const v = window.monitor.view;
            const [sx, sy] = v.toScreen(x, y);
            const dpr = window.devicePixelRatio || 1;
            const d = v.ctx.getImageData(Math.round(sx * dpr), Math.round(sy * dpr), 1, 1).data;
            return [d[0], d[1], d[2]];
        }""",
        [x_m, y_m],
    )


async def test_page_loads_and_draws_the_field_to_scale(page: Any) -> None:
    # Nothing listens on these ports: the page must still load and say so.
    async with processes.monitor(
        [("tcp://127.0.0.1:9", "tcp://127.0.0.1:9")],
        *("--status-period", "0.3", "--command-timeout", "0.3"),
    ) as (url, _):
        await open_page(page, url)
        assert await page.title() == "robotd monitor"
        assert await page.inner_text("#map-name") == "field: krsbi"
        card = page.locator(".robot[data-link=r0]")
        await card.locator(".state").filter(has_text="waiting").wait_for(timeout=WAIT_MS)
        # the command socket does not answer: the operator sees why, on the card and in the log
        await (
            card.locator(".status.error").filter(has_text="no reply from").wait_for(timeout=WAIT_MS)
        )
        await page.locator("#events li.error").first.wait_for(timeout=WAIT_MS)
        # carpet green outside the lines, white on the halfway line (y = 4.5 m), to scale
        r, g, b = await canvas_rgb(page, 1.0, 2.3)
        assert g > 80 and g > r + 30 and g > b + 30, (r, g, b)
        r, g, b = await canvas_rgb(page, 1.5, 4.5)
        assert min(r, g, b) > 200, (r, g, b)
        scale = await page.evaluate("window.monitor.view.scale")
        x0, _ = await page.evaluate("window.monitor.view.toScreen(0, 0)")
        x1, _ = await page.evaluate("window.monitor.view.toScreen(6.75, 0)")
        assert x1 - x0 == pytest.approx(6.75 * scale)
        assert page.js_errors == []


async def test_the_marker_room_view_draws_the_reports_room_and_markers(page: Any) -> None:
    async with processes.monitor(
        [("tcp://127.0.0.1:9", "tcp://127.0.0.1:9")], "--map", "room", "--command-timeout", "0.3"
    ) as (url, _):
        await open_page(page, url)
        assert await page.inner_text("#map-name") == "room: room"
        assert await page.locator("#cells-toggle").is_hidden()  # no CNN cells in the room
        scale = await page.evaluate("window.monitor.view.scale")
        # marker #0 hangs on the wall y = 0 at x = 3 m, facing +y: a black bar on the wall
        r, g, b = await canvas_rgb(page, 3.0, 2.0 / scale)
        assert max(r, g, b) < 40, (r, g, b)
        # the room floor beside it is not black, the wall line is white
        assert max(await canvas_rgb(page, 2.0, 1.0)) > 30
        assert min(await canvas_rgb(page, 1.0, 0.0)) > 200
        assert page.js_errors == []


async def test_robot_appears_moves_and_goes_where_the_map_is_clicked(
    page: Any, robot: FakeRobotProcess, monitor: str
) -> None:
    await open_page(page, monitor)
    card = page.locator(".robot[data-link=r0]")
    await card.locator(".name").filter(has_text="robot1").wait_for(timeout=WAIT_MS)
    await card.locator(".state").filter(has_text="online").wait_for(timeout=WAIT_MS)
    await (
        card.locator(".pose")
        .filter(has_text="x 3.38 m  y 4.50 m  θ 90.0°")
        .wait_for(timeout=WAIT_MS)
    )
    # health of each component is on the card
    await card.locator("table.health td").filter(has_text="camera").wait_for(timeout=WAIT_MS)
    color = await page.evaluate("window.monitor.view.robots.get('r0').color")
    want = [int(color[i : i + 2], 16) for i in (1, 3, 5)]
    got = await canvas_rgb(page, 3.375 + 0.12, 4.5 - 0.12)  # on the body, off the arrow
    assert sum(abs(a - b) for a, b in zip(got, want, strict=True)) < 90, (got, want)

    await page.click("#btn-start")
    await eventually(lambda: robot.state.get("enabled") is True)
    # go to (2.0, 6.0): arm, then press and drag toward +x so the goal heading is 0
    await page.click("#btn-goto")
    box = await page.locator("#map").bounding_box()
    sx, sy = await page.evaluate("window.monitor.view.toScreen(2.0, 6.0)")
    await page.mouse.move(box["x"] + sx, box["y"] + sy)
    await page.mouse.down()
    await page.mouse.move(box["x"] + sx + 40, box["y"] + sy, steps=4)
    await page.mouse.up()
    await eventually(lambda: bool(robot.commands("goto")))
    goto = robot.commands("goto")[0]
    assert goto["x"] == pytest.approx(2.0, abs=0.05)
    assert goto["y"] == pytest.approx(6.0, abs=0.05)
    assert goto["theta"] == pytest.approx(0.0, abs=0.05)
    # the robot drives there and the page follows: label, card and the trail
    await (
        card.locator(".pose")
        .filter(has_text="x 2.00 m  y 6.00 m  θ 0.0°")
        .wait_for(timeout=WAIT_MS)
    )
    pose = await robot_pose(robot)
    assert math.hypot(pose["x"] - 2.0, pose["y"] - 6.0) < 0.01
    await card.locator(".pose").filter(has_text="x 2.0").wait_for(timeout=WAIT_MS)
    await card.locator(".cell").filter(has_text="CNN cell 74").wait_for(timeout=WAIT_MS)
    trail = await page.evaluate("window.monitor.view.robots.get('r0').trail.length")
    assert trail > 20
    assert page.js_errors == []


async def test_start_and_stop_reach_the_daemon(
    page: Any, robot: FakeRobotProcess, monitor: str
) -> None:
    await open_page(page, monitor)
    await (
        page.locator(".robot[data-link=r0] .state")
        .filter(has_text="online")
        .wait_for(timeout=WAIT_MS)
    )
    await page.click("#btn-start")
    await page.locator("#cmd-result.ok").filter(has_text="start: ok").wait_for(timeout=WAIT_MS)
    # The fake robot's log reaches the test through its stdout, the page's answer through
    # the browser: two pipes, so the state is waited for, not read at once.
    await eventually(lambda: robot.state.get("enabled") is True)
    await page.click("#btn-stop")
    await page.locator("#cmd-result.ok").filter(has_text="stop: ok").wait_for(timeout=WAIT_MS)
    await eventually(lambda: robot.state.get("enabled") is False)
    assert [c["cmd"] for c in robot.commands() if c["cmd"] != "status"] == ["start", "stop"]
    # the data-collection interval and the heading button
    await page.fill("#interval", "0.5")
    await page.click("#btn-rate")
    await page.locator("#cmd-result.ok").filter(has_text="set_rate: ok").wait_for(timeout=WAIT_MS)
    await eventually(lambda: robot.state.get("rate_hz") == 2.0)
    assert robot.commands("set_rate") == [{"v": 1, "cmd": "set_rate", "hz": 2.0}]
    await page.click("#btn-heading")
    await (
        page.locator("#cmd-result.ok")
        .filter(has_text="set_heading_offset: ok")
        .wait_for(timeout=WAIT_MS)
    )
    await eventually(lambda: bool(robot.commands("set_heading_offset")))
    assert robot.commands("set_heading_offset") == [{"v": 1, "cmd": "set_heading_offset"}]
    # a bad interval never leaves the page
    await page.fill("#interval", "0")
    await page.click("#btn-rate")
    await page.locator("#cmd-result.error").filter(has_text="positive number").wait_for()
    assert len(robot.commands("set_rate")) == 1
    assert page.js_errors == []


async def test_an_error_reply_is_shown_to_the_operator(
    page: Any, robot: FakeRobotProcess, monitor: str
) -> None:
    # the daemon refuses with a reason (as its handler does with CommandError)
    await robot.restart("--refuse", "start=not allowed: e-stop is pressed")
    await open_page(page, monitor)
    await (
        page.locator(".robot[data-link=r0] .state")
        .filter(has_text="online")
        .wait_for(timeout=WAIT_MS)
    )
    await page.click("#btn-start")
    await (
        page.locator("#cmd-result.error")
        .filter(has_text="start failed: not allowed: e-stop is pressed")
        .wait_for(timeout=WAIT_MS)
    )
    await (
        page.locator("#events li.error")
        .filter(has_text="e-stop is pressed")
        .wait_for(timeout=WAIT_MS)
    )
    await eventually(lambda: bool(robot.commands("start")))
    assert robot.commands("start") == [{"v": 1, "cmd": "start"}]
    assert robot.state["enabled"] is False
    assert page.js_errors == []


async def test_the_page_follows_a_robot_that_goes_away_and_comes_back(
    page: Any, robot: FakeRobotProcess, monitor: str
) -> None:
    await open_page(page, monitor)
    state = page.locator(".robot[data-link=r0] .state")
    await state.filter(has_text="online").wait_for(timeout=WAIT_MS)
    await robot.stop()
    await state.filter(has_text="offline").wait_for(timeout=WAIT_MS)
    await (
        page.locator(".robot[data-link=r0] .status.error")
        .filter(has_text="no reply")
        .wait_for(timeout=WAIT_MS)
    )
    await robot.start("--x", "5.0", "--y", "7.0")  # a new process on the same ports
    await state.filter(has_text="online").wait_for(timeout=WAIT_MS)
    await (
        page.locator(".robot[data-link=r0] .pose")
        .filter(has_text="x 5.00 m  y 7.00 m")
        .wait_for(timeout=WAIT_MS)
    )
    await page.click("#btn-start")
    await page.locator("#cmd-result.ok").filter(has_text="start: ok").wait_for(timeout=WAIT_MS)
    await eventually(lambda: robot.state.get("enabled") is True)
    assert page.js_errors == []


async def test_the_page_reconnects_when_the_monitor_server_restarts(
    page: Any, robot: FakeRobotProcess
) -> None:
    port = processes.free_port()
    robots = [(robot.pub_endpoint, robot.cmd_endpoint)]
    async with processes.monitor(robots, "--port", str(port)) as (url, _):
        await open_page(page, url)
        await (
            page.locator(".robot[data-link=r0] .state")
            .filter(has_text="online")
            .wait_for(timeout=WAIT_MS)
        )
    await (
        page.locator("#conn.offline")
        .filter(has_text="monitor server lost")
        .wait_for(timeout=WAIT_MS)
    )
    async with processes.monitor(robots, "--port", str(port)):
        await wait_js(page, "window.monitor.connected()")
        await page.click("#btn-stop")
        await page.locator("#cmd-result.ok").filter(has_text="stop: ok").wait_for(timeout=WAIT_MS)
    assert robot.commands("stop") == [{"v": 1, "cmd": "stop"}]
    # the only console errors are the browser's own reports of the refused reconnects
    assert all("WebSocket" in e for e in page.js_errors), page.js_errors
