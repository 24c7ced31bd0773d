"""Browser fixtures: Playwright driving Debian's Chromium, headless, never a downloaded browser.

Skips (with what to install) when the `playwright` package or the chromium binary is
missing. Each test gets a fresh profile directory, so no state leaks between tests.
"""

from __future__ import annotations

import contextlib
import os
import shutil
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import pytest

from tests.browser.processes import tool_startup

CHROMIUM_ARGS = [
    "--no-sandbox",  # CI runs as root, where Chromium's sandbox refuses to start
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
VIEWPORT = {"width": 1280, "height": 800}


def chromium_path() -> str | None:
    """ROBOTD_CHROMIUM if set, else Debian's /usr/bin/chromium, else `chromium` on PATH."""
    for candidate in (os.environ.get("ROBOTD_CHROMIUM"), "/usr/bin/chromium"):
        if candidate and Path(candidate).is_file() and os.access(candidate, os.X_OK):
            return candidate
    return shutil.which("chromium")


@pytest.fixture
async def page(tmp_path: Path) -> AsyncIterator[Any]:
    """A Playwright page in a fresh headless Chromium."""
    try:
        from playwright.async_api import async_playwright
    except ImportError:
        pytest.skip("the Python package 'playwright' is missing: pip install -e '.[dev]'")
    exe = chromium_path()
    if exe is None:
        pytest.skip("Debian's chromium is missing: apt-get install chromium (.ci/apt-packages.txt)")
    stack = contextlib.AsyncExitStack()
    async with tool_startup():
        pw = await stack.enter_async_context(async_playwright())
        context = await pw.chromium.launch_persistent_context(
            str(tmp_path / "chromium-profile"),
            executable_path=exe,
            headless=True,
            args=CHROMIUM_ARGS,
            viewport=VIEWPORT,
        )
        pg = context.pages[0] if context.pages else await context.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda err: errors.append(str(err)))
    pg.on("console", lambda msg: errors.append(msg.text) if msg.type == "error" else None)
    pg.js_errors = errors  # type: ignore[attr-defined]
    try:
        yield pg
    finally:
        async with tool_startup():
            await context.close()
            await stack.aclose()
