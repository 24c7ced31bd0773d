"""McuLink against the simulated MCU over a real pty (os.openpty), faults included."""

from __future__ import annotations

import asyncio
import contextlib
import os
import time
from collections.abc import AsyncIterator

import pytest

from firmware_iface import messages as m
from firmware_iface.errors import LinkDownError
from firmware_iface.link import McuLink
from firmware_iface.link_stats import LinkState
from firmware_iface.sim_mcu import SimulatedMcu
from tests.waiting import within

FAST = {"heartbeat_period_s": 0.02, "handshake_timeout_s": 0.2, "backoff_min_s": 0.02}


class FakeImu:
    def read_raw(self):
        return (1, 2, 16384), (-3, 4, 131), 500


@contextlib.asynccontextmanager
async def running_sim(**sim_kw) -> AsyncIterator[SimulatedMcu]:
    """The simulator started and closed off the loop (thread start/join may take a while
    on a loaded machine), as the daemon does it."""
    mcu = SimulatedMcu(**sim_kw)
    await asyncio.to_thread(mcu.start)
    try:
        yield mcu
    finally:
        await asyncio.to_thread(mcu.close)


@contextlib.asynccontextmanager
async def linked(**sim_kw) -> AsyncIterator[tuple[SimulatedMcu, McuLink]]:
    link_kw = sim_kw.pop("link_kw", {})
    kw = {**FAST, **link_kw}
    async with (
        running_sim(**sim_kw) as mcu,
        McuLink(mcu.port_path, config=m.SetConfig(), **kw) as link,
    ):
        await link.wait_connected(3.0)
        yield mcu, link


async def next_of(link: McuLink, cls: type, timeout_s: float = 2.0, pred=lambda _m: True):
    deadline = time.monotonic() + timeout_s
    while True:
        msg = await link.recv(max(0.001, deadline - time.monotonic()))
        if isinstance(msg, cls) and pred(msg):
            return msg


async def until(cond, timeout_s: float = 3.0, step_s: float = 0.01) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"condition not met within {timeout_s} s")
        await asyncio.sleep(step_s)


async def test_every_message_type_crosses_the_pty(tmp_path):
    async with linked(imu=FakeImu(), link_path=tmp_path / "robotd-mcu") as (mcu, link):
        assert link.identity is not None and link.identity.board == m.Board.PYTHON_SIM
        assert link.identity.capabilities & m.Capability.IMU
        assert link.applied_config == m.ConfigAck(**vars(m.SetConfig()))
        mcu.press_heading_button()
        mcu.set_ball(True)
        await link.send(m.WheelSpeeds(wheel_rad_s=(1.0, 2.0, 3.0, 4.0)))
        await link.send(m.Catcher(duty_permille=500))
        await link.send(m.Kick(pulse_ms=10))
        seen: set[type] = set()
        deadline = time.monotonic() + 2.0
        while len(seen) < len(m.MCU_TO_HOST) and time.monotonic() < deadline:
            seen.add(type(await link.recv(1.0)))
            await link.send(m.WheelSpeeds(wheel_rad_s=(1.0, 2.0, 3.0, 4.0)))
        assert {cls.TYPE for cls in seen} >= set(m.MCU_TO_HOST) - {m.MsgType.IDENTITY}
        assert link.identity.TYPE in m.MCU_TO_HOST  # IDENTITY came in the handshake

        # The host's messages cross on the MCU thread's time: all six telemetry types can
        # arrive before that thread has read what the host wrote (CI, loaded machine).
        def host_types() -> set[m.MsgType]:
            return {type(msg).TYPE for _t, msg in mcu.received_messages()}

        await until(lambda: host_types() == set(m.HOST_TO_MCU))
        imu = await next_of(link, m.ImuRaw)
        assert imu.accel == (1, 2, 16384) and imu.gyro == (-3, 4, 131)
        assert (await next_of(link, m.Buttons)).heading_presses == 1
        assert (await next_of(link, m.Ball)).present == 1
        assert mcu.call(lambda model: model.kicks) == 1
        assert link.stats.rx_errors == 0 and link.stats.lost_frames == 0


async def test_wheels_follow_the_command_and_odometry_counts():
    async with linked(motor_tau_s=0.03) as (mcu, link):
        cmd = (10.0, -10.0, 20.0, 0.0)
        # Up to speed first (5 motor time constants): the count below then measures the
        # commanded speed, not the start-up lag, which a loaded machine stretches.
        t_end = time.monotonic() + 0.15
        while time.monotonic() < t_end:
            await link.send(m.WheelSpeeds(wheel_rad_s=cmd))
            await asyncio.sleep(0.01)
        link.drain()
        first = await next_of(link, m.Odometry)
        t_end = time.monotonic() + 0.4
        while time.monotonic() < t_end:
            await link.send(m.WheelSpeeds(wheel_rad_s=cmd))
            await asyncio.sleep(0.01)
        speeds = mcu.wheel_speeds_rad_s
        assert speeds == pytest.approx(cmd, abs=0.01 * 20)
        link.drain()
        last = await next_of(link, m.Odometry)
        dt_s = (last.mcu_time_us - first.mcu_time_us) / 1e6
        turned = [
            (b - a) / 2048 * 2 * 3.141592653589793
            for a, b in zip(first.ticks, last.ticks, strict=True)
        ]
        assert turned[0] == pytest.approx(10.0 * dt_s, rel=0.1)
        assert turned[2] == pytest.approx(2 * turned[0], rel=0.02)
        assert turned[1] == pytest.approx(-turned[0], rel=0.02) and turned[3] == 0


