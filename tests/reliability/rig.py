"""The running simulated daemon the reliability tests inject faults into.

:class:`DaemonRig` is ``robotd sim`` in-process: :class:`robotd.daemon.Daemon` against
:class:`robotd.daemon.simrobot.SimRobot` (simulated MCU on a real pty in its thread, the
register-level fake MPU6050 read over the "I2C bus" by the real driver, the rendered omni
camera in its grab thread, the CNN in its executor), on random loopback ports, with a
systemd notify socket and a subscriber that keeps every ``health`` message the daemon
*publishes* (so "health says" is read off the wire, not from inside the process).

Fault hooks are the fakes' own (``rig.sim.mcu`` = SimulatedMcu, ``rig.sim.imu_bus`` =
FakeMPU6050, ``rig.sim.unplug_camera``) plus :class:`FreezableSimRobot`, whose camera can
repeat one frame forever (a frozen V4L2 driver).
"""

from __future__ import annotations

import asyncio
import itertools
import json
import math
import socket
import time
from collections import deque
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zmq
import zmq.asyncio

from robotd.commands.sim import simulated
from robotd.config import Config, load_config
from robotd.daemon.sdnotify import SdNotifier
from robotd.daemon.service import Daemon
from robotd.daemon.simrobot import SimRobot
from robotd.net.commands import request
from tests.host_stalls import BLOCKING_LIMIT_S, HostStalls
from tests.waiting import wait_for_condition, within

START_S = 30.0  # start-up on a loaded 2-core machine: model load, renderer, gyro calibration
WAIT_S = 10.0  # generous: the machine is shared, and these are bounds, not targets
MOVING_RAD_S = 1.0  # a wheel turning faster than this: the robot is being driven
STOPPED_RAD_S = 0.05  # every wheel slower than this: the motors are stopped
SPIN_RAD_S = 0.6  # the commanded turn in place (keeps the robot on the field forever)
WATCHDOG_USEC = 1_000_000
HEALTH_KEPT = 200  # health messages the rig keeps (40 s at the rig's 5 Hz)


def rig_config(model: Path | None, *extra: str) -> Config:
    """The simulated robot's config for the rig: loopback ports, faster health, light camera.

    No opponents: the robot turns in place at the grid's centre, and the seed's opponent
    crosses it about 17 s into the world's clock. A shove during a fault's hold (the camera
    frozen, so nothing corrects the pose) rightly grows the position std past the gate's
    limit and stops the motors, and the fault's row then measured the shove, not the fault
    (CI, 2026-12-21: camera-frozen read "stopped (gate: pose_lost)"). Contacts have their
    own tests (tests/unit/test_sim_world.py, test_match_run.py, the match runs).
    """
    cfg = load_config(
        env={},
        overrides=[
            "net.pub_endpoint=tcp://127.0.0.1:*", "net.cmd_endpoint=tcp://127.0.0.1:*",
            "net.health_rate_hz=5", "camera.fps=10", "imu.bias_calibration_s=0.5",
            "log.level=WARNING", "sim.opponents=0",
            *([f"vision.model={model}", "vision.method=cnn"] if model else ["vision.method=none"]),
            *extra,
        ],
    )  # fmt: skip
    return simulated(cfg, None)


class FreezableSimRobot(SimRobot):
    """SimRobot whose camera can freeze: it keeps delivering, new timestamps, one image."""

    def __init__(self, cfg: Config, *, link_path: Path | None = None, **kw: Any) -> None:
        super().__init__(cfg, **kw)
        if link_path is not None:
            # A stable name for the pty, as udev gives the real port (99-robotd.rules): an
            # unplugged MCU comes back as a new /dev/pts/N behind the same /dev/robotd-mcu.
            from firmware_iface.sim_mcu import SimulatedMcu

            self.mcu = SimulatedMcu(
                link_path=link_path,
                ticks_per_rev=cfg.drive.ticks_per_rev,
                max_wheel_speed_rad_s=cfg.drive.max_wheel_speed_rad_s,
                imu=self.imu_bus if cfg.imu.backend == "mcu" else None,
                seed=self.seed,
            )
        self.frozen = False
        self._frozen_image: np.ndarray | None = None
        self.frozen_served = 0

    def render(self, t_ns: int) -> np.ndarray:
        if self.frozen and self._frozen_image is not None:
            self.frozen_served += 1
            return self._frozen_image.copy()  # a driver hands out a fresh buffer each time
        image = super().render(t_ns)
        self._frozen_image = image
        return image


