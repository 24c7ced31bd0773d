"""HIL: the whole daemon against the simulated MCU on a real pty and the fake MPU6050.

The MCU simulator (firmware_iface.sim_mcu) runs the firmware's model behind a pty and
relays the register-level fake MPU6050 (IMU_RAW); the daemon opens the pty by its "udev
name" exactly as on the robot. No camera here (vision off): see test_daemon_sim.py.
"""

from __future__ import annotations

import asyncio
import json
import math
import socket
from collections.abc import AsyncIterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import zmq
import zmq.asyncio

from firmware_iface import messages as m
from firmware_iface.sim_mcu import SimulatedMcu
from robotd.config import load_config
from robotd.daemon.sdnotify import SdNotifier
from robotd.daemon.service import Daemon
from robotd.net.commands import request
from robotd.net.schema import load_schema
from robotd.sim.fake_mpu6050 import FakeMPU6050
from tests.waiting import wait_for_condition, within

jsonschema = pytest.importorskip("jsonschema", reason="pip install jsonschema (dev extra)")

WAIT_S = 5.0


@dataclass
class Rig:
    daemon: Daemon
    mcu: SimulatedMcu
    chip: FakeMPU6050
    ctx: zmq.asyncio.Context
    notify: socket.socket

    async def cmd(self, **command: object) -> dict:
        assert self.daemon.cmd is not None
        return await request(self.daemon.cmd.endpoint, command, context=self.ctx)

    def notes(self) -> list[str]:
        out = []
        while True:
            try:
                out.append(self.notify.recv(4096).decode())
            except BlockingIOError:
                return out


async def until(predicate, timeout_s: float = WAIT_S, what: str = "condition") -> None:
    await wait_for_condition(predicate, timeout_s, what)


def hil_config(port: Path, *extra: str):
    return load_config(
        env={},
        overrides=[
            "mcu.backend=serial", f"mcu.port={port}", "imu.backend=mcu",
            "camera.backend=v4l2", "vision.method=none", "imu.bias_calibration_s=0.3",
            "net.pub_endpoint=tcp://127.0.0.1:*", "net.cmd_endpoint=tcp://127.0.0.1:*",
            *extra,
        ],
    )  # fmt: skip


@pytest.fixture
async def rig(tmp_path: Path) -> AsyncIterator[Rig]:
    chip = FakeMPU6050(3)
    chip.init_like_firmware()
    mcu = SimulatedMcu(imu=chip, link_path=tmp_path / "robotd-mcu")
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify.bind(str(tmp_path / "notify"))
    notify.setblocking(False)
    env = {"NOTIFY_SOCKET": str(tmp_path / "notify"), "WATCHDOG_USEC": "1000000"}
    ctx = zmq.asyncio.Context()
    task = None
    try:
        mcu.start()
        # Built in a thread: making the filter and the sockets takes a while on a loaded machine.
        daemon = await asyncio.to_thread(
            Daemon, hil_config(tmp_path / "robotd-mcu"), notifier=SdNotifier(env), context=ctx
        )
        task = asyncio.create_task(daemon.run(signals=False))
        await within(daemon.ready.wait(), WAIT_S)
        # serving and calibrated: the IMU has delivered samples past its bias window
        await until(lambda: daemon.imu.samples > 20, what="gyro samples after calibration")
        yield Rig(daemon, mcu, chip, ctx, notify)
    finally:
        if task is not None:
            daemon.request_stop("test over")
            await within(task, WAIT_S)
        await asyncio.to_thread(mcu.close)
        notify.close()
        ctx.destroy(linger=0)


