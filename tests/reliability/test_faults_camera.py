"""Camera faults against the running simulated daemon: unplugged and back; frozen frames."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from tests.reliability.inject import Observed, measure_row
from tests.reliability.observe import observed
from tests.reliability.rig import running_daemon
from tests.reliability.rows import RUNS, record

UNPLUG_S = 2.0
FROZEN_S = 3.0
FROZEN_RUN = 3  # the daemon calls a camera frozen after this many identical frames


async def _camera(tmp_path: Path, model: Path) -> dict[str, Any]:
    async def measure() -> dict[str, Any]:
        out: dict[str, Any] = {}
        async with running_daemon(tmp_path, model) as rig:
            sim = rig.sim
            out["camera-unplug"] = await measure_row(
                rig, "camera-unplug", "camera", sim.unplug_camera, sim.replug_camera,
                hold_s=UNPLUG_S, resume_wait_s=7.0,
            )  # fmt: skip
            counts: dict[str, int] = {}

            def freeze() -> None:
                counts["results"] = rig.daemon.pipeline.counts.cnn_results
                counts["served"] = sim.frozen_served
                sim.frozen = True

            def thaw() -> None:
                sim.frozen = False
                counts["results"] = rig.daemon.pipeline.counts.cnn_results - counts["results"]
                counts["served"] = sim.frozen_served - counts["served"]

            out["camera-frozen"] = await measure_row(
                rig, "camera-frozen", "camera", freeze, thaw, hold_s=FROZEN_S
            )
            out["frozen"] = counts
        return out

    return await observed("camera", measure)


def _row(row_id: str, obs: Observed, cells: tuple[str, str, str], test: str, **kw: Any) -> None:
    health, motors, resumed = cells
    record(
        row_id, outcome=RUNS, health=health, motors=motors, resumed=resumed,
        detect_s=obs.detect_s, resume_s=obs.resume_s, stop_s=obs.stop_s, said=obs.said,
        test=f"{__name__}::{test}", attempts=obs.attempts, **kw,
    )  # fmt: skip


async def test_camera_unplugged_and_back(tmp_path: Path, cnn_model: Path) -> None:
    obs, cells = (await _camera(tmp_path, cnn_model))["camera-unplug"]
    assert obs.detect_s is not None and "unplugged" in obs.said
    assert obs.faults_after.get("camera_lost", 0) >= 1
    _row("camera-unplug", obs, cells, "test_camera_unplugged_and_back")


async def test_motion_resumes_after_the_camera_returns(tmp_path: Path, cnn_model: Path) -> None:
    """The motors were held, not the command dropped: no new command was needed."""
    obs, _cells = (await _camera(tmp_path, cnn_model))["camera-unplug"]
    assert not obs.went_idle, f"the command was dropped ({obs.stop_reason})"
    assert obs.resumed and obs.stopped


async def test_frozen_frames(tmp_path: Path, cnn_model: Path) -> None:
    got = await _camera(tmp_path, cnn_model)
    obs, cells = got["camera-frozen"]
    frozen = got["frozen"]
    assert frozen["served"] > 5, "the frozen camera did not deliver"
    assert "frozen" in obs.said, obs.said
    # the CNN saw at most the frames before the daemon called the camera frozen
    assert frozen["results"] <= FROZEN_RUN + 1, frozen
    _row("camera-frozen", obs, cells, "test_frozen_frames",
         cnn_results_while_frozen=frozen["results"], frozen_frames=frozen["served"])  # fmt: skip
