"""Make docs/img/monitor.png: `robotd sim` + `robotd monitor` + headless Chromium.

    .venv/bin/python -m tests.browser.screenshot docs/img/monitor.png

The robot is placed, started and sent through a few goals with the page's own controls
(as an operator would), then the page is photographed mid-drive.
"""

from __future__ import annotations

import asyncio
import math
import sys
import tempfile

from tests.browser import processes
from tests.browser.conftest import CHROMIUM_ARGS, chromium_path
from tests.browser.test_monitor_sim import pick_on_map

# (x m, y m, seconds to drive before the next goal); the photo is taken mid-way on the last
WAYPOINTS = ((4.8, 6.5, 2.2), (4.5, 2.5, 2.2), (1.6, 3.2, 0.9))


async def shoot(out: str) -> None:
    from playwright.async_api import async_playwright

    exe = chromium_path()
    if exe is None:
        raise SystemExit("Debian's chromium is missing: apt-get install chromium")
    pub, cmd = processes.free_port(), processes.free_port()
    sim_args = ["sim", "--set", f"net.pub_endpoint=tcp://127.0.0.1:{pub}"]
    sim_args += ["--set", f"net.cmd_endpoint=tcp://127.0.0.1:{cmd}", "--set", "log.level=WARNING"]
    async with processes.robotd(*sim_args, stop_timeout_s=3.0) as sim:
        sim.drain()
        robots = [(f"tcp://127.0.0.1:{pub}", f"tcp://127.0.0.1:{cmd}")]
        async with (
            processes.monitor(robots, "--status-period", "1.0") as (url, _),
            async_playwright() as pw,
        ):
            ctx = await pw.chromium.launch_persistent_context(
                tempfile.mkdtemp(prefix="robotd-shot-"),
                executable_path=exe,
                headless=True,
                args=CHROMIUM_ARGS,
                viewport={"width": 1280, "height": 820},
            )
            page = ctx.pages[0]
            await page.goto(url)
            await page.locator(".robot .state").filter(has_text="online").wait_for(timeout=10000)
            await asyncio.sleep(2.0)  # gyro calibration
            await pick_on_map(page, "#btn-place", 3.375, 4.5, math.pi / 2)
            await page.click("#btn-start")
            for x, y, drive_s in WAYPOINTS:
                await pick_on_map(page, "#btn-goto", x, y, None)
                await asyncio.sleep(drive_s)
            await page.screenshot(path=out)
            await ctx.close()


if __name__ == "__main__":
    asyncio.run(shoot(sys.argv[1] if len(sys.argv) > 1 else "docs/img/monitor.png"))
