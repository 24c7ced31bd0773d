"""IMU faults (the MPU6050 read directly over I2C: the fake chip behind the real driver).

Against the simulated daemon without its camera pipeline, as the command rows are and for
the same reason (tests/reliability/test_faults_commands.py): on 2 cores the simulated
robot's threads and the CNN held the daemon's loop behind, and a clean-clone run saw the
gyro go stale during the I2C burst for that, not for the burst.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from tests.reliability.inject import Observed, measure_row
from tests.reliability.observe import observed
from tests.reliability.rig import running_daemon
from tests.reliability.rows import RUNS, record

BURST_ERRORS = 20  # errno 121 a few polls long: what a motor start does to a bad cable
BUS_DOWN_S = 1.5
GONE_S = 2.0


async def _imu(tmp_path: Path) -> dict[str, Any]:
    async def measure() -> dict[str, Any]:
        out: dict[str, Any] = {}
        async with running_daemon(tmp_path, None) as rig:
            chip = rig.sim.imu_bus
            source = rig.daemon.imu.source

            def i2c_errors() -> int:
                return int(source.stats["i2c_errors"]) if source is not None else 0

            e0 = i2c_errors()
            out["i2c-burst"] = await measure_row(
                rig, "i2c-burst", "imu", lambda: chip.inject_errors(BURST_ERRORS), None,
                hold_s=1.0,
            )  # fmt: skip
            out["burst_i2c_errors"] = i2c_errors() - e0
            out["i2c-bus-down"] = await measure_row(
                rig, "i2c-bus-down", "imu", lambda: chip.set_error_rate(1.0),
                lambda: chip.set_error_rate(0.0), hold_s=BUS_DOWN_S,
            )  # fmt: skip
            out["imu-gone"] = await measure_row(
                rig, "imu-gone", "imu", chip.vanish, lambda: chip.reappear(power_cycled=True),
                hold_s=GONE_S,
            )  # fmt: skip
            out["reinits"] = source.stats["reinits"] if source is not None else None
        return out

    return await observed("imu", measure)


def _row(row_id: str, got: tuple[Observed, tuple[str, str, str]], test: str, **extra: Any) -> None:
    obs, (health, motors, resumed) = got
    record(
        row_id, outcome=RUNS, health=health, motors=motors, resumed=resumed,
        detect_s=obs.detect_s, resume_s=obs.resume_s, said=obs.said, stop_s=obs.stop_s,
        test=f"{__name__}::{test}", attempts=obs.attempts, **extra,
    )  # fmt: skip


async def test_burst_of_i2c_errors(tmp_path: Path) -> None:
    got = await _imu(tmp_path)
    assert got["burst_i2c_errors"] >= BURST_ERRORS, "the burst never reached the driver"
    _row("i2c-burst", got["i2c-burst"], "test_burst_of_i2c_errors",
         i2c_errors=got["burst_i2c_errors"])  # fmt: skip


async def test_i2c_bus_down(tmp_path: Path) -> None:
    got = (await _imu(tmp_path))["i2c-bus-down"]
    assert got[0].detect_s is not None and got[0].said
    _row("i2c-bus-down", got, "test_i2c_bus_down")


async def test_imu_gone_and_back(tmp_path: Path) -> None:
    got = await _imu(tmp_path)
    obs, _cells = got["imu-gone"]
    assert obs.detect_s is not None and obs.said
    assert got["reinits"] and got["reinits"] >= 1, "a power-cycled chip must be configured again"
    _row("imu-gone", got["imu-gone"], "test_imu_gone_and_back", reinits=got["reinits"])
