"""Fuzz the command socket of the running daemon: nothing crashes, nothing moves.

Against the whole daemon (simulated robot, vision off to leave the CPU to the fuzzer), on a
random loopback port, bounded in count and time:

- random JSON (any value, nested), and every command with each argument replaced by a
  wrong type, a non-finite token, a huge or out-of-range number, extra keys;
- huge requests: just over the 4 KiB command limit, 60 KiB, and 1 MiB (over ZeroMQ's
  MAXMSGSIZE: libzmq drops that peer; the daemon serves the next one);
- multi-frame requests, a pipelining DEALER that never waits, raw TCP garbage;
- a flood from several clients at once.

Every well-formed request gets exactly one reply; the malformed ones ``ok: false``. While
the robot is stopped, not one non-zero wheel command reaches the MCU; while it is driving
under a valid command, the malformed ones do not change that command. The daemon stays
healthy, keeps publishing and keeps pinging the watchdog.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import random
import time
from pathlib import Path
from typing import Any

import zmq

from firmware_iface import messages as m
from robotd.net.commands import request
from tests.reliability.rig import DaemonRig, running_daemon, until
from tests.waiting import within

SEED = 20240612
RANDOM_JSON = 400
FLOOD_CLIENTS = 8
FLOOD_EACH = 150
PIPELINED = 800  # under the REP + DEALER high-water marks: every reply must arrive
PHASE_BUDGET_S = 60.0  # every phase must finish in this (a hang is a failure, not a wait)
DRIVING_FUZZ = 300  # malformed requests while the robot drives
DRIVING_CHUNK = 50  # sent between two renewals of the valid command
REPLY_TIMEOUT_S = 5.0

COMMANDS = ("status", "start", "stop", "goto", "velocity", "set_heading_offset", "set_pose",
            "set_rate")  # fmt: skip
ARGS = ("x", "y", "theta", "vx", "vy", "omega", "timeout", "hz")
WEIRD: list[Any] = [
    "1", "north", "", "NaN", True, False, None, [], [1.0], {}, {"x": 1}, 10**400, -(10**400),
    1e308, -1e308, 1e-320, 2**63, -1, 1e9, "\u0000", "\ud7ff" * 50,
]  # fmt: skip


def random_json(rng: random.Random, depth: int = 0) -> Any:
    """Any JSON value, nesting at most 4 deep."""
    kind = rng.randrange(8 if depth < 4 else 5)
    if kind == 0:
        return None
    if kind == 1:
        return rng.random() < 0.5
    if kind == 2:
        return rng.choice([rng.randint(-(2**70), 2**70), rng.uniform(-1e6, 1e6)])
    if kind == 3:
        return "".join(chr(rng.randrange(0x20, 0x2FF)) for _ in range(rng.randrange(12)))
    if kind == 4:
        return rng.choice(WEIRD)
    if kind == 5:
        return [random_json(rng, depth + 1) for _ in range(rng.randrange(5))]
    keys = [rng.choice([*ARGS, "cmd", "v", "zz", ""]) for _ in range(rng.randrange(6))]
    return {k: random_json(rng, depth + 1) for k in keys}


def malformed_commands(rng: random.Random) -> list[bytes]:
    """Requests that must all be refused (none is a valid command)."""
    out: list[bytes] = []
    for _ in range(RANDOM_JSON):
        value = random_json(rng)
        if isinstance(value, dict) and value.get("cmd") in COMMANDS:
            value["zz_unknown"] = 1  # an unknown key makes any command invalid
        out.append(json.dumps(value).encode())
    for cmd in ("goto", "velocity", "set_pose", "set_rate", "set_heading_offset"):
        base: dict[str, Any] = {"goto": {"x": 1.0, "y": 1.0}, "velocity": {"vx": 0, "vy": 0,
                                "omega": 0}, "set_pose": {"x": 1, "y": 1, "theta": 0},
                                "set_rate": {"hz": 10}, "set_heading_offset": {"theta": 0}}[cmd]  # fmt: skip
        for key in base:
            for bad in WEIRD:
                if bad is None and key == "theta" and cmd == "set_heading_offset":
                    continue  # null for an optional argument means "not given" (schema.py)
                if (
                    isinstance(bad, int | float)
                    and not isinstance(bad, bool)
                    and _in_range(key, bad)
                ):
                    continue  # a number that is actually valid here
                out.append(json.dumps({"cmd": cmd, **base, key: bad}).encode())
    out += [b"", b"{", b"\xff\xfe", b"null", b"[]", b'{"cmd": "status"} x', b'{"cmd":"stop","v":2}',
            b'{"cmd": "goto", "x": NaN, "y": 1}', b'{"cmd": "goto", "x": Infinity, "y": 1}',
            b'{"cmd": "velocity", "vx": 1e999, "vy": 0, "omega": 0}',
            b'{"cmd": "START"}', b'{"Cmd": "start"}', b'{"cmd": ["start"]}',
            b'{"cmd": "start", "cmd": "stop", "x": 1}']  # fmt: skip
    return out


def _in_range(key: str, value: float) -> bool:
    lo, hi = {"x": (-0.625, 7.375), "y": (-1.0, 10.0), "theta": (-math.pi, math.pi),
              "vx": (-2, 2), "vy": (-2, 2), "omega": (-4, 4), "hz": (0.1, 1000)}[key]  # fmt: skip
    return lo <= value <= hi


async def _send_all(rig: DaemonRig, payloads: list[bytes]) -> list[dict[str, Any]]:
    assert rig.daemon.cmd is not None
    ep = rig.daemon.cmd.endpoint
    return [await request(ep, p, context=rig.ctx, timeout_s=REPLY_TIMEOUT_S) for p in payloads]


def _nonzero_wheel_commands(rig: DaemonRig, since: float) -> int:
    return sum(
        1
        for t, msg in rig.sim.mcu.received_messages()
        if t >= since and isinstance(msg, m.WheelSpeeds) and any(w != 0 for w in msg.wheel_rad_s)
    )


async def _huge_and_odd(rig: DaemonRig) -> dict[str, Any]:
    assert rig.daemon.cmd is not None
    ep = rig.daemon.cmd.endpoint
    out: dict[str, Any] = {}
    for size in (4097, 60_000):
        body = json.dumps({"cmd": "status", "pad": "x" * size}).encode()
        reply = await request(ep, body, context=rig.ctx, timeout_s=REPLY_TIMEOUT_S)
        assert reply["ok"] is False and "limit" in reply["error"], reply
    # 1 MiB: over ZMQ_MAXMSGSIZE; libzmq drops the peer without a reply
    try:
        await request(ep, b"{" + b" " * (1 << 20) + b"}", context=rig.ctx, timeout_s=1.5)
        out["mib_replied"] = True
    except TimeoutError:
        out["mib_replied"] = False
    # several frames in one request
    req = rig.ctx.socket(zmq.REQ)
    req.setsockopt(zmq.LINGER, 0)
    req.connect(ep)
    await req.send_multipart([b'{"cmd": "start"}', b'{"cmd": "start"}'])
    reply = json.loads(await within(req.recv(), REPLY_TIMEOUT_S))
    req.close(linger=0)
    assert reply["ok"] is False and "frames" in reply["error"], reply
    return out


async def _raw_garbage(rig: DaemonRig) -> int:
    """Peers that are not ZeroMQ at all: random bytes at the port, then a reset."""
    assert rig.daemon.cmd is not None
    host, port = rig.daemon.cmd.endpoint.removeprefix("tcp://").rsplit(":", 1)
    rng = random.Random(SEED + 1)
    sent = 0
    for _ in range(5):
        _r, w = await asyncio.open_connection(host, int(port))
        data = rng.randbytes(4096)
        w.write(data)
        await w.drain()
        w.transport.abort()
        sent += len(data)
    return sent


async def _pipelined_flood(rig: DaemonRig) -> tuple[int, int]:
    """A DEALER that fires PIPELINED requests without waiting for the replies.

    Returns (requests the daemon handled, replies that arrived). Every request must be
    handled and refused. ZeroMQ's REP drops a reply it cannot route at once (it never
    blocks for one peer), so replies to a client that does not read may be lost; the test
    asks for nearly all, not all.
    """
    cmd = rig.daemon.cmd
    assert cmd is not None
    handled0 = cmd.served + cmd.refused
    dealer = rig.ctx.socket(zmq.DEALER)
    dealer.setsockopt(zmq.LINGER, 0)
    dealer.connect(cmd.endpoint)
    got = 0
    try:
        for i in range(PIPELINED):
            bad = b'{"cmd": "goto", "x": "far"}' if i % 2 else b'{"cmd": "status", "x": 1}'
            await dealer.send_multipart([b"", bad])
            if i % 50 == 49:
                await asyncio.sleep(0)  # zmq.asyncio sends without suspending: let others run
        with contextlib.suppress(TimeoutError):
            while got < PIPELINED:
                _empty, raw = await within(dealer.recv_multipart(), REPLY_TIMEOUT_S)
                assert json.loads(raw)["ok"] is False
                got += 1
                if got % 50 == 0:
                    await asyncio.sleep(0)
    finally:
        dealer.close(linger=0)
    return cmd.served + cmd.refused - handled0, got


async def _client_flood(rig: DaemonRig, rng: random.Random) -> int:
    payloads = malformed_commands(rng)

    async def client(k: int) -> int:
        sub = [payloads[(k * 37 + i * 11) % len(payloads)] for i in range(FLOOD_EACH)]
        replies = await _send_all(rig, sub)
        assert all(r["ok"] is False for r in replies)
        return len(replies)

    return sum(await asyncio.gather(*(client(k) for k in range(FLOOD_CLIENTS))))


async def test_fuzzing_the_command_socket_moves_nothing(tmp_path: Path) -> None:
    rng = random.Random(SEED)
    # The rig has no other robot on the field (rig_config): one that drives into ours
    # while it stands would move it, and "the fuzz moved nothing" could not be told.
    async with running_daemon(tmp_path, None) as rig:
        d = rig.daemon
        await until(lambda: rig.health()["state"] == "ok", 20.0, "a healthy daemon")
        pose0 = d.ekf.estimate()
        rate0 = d.pose_loop.period_ns
        t_fuzz = time.monotonic()
        # --- stopped robot: the fuzz must not move it, nor change any state -------------
        corpus = malformed_commands(rng)
        replies = await within(_send_all(rig, corpus), PHASE_BUDGET_S)
        assert len(replies) == len(corpus)
        accepted = [(c, r) for c, r in zip(corpus, replies, strict=True) if r.get("ok")]
        assert not accepted, f"malformed commands accepted: {accepted[:3]}"
        assert all(isinstance(r.get("error"), str) and r["error"] for r in replies)
        odd = await within(_huge_and_odd(rig), PHASE_BUDGET_S)
        assert odd["mib_replied"] is False
        handled, answered = await within(_pipelined_flood(rig), PHASE_BUDGET_S)
        assert handled == PIPELINED and answered >= 0.95 * PIPELINED, (handled, answered)
        flooded = await within(_client_flood(rig, rng), PHASE_BUDGET_S)
        garbage = await _raw_garbage(rig)
        assert d.commands.history == [], "a malformed command reached a handler"
        assert _nonzero_wheel_commands(rig, t_fuzz) == 0
        assert rig.wheels() == 0.0
        pose1 = d.ekf.estimate()
        assert math.hypot(pose1.x - pose0.x, pose1.y - pose0.y) < 0.05
        assert d.pose_loop.period_ns == rate0 and not d.motion.gate.started

        # --- driving robot: malformed commands leave the valid command alone ---------------
        await rig.drive()
        await until(rig.moving, what="turning under a valid command")
        mode, history = d.motion.mode, d.commands.history[:]
        # In chunks, with the operator renewing the valid command between them (a command
        # lasts 10 s at most; on a loaded machine 300 requests can take longer than that).
        for at in range(0, DRIVING_FUZZ, DRIVING_CHUNK):
            chunk = corpus[at : at + DRIVING_CHUNK]
            replies = await within(_send_all(rig, chunk), PHASE_BUDGET_S)
            assert not any(r.get("ok") for r in replies)
            assert d.motion.mode == mode, "a malformed command changed the motion mode"
            # Turning again within a few seconds: a stopped command would stay stopped (the
            # valid one is renewed only below), while a host stall past the MCU's 200 ms
            # watchdog or the sensor gate stops the wheels for a tick only.
            await until(rig.moving, 3.0, what="turning after a chunk of malformed commands")
            assert (await rig.spin())["ok"]
            history.append("velocity")
        assert d.commands.history == history, "a malformed command reached a handler"

        # --- the daemon is unharmed ---------------------------------------------------
        status = await request(d.cmd.endpoint if d.cmd else "", {"cmd": "status"}, context=rig.ctx)
        assert status["ok"] and status["health"]["state"] == "ok", status["health"]["status"]
        rig.check_watchdog(since=t_fuzz)
        assert not rig.daemon_task_done()
        refused = d.cmd.refused if d.cmd else 0
    total = len(corpus) + PIPELINED + flooded + DRIVING_FUZZ
    print(
        f"\nfuzz: {total} malformed requests ({len(corpus)} distinct), {refused} refused, "
        f"0 accepted, 0 non-zero wheel commands; 1 MiB request dropped by ZeroMQ; "
        f"{answered}/{PIPELINED} pipelined replies arrived; {garbage} B of raw TCP garbage"
    )
