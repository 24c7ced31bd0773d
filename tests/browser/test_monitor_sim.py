"""The map page against the real simulated daemon: `robotd sim` + `robotd monitor` + Chromium.

The same three processes an operator starts (docs/MONITOR.md), on free loopback ports.
"""

from __future__ import annotations

import math
from collections.abc import AsyncIterator
from typing import Any

import pytest

from tests.browser import processes
from tests.browser.test_monitor_page import WAIT_MS, open_page, wait_js

pytestmark = pytest.mark.browser

# The simulated robot needs ~1 s for the MCU link and ~1 s of gyro calibration before
# the safety gate lets it move; it drives at up to [control] max_speed_m_s (2 m/s).
SIM_READY_S = 8.0
DRIVE_S = 8.0
# The goal is 2.03 m away. The test asks for half of that: the monitor follows a robot
# that the daemon drives, however fast a loaded CI machine lets the daemon drive.
START_TO_GOAL_M = math.hypot(3.375 - 2.0, 4.5 - 6.0)
MOVED_M = 1.0
SIM_STOP_TIMEOUT_S = 3.0


@pytest.fixture
async def sim_monitor() -> AsyncIterator[tuple[str, processes.RobotdProcess]]:
    """`robotd sim` and `robotd monitor` for it; yields (page URL, the sim process).

    Nothing waits for the sim to be up: it boots while Chromium starts (the `page`
    fixture comes after this one), and the page turning `online` is the sign it is.
    """
    pub, cmd = processes.free_port(), processes.free_port()
    sim_args = [
        "sim",
        "--set",
        f"net.pub_endpoint=tcp://127.0.0.1:{pub}",
        "--set",
        f"net.cmd_endpoint=tcp://127.0.0.1:{cmd}",
        "--set",
        "log.level=WARNING",
    ]
    async with processes.robotd(*sim_args, stop_timeout_s=SIM_STOP_TIMEOUT_S) as sim:
        sim.drain()
        robots = [(f"tcp://127.0.0.1:{pub}", f"tcp://127.0.0.1:{cmd}")]
        async with processes.monitor(robots, "--status-period", "0.5") as (url, _):
            yield url, sim


async def pick_on_map(page: Any, button: str, x: float, y: float, heading: float | None) -> None:
    """Arm ``button`` (Go to / Place robot), press at (x, y) m, drag toward ``heading`` rad."""
    await page.click(button)
    box = await page.locator("#map").bounding_box()
    sx, sy = await page.evaluate(f"window.monitor.view.toScreen({x}, {y})")
    await page.mouse.move(box["x"] + sx, box["y"] + sy)
    await page.mouse.down()
    if heading is not None:
        dx, dy = 40 * math.cos(heading), -40 * math.sin(heading)
        await page.mouse.move(box["x"] + sx + dx, box["y"] + sy + dy, steps=4)
    await page.mouse.up()


async def ok(page: Any, text: str) -> None:
    await page.locator("#cmd-result.ok").filter(has_text=text).wait_for(timeout=WAIT_MS)


async def test_the_simulated_robot_is_shown_driven_and_stopped_from_the_page(
    sim_monitor: tuple[str, processes.RobotdProcess], page: Any
) -> None:
    url, sim = sim_monitor
    async with processes.tool_startup():  # the first page load starts Chromium's renderer
        await open_page(page, url)
    card = page.locator(".robot[data-link=r0]")
    try:
        await card.locator(".state").filter(has_text="online").wait_for(timeout=SIM_READY_S * 1000)
    except Exception as err:
        raise AssertionError(f"robotd sim never published: {sim.lines[-20:]}") from err
    await card.locator(".name").filter(has_text="robot1").wait_for(timeout=WAIT_MS)
    # the daemon's own health components, as it reports them
    for component in ("camera", "imu", "mcu", "control"):
        await (
            card.locator("table.health td")
            .filter(has_text=component)
            .first.wait_for(timeout=WAIT_MS)
        )
    motion = card.locator(".motion-state")
    await motion.filter(has_text="motion off").wait_for(timeout=WAIT_MS)

    # start and stop reach the daemon: its health says so
    await page.click("#btn-start")
    await ok(page, "start: ok")
    await motion.filter(has_text="motion on").wait_for(timeout=WAIT_MS)
    await page.click("#btn-stop")
    await ok(page, "stop: ok")
    await motion.filter(has_text="motion off: stop").wait_for(timeout=WAIT_MS)

    # a goal off the carpet: the daemon refuses, the operator reads why
    await pick_on_map(page, "#btn-goto", -0.9, 5.0, None)
    await (
        page.locator("#cmd-result.error")
        .filter(has_text="goto failed: x = -0.9")
        .wait_for(timeout=WAIT_MS)
    )

    # tell it where it stands (facing +y), start it, send it to (2, 6), watch it drive
    await page.click("#btn-start")
    await ok(page, "start: ok")
    await pick_on_map(page, "#btn-place", 3.375, 4.5, math.pi / 2)
    await ok(page, "set_pose: ok")
    await pick_on_map(page, "#btn-goto", 2.0, 6.0, None)
    await ok(page, "goto: ok")
    try:
        await wait_js(
            page,
            "(() => { const p = window.monitor.view.robots.get('r0').pose;"
            f" return Math.hypot(p.x - 2.0, p.y - 6.0) < {START_TO_GOAL_M - MOVED_M}; }})()",
            timeout_s=DRIVE_S,
        )
    except AssertionError:
        health = await page.evaluate("window.monitor.links.get('r0').health")
        held = health["motion"]["stop_reason"]
        if held:
            # The daemon's safety gate held the motors (seen on a starved 2-core machine:
            # the control loop far below its rate and the pose uncertainty past the gate's
            # limit). The page shows it, which is the monitor's part; driving is the daemon's.
            await motion.filter(has_text=f"held: {held}").wait_for(timeout=WAIT_MS)
            rates = {k: c["rates_hz"] for k, c in health["components"].items() if c["rates_hz"]}
            pytest.skip(f"robotd sim's safety gate held the motors ({held}); rates {rates}")
        raise AssertionError(f"the robot did not move:\n{await card.inner_text()}") from None
    trail = await page.evaluate("window.monitor.view.robots.get('r0').trail")
    start = min(trail, key=lambda p: math.hypot(p["x"] - 3.375, p["y"] - 4.5))
    assert math.hypot(start["x"] - 3.375, start["y"] - 4.5) < 0.1, "the trail starts at the start"
    assert len(trail) > 10
    assert page.js_errors == []