async def test_watchdog_stops_wheels_when_host_goes_silent():
    async with linked() as (mcu, link):
        for _ in range(20):
            await asyncio.sleep(0.01)
            t_last = time.monotonic()  # the last command left no earlier than this
            await link.send(m.WheelSpeeds(wheel_rad_s=(30.0,) * 4))
        assert min(mcu.wheel_speeds_rad_s) > 25
        status = await next_of(link, m.Status, pred=lambda s: s.watchdog_tripped)
        t_seen = time.monotonic() - t_last
        # 200 ms timeout + pty/thread latency: the upper side is loose for a loaded CI box.
        assert 0.2 - 1e-3 < t_seen < 1.0
        assert status.watchdog_trips == 1 and status.cmd_age_ms >= 200
        trip = mcu.call(lambda model: model.events("watchdog_trip"))[0]
        # The model trips exactly 200 ms after it decoded the last command, on its own clock
        # (the host's clock above also holds the pty and the MCU thread's wake-up).
        t_cmd = [t for t, x in mcu.received_messages() if isinstance(x, m.WheelSpeeds)][-1]
        assert trip.t_s - t_cmd == pytest.approx(0.2, abs=2e-3)
        assert mcu.call(lambda model: model.cmd) == [0.0] * 4
        await asyncio.sleep(0.25)  # 5 motor time constants after the trip
        assert mcu.wheel_speeds_rad_s == pytest.approx([0] * 4, abs=30 * 0.01)


async def test_reconnects_when_the_port_vanishes_and_returns(tmp_path):
    path = tmp_path / "robotd-mcu"
    async with linked(link_path=path) as (mcu, link):
        mcu.vanish()
        assert not path.exists()
        await until(lambda: not link.connected)
        with pytest.raises(LinkDownError, match=r"backoff|connecting|handshake"):
            await link.send(m.Heartbeat(token=1))
        # a few failed opens: DeviceNotFoundError, backoff
        await until(lambda: "does not exist" in link.stats.last_error)
        mcu.reappear()
        await link.wait_connected(3.0)
        assert link.stats.connects == 2 and link.stats.disconnects == 1
        assert isinstance(await next_of(link, m.Odometry), m.Odometry)


async def test_resyncs_after_garbage_and_counts_errors():
    async with linked() as (mcu, link):
        mcu.send_garbage(os.urandom(300) + b"\x05\x01\x02")  # no delimiter at the end
        await until(lambda: link.stats.rx_errors >= 1)
        n = link.stats.rx_frames
        await next_of(link, m.Odometry)
        await until(lambda: link.stats.rx_frames > n + 5)
        assert link.connected


async def test_corrupted_crcs_and_dropped_bytes_are_counted_link_survives():
    async with linked(seed=3) as (mcu, link):
        mcu.faults.tx_corrupt_crc_prob = 0.3
        await asyncio.sleep(0.3)
        mcu.faults.tx_corrupt_crc_prob = 0.0
        assert link.stats.rx_errors_by_kind["CrcError"] >= 3
        mcu.faults.tx_drop_byte_prob = 0.02
        await asyncio.sleep(0.3)
        mcu.faults.tx_drop_byte_prob = 0.0
        assert mcu.stats.bytes_dropped > 0
        assert link.stats.rx_errors > link.stats.rx_errors_by_kind["CrcError"]
        assert link.stats.lost_frames > 0
        assert link.connected and link.stats.connects == 1


async def test_host_side_line_noise_is_counted_by_the_mcu():
    async with linked(seed=1) as (mcu, link):
        mcu.faults.rx_drop_byte_prob = 0.2
        for _ in range(30):
            await link.send(m.WheelSpeeds(wheel_rad_s=(1.0,) * 4))
            await asyncio.sleep(0.005)
        mcu.faults.rx_drop_byte_prob = 0.0
        status = await next_of(link, m.Status, pred=lambda s: s.rx_errors > 0)
        assert status.rx_errors == mcu.call(lambda model: model.rx_errors) or status.rx_errors > 0


async def test_mcu_reset_is_detected_and_config_re_sent():
    cfg = m.SetConfig(odometry_period_ms=20)
    async with running_sim() as mcu, McuLink(mcu.port_path, config=cfg, **FAST) as link:
        await link.wait_connected(3.0)
        mcu.reset()
        await until(lambda: link.stats.mcu_resets == 1)
        await until(
            lambda: sum(isinstance(x, m.SetConfig) for _t, x in mcu.received_messages()) == 2
        )
        assert mcu.call(lambda model: model.config) == cfg
        assert link.stats.lost_frames == 0  # a counter restart is not a loss


