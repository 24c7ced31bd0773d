"""Benchmark stages of the MCU protocol (firmware_iface): codec throughput, link round trips.

- ``protocol.encode_decode``: encode + strict decode of one message of every type (14 per call)
- ``protocol.stream_decode``: the streaming decoder on 100 back-to-back ODOMETRY frames
- ``protocol.pty_echo``: the floor: 12 bytes through a pty to an echo thread and back
- ``protocol.link_rtt_sim``: McuLink HEARTBEAT -> HEARTBEAT_ACK with the simulated MCU on a pty
- ``protocol.link_rtt_simavr``: the same against the C firmware in simavr (115200 baud
  UART timing is simulated: ~2 x 1 ms of wire time is in this number); only when the
  Debian packages are there

The link stages keep a loop, a pty and a thread alive between calls; they are closed at
interpreter exit (Stage has no teardown hook).
"""

from __future__ import annotations

import asyncio
import json
import os
import select
import tempfile
import threading
import tty
from collections.abc import Callable
from pathlib import Path
from typing import Any

from robotd.bench.core import Stage, close_at_exit


def _vector_messages() -> list[Any]:
    from firmware_iface import codec, vectors_gen

    doc = json.loads(vectors_gen.VECTORS_PATH.read_text())
    seen: dict[int, Any] = {}
    for v in doc["valid"]:
        seen.setdefault(v["type_id"], codec.decode_frame(bytes.fromhex(v["frame"])).msg)
    return list(seen.values())


def _encode_decode() -> Callable[[], Any]:
    from firmware_iface import codec

    msgs = _vector_messages()

    def run() -> None:
        for i, msg in enumerate(msgs):
            codec.decode_frame(codec.encode(msg, i))

    return run


def _stream_decode() -> Callable[[], Any]:
    from firmware_iface import codec
    from firmware_iface import messages as m

    enc = codec.FrameEncoder()
    blob = b"".join(
        enc.encode(m.Odometry(mcu_time_us=i * 10_000, ticks=(i, -i, 3 * i, 0))) for i in range(100)
    )
    dec = codec.FrameDecoder()

    def run() -> None:
        assert len(dec.feed(blob)) == 100

    return run


def _pty_echo() -> Callable[[], Any]:
    master, slave = os.openpty()
    tty.setraw(slave)
    stop = threading.Event()

    def echo() -> None:
        while not stop.is_set():
            r, _, _ = select.select([slave], [], [], 0.1)
            if r:
                os.write(slave, os.read(slave, 64))

    t = threading.Thread(target=echo, name="bench-pty-echo", daemon=True)
    t.start()

    def close() -> None:
        stop.set()
        t.join(1.0)
        os.close(master)
        os.close(slave)

    close_at_exit(close)
    payload = b"\x05\x01\x03\x2a\x07\x04\x03\x02\x01\x87\xf8\x00"

    def run() -> None:
        os.write(master, payload)
        got = b""
        while len(got) < len(payload):
            got += os.read(master, 64)

    return run


def _link_rtt(open_port: Callable[[], tuple[str, Callable[[], None]]]) -> Callable[[], Any]:
    from firmware_iface.link import McuLink

    port, close_port = open_port()
    loop = asyncio.new_event_loop()
    link = McuLink(port)

    async def up() -> None:
        link.start()
        await link.wait_connected(5.0)

    loop.run_until_complete(up())

    def close() -> None:
        loop.run_until_complete(link.close())
        loop.close()
        close_port()

    close_at_exit(close)

    def run() -> None:
        loop.run_until_complete(link.ping(1.0))
        link.drain()  # telemetry keeps arriving; do not let the queue fill

    return run


def _sim_port() -> tuple[str, Callable[[], None]]:
    from firmware_iface.sim_mcu import SimulatedMcu

    mcu = SimulatedMcu().start()
    return mcu.port_path, mcu.close


def _simavr_port() -> tuple[str, Callable[[], None]]:
    from firmware_iface import simavr

    build = Path(tempfile.mkdtemp(prefix="robotd-fw-bench-"))
    built = simavr.build(build, "firmware", "harness")
    avr = simavr.SimavrMcu(built.harness, built.sim_elf)
    return avr.port_path, lambda: (avr.close(), None)[1]


def stages() -> list[Stage]:
    """Codec and link stages; the simavr one only where its Debian packages are installed."""
    from firmware_iface import simavr

    out = [
        Stage("protocol.encode_decode", _encode_decode, n=500, warmup=20, items_per_call=14),
        Stage("protocol.stream_decode", _stream_decode, n=200, warmup=10, items_per_call=100),
        Stage("protocol.pty_echo", _pty_echo, n=500, warmup=20),
        Stage("protocol.link_rtt_sim", lambda: _link_rtt(_sim_port), n=300, warmup=20),
    ]
    if not simavr.missing_packages("firmware", "harness"):
        out.append(
            Stage("protocol.link_rtt_simavr", lambda: _link_rtt(_simavr_port), n=100, warmup=10)
        )
    return out
