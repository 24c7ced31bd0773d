"""Hardware in the loop: the C firmware in simavr (ATmega2560, 16 MHz, real time), UART0
on a pty, driven by the Python McuLink. Skips, naming the Debian packages, without tools."""

from __future__ import annotations

import asyncio
import math
import time

import pytest

from firmware_iface import messages as m
from firmware_iface import simavr
from firmware_iface.link import McuLink

MISSING = simavr.missing_packages("firmware", "harness")
pytestmark = pytest.mark.skipif(
    bool(MISSING), reason=f"simavr HIL needs Debian packages: apt-get install {' '.join(MISSING)}"
)
LINK_KW = {"heartbeat_period_s": 0.05, "handshake_timeout_s": 0.3, "backoff_min_s": 0.05}
TICKS_PER_REV = 2048


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    return simavr.build(tmp_path_factory.mktemp("fw"), "firmware", "harness")


@pytest.fixture
def avr(built):
    with simavr.SimavrMcu(built.harness, built.sim_elf) as mcu:
        yield mcu


def _speeds(a: m.Odometry, b: m.Odometry) -> list[float]:
    dt = (b.mcu_time_us - a.mcu_time_us) / 1e6
    return [
        (tb - ta) / TICKS_PER_REV * 2 * math.pi / dt
        for ta, tb in zip(a.ticks, b.ticks, strict=True)
    ]


async def _run_for(link: McuLink, duration_s: float, cmd=None) -> list[m.Message]:
    """Everything received for ``duration_s``, sending ``cmd`` every 10 ms if given."""
    out: list[m.Message] = []
    end = time.monotonic() + duration_s
    while time.monotonic() < end:
        if cmd is not None:
            await link.send(m.WheelSpeeds(wheel_rad_s=cmd))
        out += link.drain()
        await asyncio.sleep(0.01)
    return out


def _of(msgs, cls):
    return [x for x in msgs if isinstance(x, cls)]


async def _collect_until(link: McuLink, done, timeout_s: float = 3.0) -> list[m.Message]:
    """Everything received until ``done(messages)`` holds (AssertionError after
    ``timeout_s``): simavr runs on the wall clock and lags on a loaded machine, so a fixed
    wait can end before the firmware has answered."""
    out: list[m.Message] = []
    deadline = time.monotonic() + timeout_s
    while not done(out):
        assert time.monotonic() < deadline, f"not received within {timeout_s} s: {out[-5:]}"
        await asyncio.sleep(0.01)
        out += link.drain()
    return out


async def test_handshake_identity_and_config(avr):
    async with McuLink(avr.port_path, config=m.SetConfig(status_period_ms=50), **LINK_KW) as link:
        ident = await link.wait_connected(3.0)
        assert ident.board == m.Board.SIMAVR and (ident.fw_major, ident.fw_minor) == (1, 0)
        assert ident.ticks_per_rev == TICKS_PER_REV and ident.watchdog_timeout_ms == 200
        assert not ident.capabilities & m.Capability.IMU  # no MPU6050 on simavr's TWI bus
        assert link.applied_config == m.ConfigAck(**vars(m.SetConfig(status_period_ms=50)))
        # The input baseline follows the IDENTITY answer (before the CONFIG_ACK).
        first = link.drain()
        answer = next(i for i, x in enumerate(first) if isinstance(x, m.Identity) and x.nonce)
        ack = next(i for i, x in enumerate(first) if isinstance(x, m.ConfigAck))
        between = {type(x) for x in first[answer:ack]}
        assert {m.Buttons, m.Ball, m.Status} <= between
        # 20 Hz now: 4 in 0.2 s nominal (the default period would take seconds)
        got = await _collect_until(link, lambda out: len(_of(out, m.Status)) >= 4, 2.0)
        statuses = _of(got, m.Status)
        assert statuses[-1].battery_mv == pytest.approx(16000, abs=50)
        assert statuses[-1].faults == 0
        assert link.stats.rtt_ms_min < 50


