"""MCU link faults: the simulated MCU (its own thread, a real pty) sends garbage, falls
silent, reboots, is unplugged and comes back under the same udev name."""

from __future__ import annotations

import asyncio
import random
from pathlib import Path
from typing import Any

from tests.reliability.inject import Observed, measure_fault
from tests.reliability.observe import observed
from tests.reliability.rig import running_daemon
from tests.reliability.rows import RUNS, record

GARBAGE_CHUNKS = 20
GARBAGE_BYTES = 256  # 20 x 256 B = 5 KiB over 1 s: more than the whole telemetry stream
CORRUPT_FRAME_PROB = 0.3
SILENCE_S = 1.5
UNPLUG_S = 2.0


async def _mcu(tmp_path: Path, model: Path) -> dict[str, Any]:
    async def measure() -> dict[str, Any]:
        out: dict[str, Any] = {}
        async with running_daemon(tmp_path, model) as rig:
            mcu = rig.sim.mcu
            rng = random.Random(12)
            spray: list[asyncio.Task[None]] = []

            async def garbage() -> None:
                for _ in range(GARBAGE_CHUNKS):
                    mcu.send_garbage(rng.randbytes(GARBAGE_BYTES))
                    await asyncio.sleep(1.0 / GARBAGE_CHUNKS)

            def start_garbage() -> None:
                mcu.faults.tx_corrupt_crc_prob = CORRUPT_FRAME_PROB
                spray.append(asyncio.create_task(garbage()))

            async def stop_garbage() -> None:
                await asyncio.gather(*spray)
                mcu.faults.tx_corrupt_crc_prob = 0.0

            out["mcu-garbage"] = await measure_fault(
                rig, "mcu", start_garbage, stop_garbage, hold_s=1.2
            )
            out["corrupted"] = mcu.stats.frames_corrupted
            out["mcu-silence"] = await measure_fault(
                rig, "mcu", lambda: mcu.silence(SILENCE_S), None, hold_s=SILENCE_S
            )
            resets0 = rig.daemon.mcu.resets_seen
            out["mcu-reset"] = await measure_fault(rig, "mcu", mcu.reset, None, hold_s=1.0)
            out["resets_seen"] = rig.daemon.mcu.resets_seen - resets0
            out["mcu-unplug"] = await measure_fault(
                rig, "mcu", mcu.vanish, mcu.reappear, hold_s=UNPLUG_S
            )
            link = rig.daemon.mcu.link
            out["connects"] = link.stats.connects if link is not None else None
        return out

    return await observed("mcu", measure)


def _row(row_id: str, obs: Observed, test: str, health: str | None = None, **extra: Any) -> None:
    record(
        row_id, outcome=RUNS, health=health or obs.health_cell(), motors=obs.motors(),
        resumed="yes" if obs.resumed else "no", detect_s=obs.detect_s, resume_s=obs.resume_s,
        said=obs.said, stop_s=obs.stop_s, test=f"{__name__}::{test}", **extra,
    )  # fmt: skip


async def test_mcu_link_garbage(tmp_path: Path, cnn_model: Path) -> None:
    got = await _mcu(tmp_path, cnn_model)
    obs: Observed = got["mcu-garbage"]
    assert got["corrupted"] > 0
    rx_errors = obs.faults_after.get("rx_errors", 0)
    assert rx_errors > 0, "the decoder saw no errors: the garbage never arrived"
    health = "mcu ok (rx errors counted)" if obs.states == {"ok"} else obs.health_cell()
    _row("mcu-garbage", obs, "test_mcu_link_garbage", health, rx_errors=rx_errors)


async def test_mcu_silence(tmp_path: Path, cnn_model: Path) -> None:
    obs: Observed = (await _mcu(tmp_path, cnn_model))["mcu-silence"]
    assert obs.detect_s is not None and "silent" in obs.said
    _row("mcu-silence", obs, "test_mcu_silence")


async def test_mcu_reset(tmp_path: Path, cnn_model: Path) -> None:
    got = await _mcu(tmp_path, cnn_model)
    obs: Observed = got["mcu-reset"]
    assert got["resets_seen"] == 1
    health = "mcu ok (reset counted)" if obs.states == {"ok"} else obs.health_cell()
    record(
        "mcu-reset", outcome=RUNS, health=health, motors=obs.motors(),
        resumed="yes" if obs.resumed else "no", detect_s=obs.detect_s, resume_s=obs.resume_s,
        said=obs.said, stop_s=obs.stop_s, test=f"{__name__}::test_mcu_reset",
        mcu_resets=obs.faults_after.get("mcu_resets"),
    )  # fmt: skip


async def test_mcu_unplugged_and_back(tmp_path: Path, cnn_model: Path) -> None:
    got = await _mcu(tmp_path, cnn_model)
    obs: Observed = got["mcu-unplug"]
    assert obs.detect_s is not None and obs.said
    assert got["connects"] is not None and got["connects"] >= 2, "the link never reconnected"
    _row("mcu-unplug", obs, "test_mcu_unplugged_and_back")