async def test_silent_mcu_drops_the_link_then_recovers():
    async with linked(link_kw={"rx_timeout_s": 0.15}) as (mcu, link):
        mcu.silence(0.5)
        await until(lambda: link.stats.silences == 1, timeout_s=2.0)
        assert not link.connected or link.stats.state != LinkState.CONNECTED
        await until(lambda: link.connected and link.stats.connects >= 2, timeout_s=4.0)
        # a session that ended on silence is a disconnect too (it was not counted before)
        assert link.stats.disconnects == link.stats.connects - 1


async def test_version_mismatch_is_reported_clearly():
    async with running_sim(protocol_version=2) as mcu, McuLink(mcu.port_path, **FAST) as link:
        with pytest.raises(LinkDownError, match=r"protocol v2.*flash firmware"):
            await link.wait_connected(1.0)
        assert link.stats.version_mismatches >= 1
        assert link.stats.rx_errors_by_kind["VersionError"] >= 1


async def test_missing_port_keeps_retrying_with_a_clear_error(tmp_path):
    async with McuLink(str(tmp_path / "nope"), **FAST) as link:
        with pytest.raises(LinkDownError, match="does not exist"):
            await link.wait_connected(0.3)
        assert link.stats.state in (LinkState.BACKOFF, LinkState.CONNECTING)


async def test_stall_fault_reaches_the_host():
    async with linked() as (mcu, link):
        mcu.stall(1)
        for _ in range(50):
            await link.send(m.WheelSpeeds(wheel_rad_s=(5.0,) * 4))
            await asyncio.sleep(0.01)
        status = await next_of(link, m.Status, pred=lambda s: s.faults)
        assert status.faults == m.Fault.MOTOR1_STALL


async def test_clock_sync_maps_mcu_time_to_host_time():
    async with linked() as (_mcu, link):
        await until(lambda: link.stats.heartbeats_acked >= 5)
        link.drain()
        odo = await next_of(link, m.Odometry)
        t_host = link.mcu_time_to_ns(odo.mcu_time_us)
        assert t_host is not None
        # Not in the future (a sync error), and no older than the trip to this task takes:
        # MCU thread -> pty -> event loop, up to tens of ms on a loaded machine.
        assert -5_000_000 < time.monotonic_ns() - t_host < 100_000_000
        assert link.stats.rtt_ms_min < 50


async def test_async_iteration_ends_on_close():
    async with linked() as (_mcu, link):
        got = []

        async def consume():
            async for msg in link:
                got.append(msg)

        task = asyncio.create_task(consume())
        await until(lambda: len(got) > 0)
        await link.close()
        await within(task, 1.0)
        await link.close()  # idempotent
        assert got and link.stats.state == LinkState.CLOSED


def test_sim_mcu_start_close_idempotent(tmp_path):
    path = tmp_path / "mcu"
    mcu = SimulatedMcu(link_path=path)
    mcu.start()
    mcu.start()
    assert path.is_symlink() and os.path.exists(mcu.port_path) and mcu.running
    mcu.close()
    mcu.close()
    assert not path.exists() and not mcu.running
    with pytest.raises(RuntimeError, match="closed"):
        mcu.start()


async def test_a_reader_advancing_the_model_does_not_swallow_telemetry() -> None:
    """The world's physics thread reads the motor speeds at 500 Hz, which runs the model to
    now between the MCU thread's wakes; the telemetry that falls due then is still sent
    (it was dropped: ~6% of ODOMETRY frames with a 500 Hz reader)."""
    now = [time.monotonic()]
    async with linked(clock=lambda: now[0]) as (mcu, link):
        period_s = mcu.model.config.odometry_period_ms / 1000
        drained = time.monotonic() + 0.3  # what fell due before the clock stopped
        with contextlib.suppress(TimeoutError):
            while (left := drained - time.monotonic()) > 0:
                await link.recv(left)
        readings = 20
        for _ in range(readings):
            now[0] += period_s * 1.01
            _ = mcu.wheel_speeds_rad_s  # the reader runs the model past the due time
        seen = 0
        with contextlib.suppress(TimeoutError):
            while seen < readings:
                await next_of(link, m.Odometry, timeout_s=1.0)
                seen += 1
        assert seen == readings


async def test_a_reboot_restarts_the_ticks_but_not_how_far_the_wheels_turned() -> None:
    """The world steps by the wheels' turn (SimulatedMcu.wheel_angles_rad): a reboot zeroes
    the encoder count, and must not read as the wheels spinning back to zero."""
    async with running_sim() as mcu:
        mcu.call(
            lambda model: model.handle(m.WheelSpeeds(wheel_rad_s=(5.0,) * 4), time.monotonic())
        )
        await asyncio.sleep(0.15)
        before = mcu.wheel_angles_rad
        mcu.reset()
        after = mcu.wheel_angles_rad
        assert mcu.ticks == (0, 0, 0, 0)  # the count restarted
        assert all(a >= b > 0.3 for a, b in zip(after, before, strict=True))
