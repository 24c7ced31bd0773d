"""Flood the running MCU link with garbage, both ways: nothing crashes, nothing moves.

The decoder itself is fuzzed in tests/unit/test_fw_fuzz.py (hypothesis). Here the whole
path runs: the daemon (robot NOT started, so every wheel command it sends is zero) against
the simulated MCU on its pty.

- MCU -> host: 256 KiB of random bytes and corrupted telemetry frames at the daemon's
  McuLink (through the asyncio serial transport and the decoder on the event loop);
- host -> MCU: a second writer on the pty (a stray process, a wrong baud rate) sends
  256 KiB of random bytes and 2000 WHEEL_SPEEDS frames of full speed with one bit flipped
  (the CRC must reject every one: not a wheel may turn).
"""

from __future__ import annotations

import asyncio
import os
import random
import time
from pathlib import Path

from firmware_iface import codec
from firmware_iface import messages as m
from tests.reliability.rig import running_daemon, until

FLOOD_BYTES = 256 * 1024
CHUNK = 4096
CORRUPT_FRAMES = 2000
FULL_SPEED = (40.0, -40.0, 40.0, -40.0)  # rad/s: what a bit flip must never unleash


def _flipped_wheel_frames(rng: random.Random, n: int) -> list[bytes]:
    frame = codec.encode(m.WheelSpeeds(wheel_rad_s=FULL_SPEED), seq=7)
    body = frame[:-1]  # keep the 0x00 delimiter so each corrupt frame is tried on its own
    out = []
    for _ in range(n):
        b = bytearray(body)
        while True:
            i, bit = rng.randrange(len(b)), rng.randrange(8)
            if b[i] ^ (1 << bit):  # a flip to 0x00 would split the frame in two: pick again
                break
        b[i] ^= 1 << bit
        assert bytes(b) != body
        out.append(bytes(b) + b"\x00")
    return out


async def test_garbage_both_ways_on_the_running_link(tmp_path: Path) -> None:
    rng = random.Random(99)
    async with running_daemon(tmp_path, None) as rig:
        d, mcu = rig.daemon, rig.sim.mcu
        await until(lambda: rig.component("mcu")["state"] == "ok", 20.0, "the MCU link")
        assert d.mcu.link is not None
        link = d.mcu.link
        rx0, mcu_rx0 = link.stats.rx_errors, mcu.call(lambda model: model.rx_errors)
        t0 = time.monotonic()

        # --- MCU -> host --------------------------------------------------------------
        junk = rng.randbytes(FLOOD_BYTES)
        for k in range(0, FLOOD_BYTES, CHUNK):
            mcu.send_garbage(junk[k : k + CHUNK])
            await asyncio.sleep(0.004)  # ~1 MB/s: far above 115200 baud
        mcu.faults.tx_corrupt_crc_prob = 0.5
        await asyncio.sleep(1.0)
        mcu.faults.tx_corrupt_crc_prob = 0.0
        host_errors = link.stats.rx_errors - rx0
        await until(lambda: rig.component("mcu")["state"] == "ok", 10.0, "the link back to ok")

        # --- host -> MCU (a second writer on the same pty) -----------------------------
        fd = os.open(mcu.port_path, os.O_WRONLY | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            payload = rng.randbytes(FLOOD_BYTES) + b"".join(
                _flipped_wheel_frames(rng, CORRUPT_FRAMES)
            )
            view = memoryview(payload)
            while view:
                try:
                    n = os.write(fd, view[:CHUNK])
                except BlockingIOError:
                    n = 0
                view = view[n:]
                await asyncio.sleep(0.002)  # let the MCU thread and the link drain it
        finally:
            os.close(fd)
        await asyncio.sleep(0.5)
        mcu_errors = mcu.call(lambda model: model.rx_errors) - mcu_rx0

        # --- nothing moved, nothing broke ------------------------------------------------
        nonzero = [
            msg for t, msg in mcu.received_messages()
            if isinstance(msg, m.WheelSpeeds) and any(w != 0 for w in msg.wheel_rad_s)
        ]  # fmt: skip
        assert not nonzero, f"the MCU accepted wheel commands nobody sent: {nonzero[:2]}"
        assert rig.wheels() == 0.0
        assert host_errors > 0 and mcu_errors > 0, (host_errors, mcu_errors)
        await until(lambda: rig.health()["state"] == "ok", 10.0, "all ok after the floods")
        rig.check_watchdog(since=t0)
        assert not rig.daemon_task_done()
        # the link still carries commands: the robot can be driven afterwards
        await rig.drive()
        await until(rig.moving, what="driving after the floods")
    print(
        f"\nserial flood: {FLOOD_BYTES} B + 50% corrupt frames at the host ({host_errors} decoder "
        f"errors); {FLOOD_BYTES} B + {CORRUPT_FRAMES} bit-flipped full-speed WHEEL_SPEEDS at "
        f"the MCU ({mcu_errors} MCU rx errors); 0 wheel commands obeyed"
    )