async def test_wheels_stop_within_the_timeout_when_the_host_goes_silent(avr):
    cmd = (10.0, -10.0, 20.0, 0.0)
    async with McuLink(avr.port_path, **LINK_KW) as link:
        await link.wait_connected(3.0)
        got = await _run_for(link, 0.6, cmd)  # commands at ~100 Hz
        odo = _of(got, m.Odometry)
        running = _speeds(odo[-11], odo[-1])  # the last 100 ms of MCU time
        assert running == pytest.approx(cmd, rel=0.03, abs=0.2)
        trips_before = _of(got, m.Status)[-1].watchdog_trips  # 0 unless the host was starved
        # The host goes silent (it keeps reading, but sends no more WHEEL_SPEEDS).
        t_silent_us = odo[-1].mcu_time_us
        after: list[m.Message] = [odo[-1]]
        # Wait in MCU time (simavr may lag the wall clock on a loaded machine): until
        # 0.8 s of MCU time after the last command, or 5 s of wall time.
        end = time.monotonic() + 5.0
        while (
            time.monotonic() < end
            and _of(after, m.Odometry)[-1].mcu_time_us - t_silent_us < 800_000
        ):
            after += link.drain()
            await asyncio.sleep(0.01)
        trips = [
            s for s in _of(after, m.Status) if s.watchdog_tripped and s.mcu_time_us > t_silent_us
        ]
        assert trips, "no STATUS with WATCHDOG_TRIPPED"
        trip = trips[0]
        assert trip.watchdog_trips == trips_before + 1
        # The MCU's own measure: 200 ms (the default timeout) since the last command, to
        # within one pass of its main loop and the 1 ms clock granularity.
        assert 200 <= trip.cmd_age_ms <= 205
        # Not earlier either: every STATUS before the trip had a younger command.
        before = [s for s in _of(after, m.Status) if s.mcu_time_us < trip.mcu_time_us]
        assert all(not s.watchdog_tripped and s.cmd_age_ms < 200 for s in before)
        # Motor set-points are zero from the trip on; the plant decays with τ = 50 ms, so
        # 250 ms after the trip the wheels are below 1 % of the command.
        late = [o for o in _of(after, m.Odometry) if o.mcu_time_us >= trip.mcu_time_us + 250_000]
        assert len(late) >= 11
        stopped = _speeds(late[0], late[10])
        assert max(abs(s) for s in stopped) < 0.01 * 20.0
        assert late[-1].ticks == pytest.approx(late[-2].ticks, abs=2)
        # A new command clears the trip and the wheels turn again.
        odo = _of(await _run_for(link, 0.4, cmd), m.Odometry)
        assert _speeds(odo[-11], odo[-1]) == pytest.approx(cmd, rel=0.03, abs=0.2)


async def test_button_ball_and_battery_inputs(avr):
    async with McuLink(avr.port_path, **LINK_KW) as link:
        await link.wait_connected(3.0)
        avr.press_heading_button(True)
        avr.set_ball_mv(4000)
        avr.set_battery_mv(12800)
        got = await _collect_until(
            link, lambda out: any(b.state == m.Button.HEADING_OFFSET for b in _of(out, m.Buttons))
        )
        avr.press_heading_button(False)

        def answered(out: list[m.Message]) -> bool:
            buttons, ball, status = _of(out, m.Buttons), _of(out, m.Ball), _of(out, m.Status)
            return bool(
                buttons and buttons[-1].state == 0 and ball and ball[-1].present
                and status and status[-1].faults & m.Fault.BATTERY_LOW
            )  # fmt: skip

        got += await _collect_until(link, answered)
        buttons = _of(got, m.Buttons)
        assert buttons[-1].heading_presses == 1 and buttons[-1].state == 0
        ball = _of(got, m.Ball)[-1]
        assert ball.present == 1 and ball.raw == pytest.approx(4000 * 1023 / 5000, abs=2)
        status = _of(got, m.Status)[-1]
        assert status.faults & m.Fault.BATTERY_LOW
        assert status.battery_mv == pytest.approx(12800, abs=50)


async def test_malformed_host_frames_are_counted_by_the_firmware(avr):
    async with McuLink(avr.port_path, **LINK_KW) as link:
        await link.wait_connected(3.0)
        assert link._transport is not None
        link._transport.write(b"\x05\x01\x02\x03\x04\x00" + bytes.fromhex("09010203") + b"\x00")
        got = await _collect_until(
            link, lambda out: any(x.rx_errors >= 2 for x in _of(out, m.Status))
        )
        status = next(x for x in _of(got, m.Status) if x.rx_errors >= 2)
        assert status.rx_errors == 2
        assert link.connected
