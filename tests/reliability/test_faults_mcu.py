"""MCU link faults: the simulated MCU (its own thread, a real pty) sends garbage, falls
silent, reboots, is unplugged and comes back under the same udev name."""

from __future__ import annotations

import asyncio
import random
from pathlib import Path
from typing import Any

from tests.reliability.inject import Cells, Observed, default_cells, measure_row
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

            out["mcu-garbage"] = await measure_row(
                rig, "mcu-garbage", "mcu", start_garbage, stop_garbage, hold_s=1.2,
                cells=_counted("mcu ok (rx errors counted)"),
            )  # fmt: skip
            out["corrupted"] = mcu.stats.frames_corrupted
            out["mcu-silence"] = await measure_row(
                rig, "mcu-silence", "mcu", lambda: mcu.silence(SILENCE_S), None, hold_s=SILENCE_S
            )
            resets0 = rig.daemon.mcu.resets_seen
            out["mcu-reset"] = await measure_row(
                # 3 s: the reboot stops the wheels until the next command (one 20 ms sample
                # here); over 1 s a thread descheduled for 80 ms more made that 10 %, and
                # over 2 s a clean-clone run on a loaded 2-core machine still did.
                rig, "mcu-reset", "mcu", mcu.reset, None, hold_s=3.0,
                cells=_counted("mcu ok (reset counted)"),
            )  # fmt: skip
            out["resets_seen"] = rig.daemon.mcu.resets_seen - resets0
            out["mcu-unplug"] = await measure_row(
                rig, "mcu-unplug", "mcu", mcu.vanish, mcu.reappear, hold_s=UNPLUG_S
            )
            link = rig.daemon.mcu.link
            out["connects"] = link.stats.connects if link is not None else None
        return out

    return await observed("mcu", measure)


def _counted(ok_label: str) -> Cells:
    def cells(obs: Observed) -> tuple[str, str, str]:
        health, motors, resumed = default_cells(obs)
        return (ok_label if obs.states == {"ok"} else health), motors, resumed

    return cells


def _row(row_id: str, got: tuple[Observed, tuple[str, str, str]], test: str, **extra: Any) -> None:
    obs, (health, motors, resumed) = got
    record(
        row_id, outcome=RUNS, health=health, motors=motors, resumed=resumed,
        detect_s=obs.detect_s, resume_s=obs.resume_s, said=obs.said, stop_s=obs.stop_s,
        test=f"{__name__}::{test}", attempts=obs.attempts, **extra,
    )  # fmt: skip


async def test_mcu_link_garbage(tmp_path: Path, cnn_model: Path) -> None:
    got = await _mcu(tmp_path, cnn_model)
    obs, _cells = got["mcu-garbage"]
    assert got["corrupted"] > 0
    rx_errors = obs.faults_after.get("rx_errors", 0)
    assert rx_errors > 0, "the decoder saw no errors: the garbage never arrived"
    _row("mcu-garbage", got["mcu-garbage"], "test_mcu_link_garbage", rx_errors=rx_errors)


async def test_mcu_silence(tmp_path: Path, cnn_model: Path) -> None:
    got = (await _mcu(tmp_path, cnn_model))["mcu-silence"]
    assert got[0].detect_s is not None and "silent" in got[0].said
    _row("mcu-silence", got, "test_mcu_silence")


async def test_mcu_reset(tmp_path: Path, cnn_model: Path) -> None:
    got = await _mcu(tmp_path, cnn_model)
    assert got["resets_seen"] >= 1
    obs, _cells = got["mcu-reset"]
    _row(
        "mcu-reset",
        got["mcu-reset"],
        "test_mcu_reset",
        mcu_resets=obs.faults_after.get("mcu_resets"),
    )


async def test_mcu_unplugged_and_back(tmp_path: Path, cnn_model: Path) -> None:
    got = await _mcu(tmp_path, cnn_model)
    obs, _cells = got["mcu-unplug"]
    assert obs.detect_s is not None and obs.said
    assert got["connects"] is not None and got["connects"] >= 2, "the link never reconnected"
    _row("mcu-unplug", got["mcu-unplug"], "test_mcu_unplugged_and_back")
