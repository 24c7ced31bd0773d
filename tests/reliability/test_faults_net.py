"""ZeroMQ and clock faults: a subscriber that never reads, subscribers that vanish, a
peer speaking garbage to the PUB port, and the wall clock stepping under the daemon.

Against the simulated daemon without its camera pipeline, as the command rows are and for
the same reason (tests/reliability/test_faults_commands.py): with the camera and the CNN
a clean-clone run on 2 cores published 99 poses in the wall-clock row's 3.5 s.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import random
import time
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import pytest
import zmq

from tests.host_stalls import HOST_STALL_S
from tests.reliability.inject import Observed, baseline, measure_fault
from tests.reliability.observe import observed
from tests.reliability.rig import DaemonRig, running_daemon, until
from tests.reliability.rows import EXPECTED, NA, RUNS, record

SLOW_S = 3.0
VANISHING_SUBS = 50
JUMP_S = 3600.0
# Published poses/s with the stalled subscriber, vs the same span just before. A publisher
# that blocked on it would publish next to nothing; under the tests' asyncio debug mode the
# loop itself wanders between 60 and 110 poses/s, and 8 runs measured 0.76-1.05.
RATE_KEPT = 0.5
RECEIVED_SHARE = 0.95  # of those, what the healthy subscriber must have received


def _tcp_addr(endpoint: str) -> tuple[str, int]:
    parts = urlsplit(endpoint.replace("tcp://", "http://"))
    assert parts.hostname and parts.port
    return parts.hostname, parts.port


NET_ROWS = ("sub-slow", "sub-vanished", "wall-clock-jump")
NET_TRIES = 3


def _net_cells(obs: Observed) -> tuple[str, str]:
    """(health, motors) cells of a network row, as the fault table states them."""
    return "all ok" if obs.overall == {"ok"} else "/".join(sorted(obs.overall)), obs.motors()


async def _net(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> dict[str, Any]:
    """The three rows measured on one daemon; measured again (at most NET_TRIES times) only
    when a row differs from the table AND the host stalled the daemon meanwhile, as
    :func:`tests.reliability.inject.measure_row` does for one row."""

    async def measure() -> dict[str, Any]:
        for attempt in range(1, NET_TRIES + 1):
            out: dict[str, Any] = {"attempts": attempt}
            where = tmp_path if attempt == 1 else tmp_path / f"try{attempt}"
            where.mkdir(exist_ok=True)
            async with running_daemon(where, None) as rig:
                assert rig.daemon.pub is not None
                pub = rig.daemon.pub.endpoint
                t0 = time.monotonic()
                out.update(await _slow(rig, pub))
                out.update(await _vanishing(rig, pub))
                out.update(await _clock(rig, monkeypatch))
                stall_s = rig.host.longest_s(t0)
            as_table = all(
                _net_cells(out[r]) == (EXPECTED[r].health, EXPECTED[r].motors) for r in NET_ROWS
            )
            if as_table or stall_s < HOST_STALL_S:
                return out
        return out

    return await observed("net", measure)


def _pose_rates(rig: DaemonRig, since: tuple[int, int, float]) -> tuple[float, float]:
    """(published, received by the rig's healthy subscriber) poses/s since ``since``."""
    seq0, poses0, t0 = since
    span_s = time.monotonic() - t0
    return (rig.daemon.pose_seq - seq0) / span_s, (rig.poses - poses0) / span_s


def _mark(rig: DaemonRig) -> tuple[int, int, float]:
    return rig.daemon.pose_seq, rig.poses, time.monotonic()


async def _slow(rig: DaemonRig, pub: str) -> dict[str, Any]:
    slow = rig.ctx.socket(zmq.SUB)
    slow.setsockopt(zmq.RCVHWM, 1)
    slow.setsockopt(zmq.RCVBUF, 4096)  # and a tiny kernel buffer: TCP backs up at once
    slow.setsockopt(zmq.LINGER, 0)
    # The same span without the stalled subscriber first: on a loaded machine the loop
    # itself publishes less than the configured rate, so the check is a ratio in one run.
    await baseline(rig)
    before = _mark(rig)
    await asyncio.sleep(SLOW_S)
    published_before, _ = _pose_rates(rig, before)
    jitter0 = rig.daemon.motion.loop.jitter.summary()

    def connect() -> None:
        slow.connect(pub)
        slow.subscribe(b"")

    during = _mark(rig)
    obs = await measure_fault(rig, "publisher", connect, None, hold_s=SLOW_S, resume_wait_s=2)
    seq_end, t_end = rig.daemon.pose_seq, time.monotonic()
    seq0, _poses0, t0 = during
    # Poses still on their way to the healthy subscriber count once they land: wait for the
    # last one published in the window (not longer than 2 s), then count by sequence number.
    with contextlib.suppress(AssertionError):
        await until(lambda: bool(rig.pose_seqs) and rig.pose_seqs[-1] >= seq_end - 1, 2.0)
    span_s = t_end - t0
    published = (seq_end - seq0) / span_s
    received = sum(1 for s in rig.pose_seqs if seq0 <= s < seq_end) / span_s
    slow.close(linger=0)
    return {"sub-slow": obs, "published_before_hz": published_before,
            "published_hz": published, "healthy_sub_rate_hz": received,
            "jitter_before": jitter0,
            "jitter_after": rig.daemon.motion.loop.jitter.summary()}  # fmt: skip


async def _vanishing(rig: DaemonRig, pub: str) -> dict[str, Any]:
    rng = random.Random(3)
    host, port = _tcp_addr(pub)
    sent = {"garbage_bytes": 0, "subs": 0}

    async def churn() -> None:
        for i in range(VANISHING_SUBS):
            sub = rig.ctx.socket(zmq.SUB)
            sub.setsockopt(zmq.LINGER, 0)
            sub.connect(pub)
            sub.subscribe(b"pose")
            await asyncio.sleep(0.02)
            sub.close(linger=0)  # gone without a goodbye
            sent["subs"] += 1
            if i % 10 == 0:  # a peer that is not ZeroMQ at all
                _reader, writer = await asyncio.open_connection(host, port)
                data = rng.randbytes(2048)
                writer.write(data)
                sent["garbage_bytes"] += len(data)
                await writer.drain()
                writer.transport.abort()  # RST, not FIN

    tasks: list[asyncio.Task[None]] = []
    obs = await measure_fault(
        rig, "publisher", lambda: tasks.append(asyncio.create_task(churn())),
        lambda: asyncio.gather(*tasks), hold_s=1.5, resume_wait_s=5,
    )  # fmt: skip
    return {"sub-vanished": obs, **sent}


async def _clock(rig: DaemonRig, monkeypatch: pytest.MonkeyPatch) -> dict[str, Any]:
    real = time.time
    offset = {"s": 0.0}
    monkeypatch.setattr(time, "time", lambda: real() + offset["s"])
    seq0 = rig.daemon.pose_seq

    async def steps() -> None:
        await asyncio.sleep(0.5)  # a few health messages at the true time first
        offset["s"] = JUMP_S
        await asyncio.sleep(1.0)
        offset["s"] = -JUMP_S  # 2 h back from the first step

    tasks: list[asyncio.Task[None]] = []
    try:
        obs = await measure_fault(
            rig, "publisher", lambda: tasks.append(asyncio.create_task(steps())),
            lambda: asyncio.gather(*tasks), hold_s=2.5, resume_wait_s=2,
        )  # fmt: skip
    finally:
        monkeypatch.setattr(time, "time", real)
    return {"wall-clock-jump": obs, "poses_during_jump": rig.daemon.pose_seq - seq0}


def _net_row(row_id: str, obs: Observed, test: str, said: str, **extra: Any) -> None:
    health, motors = _net_cells(obs)
    record(
        row_id, outcome=RUNS, health=health, motors=motors, resumed=NA,
        detect_s=obs.detect_s, said=said, test=f"{__name__}::{test}", **extra,
    )  # fmt: skip


async def test_slow_subscriber(tmp_path: Path, monkeypatch) -> None:
    got = await _net(tmp_path, monkeypatch)
    before, published, rate = (
        got["published_before_hz"],
        got["published_hz"],
        got["healthy_sub_rate_hz"],
    )
    # The publisher kept its pace (generous: the machine is shared, and the two spans are
    # a few seconds apart), and the healthy subscriber got what it published (ZeroMQ drops
    # for the stalled one only; a few messages may still be in flight).
    assert published >= RATE_KEPT * before, (
        f"a stalled subscriber slowed the publisher: {published:.0f} poses/s, "
        f"{before:.0f} poses/s just before it connected"
    )
    assert rate >= RECEIVED_SHARE * published, (
        f"the healthy subscriber got {rate:.0f} of {published:.0f} poses/s published"
    )
    _net_row(
        "sub-slow", got["sub-slow"], "test_slow_subscriber",
        f"pose messages to a healthy subscriber meanwhile: {rate:.0f} Hz "
        f"({before:.0f} Hz published before it connected)",
        healthy_sub_rate_hz=round(rate, 1), published_before_hz=round(before, 1),
        control_jitter_p99_ms=got["jitter_after"]["p99"],
    )  # fmt: skip


async def test_vanished_subscribers(tmp_path: Path, monkeypatch) -> None:
    got = await _net(tmp_path, monkeypatch)
    assert got["subs"] == VANISHING_SUBS and got["garbage_bytes"] > 0
    _net_row(
        "sub-vanished", got["sub-vanished"], "test_vanished_subscribers",
        f"{got['subs']} subscribers gone, {got['garbage_bytes']} B of raw garbage at the PUB port",
        garbage_bytes=got["garbage_bytes"],
    )  # fmt: skip


async def test_wall_clock_jump(tmp_path: Path, monkeypatch) -> None:
    got = await _net(tmp_path, monkeypatch)
    obs: Observed = got["wall-clock-jump"]
    steps = [b - a for a, b in itertools.pairwise(obs.wall_t)]
    # the published wall time did step (the fault was real) ...
    assert max(steps) > JUMP_S / 2 and min(steps) < -JUMP_S, steps
    # ... and nothing that runs on monotonic time noticed: poses kept flowing at rate
    assert got["poses_during_jump"] > 100
    _net_row(
        "wall-clock-jump", obs, "test_wall_clock_jump",
        f"published t stepped {max(steps):+.0f} s and {min(steps):+.0f} s; "
        f"{got['poses_during_jump']} poses meanwhile",
    )  # fmt: skip