@dataclass
class DaemonRig:
    daemon: Daemon
    sim: FreezableSimRobot
    ctx: zmq.asyncio.Context
    healths: list[dict[str, Any]] = field(default_factory=list)  # the newest HEALTH_KEPT
    healths_received: int = 0  # all of them, ever (marks for healths_since)
    poses: int = 0
    pose_seqs: deque[int] = field(default_factory=lambda: deque(maxlen=100_000))  # as received
    notes: list[tuple[float, str]] = field(default_factory=list)
    task: asyncio.Task[None] | None = None
    # Stalls of the event loop that the host caused (the loop thread waited for a CPU):
    # they starve every timer the daemon has (the control loop, the watchdog pings), so a
    # watchdog miss inside one is the watchdog doing its job; a miss without one is a bug.
    host: HostStalls = field(default_factory=HostStalls)

    def daemon_task_done(self) -> bool:
        """Whether Daemon.run has ended (it must not, whatever the fault)."""
        return self.task is None or self.task.done()

    # --- commands -------------------------------------------------------------------
    async def cmd(self, **command: object) -> dict[str, Any]:
        assert self.daemon.cmd is not None
        return await request(self.daemon.cmd.endpoint, command, context=self.ctx, timeout_s=WAIT_S)

    async def drive(self) -> None:
        """Place the robot, start, and turn in place (renewed by :meth:`keep_driving`)."""
        assert (await self.cmd(cmd="set_pose", x=3.0, y=4.5, theta=math.pi / 2))["ok"]
        assert (await self.cmd(cmd="start"))["ok"]
        await self.spin()

    async def spin(self) -> dict[str, Any]:
        return await self.cmd(cmd="velocity", vx=0.0, vy=0.0, omega=SPIN_RAD_S, timeout=10.0)

    @asynccontextmanager
    async def keep_driving(self) -> AsyncIterator[None]:
        """The operator keeps asking for motion (every 2 s) for the whole block."""

        async def renew() -> None:
            while True:
                await asyncio.sleep(2.0)
                await self.spin()

        task = asyncio.create_task(renew())
        try:
            yield
        finally:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)

    # --- observations ---------------------------------------------------------------
    def wheels(self) -> float:
        """Fastest actual motor speed of the simulated MCU (rad/s)."""
        return max(abs(w) for w in self.sim.mcu.wheel_speeds_rad_s)

    def moving(self) -> bool:
        return self.wheels() > MOVING_RAD_S

    def stopped(self) -> bool:
        return self.wheels() < STOPPED_RAD_S

    def healths_since(self, mark: int) -> list[dict[str, Any]]:
        """The health messages received after ``healths_received`` was ``mark`` (at most
        the newest HEALTH_KEPT: the list is trimmed, so its length is no mark)."""
        n = self.healths_received - mark
        return self.healths[-n:] if n > 0 else []

    def health(self) -> dict[str, Any]:
        """The newest health message received on the PUB socket."""
        assert self.healths, "no health message received yet"
        return self.healths[-1]

    def component(self, name: str) -> dict[str, Any]:
        return dict(self.health()["components"].get(name, {"state": "absent", "reason": None}))

    def gate_reason(self) -> str | None:
        return self.daemon.motion.last_gate_reason

    def check_watchdog(self, since: float) -> float:
        """Assert WATCHDOG=1 never went missing longer than WATCHDOG_USEC after ``since``,
        unless the host itself stalled the loop that long (see HostStalls). Returns the gap.
        """
        gap = self.watchdog_gaps_s(since)
        limit = WATCHDOG_USEC / 1e6
        host = self.host.longest_s(since)
        assert gap <= limit or gap <= host + limit / 2, (
            f"WATCHDOG=1 missing for {gap:.2f} s (the longest host stall was {host:.2f} s): "
            "systemd would have killed the daemon"
        )
        return gap

    def watchdog_gaps_s(self, since: float = 0.0) -> float:
        """Longest time between WATCHDOG=1 datagrams received after ``since`` (monotonic s)."""
        pings = [t for t, n in self.notes if n == "WATCHDOG=1" and t >= since]
        if len(pings) < 2:
            return math.inf
        return max(b - a for a, b in itertools.pairwise(pings))


