"""Run `robotd ...` commands as real processes for the browser tests.

The browser tests run the monitor the way an operator does (`robotd monitor ...` in its
own process), so the test's event loop holds only Playwright and the fake robot, and the
CLI, its argument handling and its clean exit on SIGTERM are tested on the way.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import re
import signal
import socket
import sys
from collections.abc import AsyncIterator, Callable, Sequence
from pathlib import Path
from typing import Any

from tests.waiting import within

REPO = Path(__file__).resolve().parents[2]
# Spawning a process (asyncio's subprocess support forks and execs inside one loop step)
# and starting Playwright take > 0.1 s on a loaded 2-core machine. That is the test
# harness starting its tools, not code under test: tests/conftest.py's 0.1 s limit is
# relaxed for those steps only, and back in force for everything else.
TOOL_STARTUP_SLOW_CALLBACK_S = 1.0
START_TIMEOUT_S = 10.0
STOP_TIMEOUT_S = 5.0


class RobotdProcess:
    """A running ``python -m robotd.cli ARGS``; ``lines`` collects its stdout."""

    def __init__(
        self, proc: asyncio.subprocess.Process, stop_timeout_s: float = STOP_TIMEOUT_S
    ) -> None:
        self.proc = proc
        self.stop_timeout_s = stop_timeout_s
        self.lines: list[str] = []
        self.on_line: Callable[[str], None] | None = None
        self._reader: asyncio.Task[None] | None = None

    async def wait_for_line(
        self, pattern: str, timeout_s: float = START_TIMEOUT_S
    ) -> re.Match[str]:
        """The first stdout line matching ``pattern`` (regex); AssertionError on exit or timeout."""
        rx = re.compile(pattern)
        for line in self.lines:
            if m := rx.search(line):
                return m
        assert self.proc.stdout is not None
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while True:
            remaining = deadline - loop.time()
            assert remaining > 0, f"no line matching {pattern!r} in {timeout_s} s: {self.lines}"
            raw = await within(self.proc.stdout.readline(), remaining)
            if not raw:
                raise AssertionError(
                    f"process exited ({await self.proc.wait()}) before {pattern!r}: {self.lines}"
                )
            line = raw.decode(errors="replace").rstrip("\n")
            self.lines.append(line)
            if m := rx.search(line):
                return m

    def drain(self) -> None:
        """Keep reading stdout in the background so the process never blocks on a full pipe."""

        async def read() -> None:
            assert self.proc.stdout is not None
            while raw := await self.proc.stdout.readline():
                line = raw.decode(errors="replace").rstrip("\n")
                self.lines.append(line)
                if self.on_line is not None:
                    self.on_line(line)

        self._reader = asyncio.create_task(read())

    async def stop(self) -> int:
        """SIGTERM, then SIGKILL after ``stop_timeout_s``; returns the exit status."""
        if self.proc.returncode is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                await within(self.proc.wait(), self.stop_timeout_s)
            except TimeoutError:
                self.proc.kill()
                await self.proc.wait()
        if self._reader is not None:
            with contextlib.suppress(Exception):
                await within(self._reader, 1.0)
        return self.proc.returncode if self.proc.returncode is not None else -1


@contextlib.asynccontextmanager
async def tool_startup() -> AsyncIterator[None]:
    """Allow slow loop steps inside the block (see TOOL_STARTUP_SLOW_CALLBACK_S)."""
    loop = asyncio.get_running_loop()
    strict = loop.slow_callback_duration
    loop.slow_callback_duration = max(strict, TOOL_STARTUP_SLOW_CALLBACK_S)
    try:
        yield
        # asyncio measures a step when it ends: end this one while the limit is relaxed
        await asyncio.sleep(0)
    finally:
        loop.slow_callback_duration = strict


async def spawn(module: str, *args: str, env: dict[str, str] | None = None) -> RobotdProcess:
    """Start ``python -m MODULE ARGS`` from this checkout, stdout and stderr on one pipe."""
    async with tool_startup():
        proc = await asyncio.create_subprocess_exec(
            sys.executable,
            "-u",
            "-m",
            module,
            *args,
            cwd=REPO,
            stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.STDOUT,  # one pipe, always drained: never blocks the child
            env={**os.environ, **(env or {})},
        )
    return RobotdProcess(proc)


@contextlib.asynccontextmanager
async def robotd(
    *args: str, env: dict[str, str] | None = None, stop_timeout_s: float = STOP_TIMEOUT_S
) -> AsyncIterator[RobotdProcess]:
    """Start ``robotd ARGS`` from this checkout; always stopped on exit."""
    p = await spawn("robotd.cli", *args, env=env)
    p.stop_timeout_s = stop_timeout_s
    try:
        yield p
    finally:
        await p.stop()


class FakeRobotProcess:
    """tests/browser/fake_robot.py in its own process, as a robot on the network would be.

    ``history`` holds one ``{"request", "reply", "state"}`` per command it answered.
    ``restart()`` ends the process and starts a new one on the same ports.
    """

    def __init__(self, *args: str) -> None:
        self.args = list(args)
        self.pub_port = 0
        self.cmd_port = 0
        self.proc: RobotdProcess | None = None
        self.history: list[dict[str, Any]] = []

    @property
    def pub_endpoint(self) -> str:
        return f"tcp://127.0.0.1:{self.pub_port}"

    @property
    def cmd_endpoint(self) -> str:
        return f"tcp://127.0.0.1:{self.cmd_port}"

    async def start(self, *extra: str) -> None:
        ports = ["--pub-port", str(self.pub_port), "--cmd-port", str(self.cmd_port)]
        self.proc = await spawn("tests.browser.fake_robot", *self.args, *ports, *extra)
        m = await self.proc.wait_for_line(
            r"ready pub=tcp://127.0.0.1:(\d+) cmd=tcp://127.0.0.1:(\d+)"
        )
        self.pub_port, self.cmd_port = int(m[1]), int(m[2])
        self.proc.on_line = self._on_line
        self.proc.drain()

    def _on_line(self, line: str) -> None:
        if line.startswith("{"):
            self.history.append(json.loads(line))

    async def stop(self) -> None:
        if self.proc is not None:
            await self.proc.stop()
            self.proc = None

    async def restart(self, *extra: str) -> None:
        await self.stop()
        await self.start(*extra)

    def commands(self, name: str | None = None) -> list[dict[str, Any]]:
        """The requests that were JSON objects (optionally only those called ``name``)."""
        out = []
        for h in self.history:
            try:
                req = json.loads(h["request"])
            except ValueError:
                continue
            if isinstance(req, dict) and name in (None, req.get("cmd")):
                out.append(req)
        return out

    @property
    def state(self) -> dict[str, Any]:
        """The robot's state after the latest command it answered."""
        return self.history[-1]["state"] if self.history else {}


@contextlib.asynccontextmanager
async def fake_robot(*args: str) -> AsyncIterator[FakeRobotProcess]:
    """A FakeRobotProcess, started; stopped on exit."""
    robot = FakeRobotProcess(*args)
    await robot.start()
    try:
        yield robot
    finally:
        await robot.stop()


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.asynccontextmanager
async def monitor(
    robots: Sequence[tuple[str, str]], *extra: str
) -> AsyncIterator[tuple[str, RobotdProcess]]:
    """`robotd monitor` for ``robots`` (pub, cmd), on a free port unless ``extra`` names one;
    yields (url, process)."""
    args = ["monitor"] if "--port" in extra else ["monitor", "--port", "0"]
    for pub, cmd in robots:
        args += ["--connect", pub, "--command", cmd]
    async with robotd(*args, *extra) as p:
        url = (await p.wait_for_line(r"serving (http://\S+)"))[1]
        p.drain()
        yield url, p