async def test_poses_are_published_per_the_schema(rig: Rig) -> None:
    sub = rig.ctx.socket(zmq.SUB)
    sub.setsockopt(zmq.LINGER, 0)
    assert rig.daemon.pub is not None
    sub.connect(rig.daemon.pub.endpoint)
    sub.subscribe(b"pose")
    sub.subscribe(b"health")
    poses, healths = [], []
    loop = asyncio.get_running_loop()
    deadline = loop.time() + WAIT_S
    while (len(poses) < 50 or len(healths) < 2) and loop.time() < deadline:
        topic, payload = await within(sub.recv_multipart(), WAIT_S)
        (poses if topic == b"pose" else healths).append(json.loads(payload))
    sub.close()
    defs = load_schema()["$defs"]
    pose_v = jsonschema.Draft202012Validator({"$ref": "#/$defs/pose", "$defs": defs})
    health_v = jsonschema.Draft202012Validator({"$ref": "#/$defs/health", "$defs": defs})
    for p in poses:
        pose_v.validate(p)
    for h in healths:
        health_v.validate(h)
    seqs = [p["seq"] for p in poses]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    # odometry and gyro flow (rates are the benchmark's business, not a unit test's)
    assert healths[-1]["components"]["mcu"]["rates_hz"]["odometry"] > 5
    assert healths[-1]["components"]["imu"]["rates_hz"]["samples"] > 5
    notes = rig.notes()
    assert any(n.startswith("READY=1") for n in notes)
    assert "WATCHDOG=1" in notes


async def test_commands_drive_the_robot_to_a_goal(rig: Rig) -> None:
    assert (await rig.cmd(cmd="goto", x=2.0, y=2.0))["error"].startswith("goto: motion is stopped")
    assert (await rig.cmd(cmd="set_pose", x=1.0, y=1.0, theta=math.pi / 2))["ok"]
    assert (await rig.cmd(cmd="start"))["ok"]
    ticks0 = np.array(rig.mcu.ticks)
    reply = await rig.cmd(cmd="goto", x=1.6, y=1.4)
    assert reply["ok"], reply
    await until(lambda: rig.daemon.motion.goals_reached == 1, what="the goal")
    status = await rig.cmd(cmd="status")
    assert math.hypot(status["pose"]["x"] - 1.6, status["pose"]["y"] - 1.4) < 0.05
    assert status["health"]["motion"]["mode"] == "idle"
    # the wheels really turned (encoder ticks moved), and the last command is a stop
    assert np.abs(np.array(rig.mcu.ticks) - ticks0).max() > 100
    wheel_cmds = [msg for _t, msg in rig.mcu.received_messages() if isinstance(msg, m.WheelSpeeds)]
    assert any(max(abs(w) for w in c.wheel_rad_s) > 1.0 for c in wheel_cmds)
    await until(lambda: max(abs(w) for w in rig.mcu.wheel_speeds_rad_s) < 0.05, what="stop")


async def test_malformed_command_changes_nothing(rig: Rig) -> None:
    before = rig.daemon.ekf.estimate()
    for bad in ({"cmd": "set_pose", "x": 1, "y": 1, "theta": "north"},
                {"cmd": "set_pose", "x": 99, "y": 1, "theta": 0}, {"cmd": "set_rate", "hz": -1}):  # fmt: skip
        reply = await rig.cmd(**bad)
        assert reply["ok"] is False and reply["error"]
    after = rig.daemon.ekf.estimate()
    assert (after.x, after.y) == pytest.approx((before.x, before.y), abs=0.05)
    assert rig.daemon.pose_loop.period_ns == 10_000_000
    assert rig.daemon.commands.history == []


async def test_mcu_watchdog_stops_the_wheels_when_commands_stop(rig: Rig) -> None:
    await rig.cmd(cmd="set_pose", x=3.0, y=3.0, theta=0.0)
    await rig.cmd(cmd="start")
    assert (await rig.cmd(cmd="velocity", vx=0.3, vy=0.0, omega=0.0, timeout=5.0))["ok"]
    await until(lambda: max(abs(w) for w in rig.mcu.wheel_speeds_rad_s) > 3.0, what="motion")
    # The control loop dies without a word (a hung task): no more WHEEL_SPEEDS.
    control = rig.daemon.supervisor.tasks["control"].task
    assert control is not None
    control.cancel()
    await until(lambda: rig.mcu.call(lambda model: model.watchdog_tripped), what="MCU watchdog")
    await until(lambda: max(abs(w) for w in rig.mcu.wheel_speeds_rad_s) < 0.05, what="stop")
    # ... and the daemon withholds the systemd watchdog ping: the pipeline is not alive.
    rig.notes()
    await asyncio.sleep(1.5)
    assert "WATCHDOG=1" not in rig.notes()[-2:]
    assert not rig.daemon.pipeline_alive()