async def until(
    predicate: Callable[[], bool], timeout_s: float = WAIT_S, what: str = "condition"
) -> float:
    """Wait for ``predicate``; return the seconds it took (AssertionError on timeout)."""
    return await wait_for_condition(predicate, timeout_s, what)


async def _listen_health(rig: DaemonRig, endpoint: str) -> None:
    sub = rig.ctx.socket(zmq.SUB)
    sub.setsockopt(zmq.LINGER, 0)
    sub.connect(endpoint)
    sub.subscribe(b"health")
    sub.subscribe(b"pose")
    try:
        while True:
            topic, payload = await sub.recv_multipart()
            if topic == b"pose":
                rig.poses += 1
                rig.pose_seqs.append(int(json.loads(payload)["seq"]))
                continue
            rig.healths.append(json.loads(payload))
            rig.healths_received += 1
            del rig.healths[:-HEALTH_KEPT]
    finally:
        sub.close(linger=0)


async def _listen_notify(rig: DaemonRig, sock: socket.socket) -> None:
    loop = asyncio.get_running_loop()
    while True:
        data = await loop.sock_recv(sock, 4096)
        for line in data.decode().splitlines():
            rig.notes.append((time.monotonic(), line))
        del rig.notes[:-5000]


@asynccontextmanager
async def running_daemon(
    tmp_path: Path,
    model: Path | None,
    *extra: str,
    robot: type[FreezableSimRobot] = FreezableSimRobot,
) -> AsyncIterator[DaemonRig]:
    """Start the daemon against the simulated robot; wait until it serves and is calibrated."""
    cfg = rig_config(model, *extra)
    loop = asyncio.get_running_loop()
    # These tests run the whole daemon for many seconds on a shared 2-core machine, where
    # the OS alone can hold any callback off for 0.1 s; a block longer than this still
    # fails the test (tests/conftest.py turns asyncio's slow-callback report into a failure).
    loop.slow_callback_duration = max(loop.slow_callback_duration, BLOCKING_LIMIT_S)
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify.bind(str(tmp_path / "notify"))
    notify.setblocking(False)
    env = {"NOTIFY_SOCKET": str(tmp_path / "notify"), "WATCHDOG_USEC": str(WATCHDOG_USEC)}
    ctx = zmq.asyncio.Context()
    # Built in a thread: the filter, the World and the renderer take a while to make.
    sim = await asyncio.to_thread(robot, cfg, link_path=tmp_path / "robotd-mcu")
    daemon = await asyncio.to_thread(Daemon, cfg, sim=sim, notifier=SdNotifier(env), context=ctx)
    task = asyncio.create_task(daemon.run(signals=False))
    rig = DaemonRig(daemon, sim, ctx, task=task)
    helpers: list[asyncio.Task[None]] = []
    try:
        await within(daemon.ready.wait(), START_S)
        assert daemon.pub is not None
        helpers.append(asyncio.create_task(_listen_health(rig, daemon.pub.endpoint)))
        helpers.append(asyncio.create_task(_listen_notify(rig, notify)))
        helpers.append(asyncio.create_task(rig.host.run()))
        await until(lambda: daemon.imu.samples > 50, START_S, "gyro samples after calibration")
        await until(lambda: bool(rig.healths), START_S, "a published health message")
        yield rig
    finally:
        for h in helpers:
            h.cancel()
        await asyncio.gather(*helpers, return_exceptions=True)
        daemon.request_stop("test over")
        await within(task, WAIT_S)
        notify.close()
        ctx.destroy(linger=0)