async def test_mcu_reset_mid_run_keeps_the_pose_and_recovers(rig: Rig) -> None:
    await rig.cmd(cmd="set_pose", x=2.0, y=2.0, theta=math.pi / 2)
    await rig.cmd(cmd="start")
    rig.mcu.reset()  # counters, ticks and clock restart; IDENTITY(nonce 0) follows
    await until(lambda: rig.daemon.mcu.resets_seen >= 1, what="reset noticed")
    await asyncio.sleep(0.3)
    est = rig.daemon.ekf.estimate()
    assert math.hypot(est.x - 2.0, est.y - 2.0) < 0.05, "ticks restarting at 0 moved the pose"
    reply = await rig.cmd(cmd="goto", x=2.3, y=2.0)
    assert reply["ok"], reply
    await until(lambda: rig.daemon.motion.goals_reached == 1, what="goal after the reset")
    assert rig.daemon.health.component("mcu").state == "ok"


async def test_heading_button_on_the_robot_sets_the_heading(rig: Rig) -> None:
    await rig.cmd(cmd="set_pose", x=2.0, y=2.0, theta=0.3)
    # the first BUTTONS report is the baseline of the MCU's cumulative press counter
    await until(lambda: rig.daemon.mcu._presses is not None, what="a BUTTONS report")
    rig.mcu.press_heading_button(True)
    rig.mcu.press_heading_button(False)
    await until(
        lambda: abs(rig.daemon.ekf.estimate().theta - math.pi / 2) < math.radians(2),
        what="heading pi/2 after the button",
    )


async def test_shutdown_stops_the_motors_first(rig: Rig) -> None:
    await rig.cmd(cmd="set_pose", x=3.0, y=3.0, theta=0.0)
    await rig.cmd(cmd="start")
    await rig.cmd(cmd="velocity", vx=0.0, vy=0.4, omega=0.0, timeout=5.0)
    await until(lambda: max(abs(w) for w in rig.mcu.wheel_speeds_rad_s) > 3.0, what="motion")
    mcu = rig.mcu

    def decoded() -> tuple[int, list[tuple[float, m.Message]]]:
        """(frames the MCU decoded so far, the messages it keeps), read together."""
        return mcu.call(lambda _model: (mcu.stats.frames_rx, list(mcu.received)))

    link = rig.daemon.mcu.link
    assert link is not None
    k, _ = decoded()
    # Frames the daemon wrote that the MCU thread has not decoded yet: they were sent before
    # the stop and may land after it. (No await from here to the stop: nothing is sent.)
    in_flight = max(0, link.stats.tx_frames - k)
    rig.daemon.request_stop("SIGTERM")  # what the signal handler calls, synchronously

    def after_stop() -> list[tuple[float, ...]]:
        total, msgs = decoded()
        new = msgs[len(msgs) - min(total - k, len(msgs)) :] if total > k else []
        return [msg.wheel_rad_s for _t, msg in new if isinstance(msg, m.WheelSpeeds)]

    zero = (0.0, 0.0, 0.0, 0.0)
    await until(lambda: zero in after_stop(), what="a zero wheel command")
    await asyncio.sleep(0.2)
    cmds = after_stop()
    # frames already on the wire may land first; from the first zero on, only zeros
    assert all(c == zero for c in cmds[cmds.index(zero) :]), cmds
    # and the stop came first: only frames already on the wire precede it (the daemon
    # may repeat the zero command while it shuts down; repeats are harmless)
    assert cmds.index(zero) <= max(1, in_flight), (cmds, in_flight)
    await until(lambda: max(abs(w) for w in rig.mcu.wheel_speeds_rad_s) < 0.05, what="stop")


async def test_set_rate_changes_the_pose_stream_and_health_says_so(rig: Rig) -> None:
    assert (await rig.cmd(cmd="set_rate", hz=20))["ok"]
    assert rig.daemon.pose_loop.period_ns == 50_000_000
    status = await rig.cmd(cmd="status")
    assert status["health"]["motion"]["pose_rate_hz"] == pytest.approx(20.0)
    too_fast = await rig.cmd(cmd="set_rate", hz=5000)
    assert too_fast["ok"] is False and "out of range" in too_fast["error"]
    assert rig.daemon.pose_loop.period_ns == 50_000_000
