"""Camera faults against the running simulated daemon: unplugged and back; frozen frames."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from tests.reliability.inject import Observed, measure_fault
from tests.reliability.observe import observed
from tests.reliability.rig import running_daemon
from tests.reliability.rows import NA, RUNS, record

UNPLUG_S = 2.0
FROZEN_S = 3.0


async def _camera(tmp_path: Path, model: Path) -> dict[str, Any]:
    async def measure() -> dict[str, Any]:
        out: dict[str, Any] = {}
        async with running_daemon(tmp_path, model) as rig:
            sim = rig.sim
            out["camera-unplug"] = await measure_fault(
                rig, "camera", sim.unplug_camera, sim.replug_camera, hold_s=UNPLUG_S,
                resume_wait_s=7.0,
            )  # fmt: skip
            frames_before = rig.daemon.vision.results

            def freeze() -> None:
                sim.frozen = True

            def thaw() -> None:
                sim.frozen = False

            out["camera-frozen"] = await measure_fault(rig, "camera", freeze, thaw, hold_s=FROZEN_S)
            out["frozen_served"] = sim.frozen_served
            out["cnn_results_while_frozen"] = rig.daemon.vision.results - frames_before
            out["vision_state_frozen"] = out["camera-frozen"].states
        return out

    return await observed("camera", measure)


async def test_camera_unplugged_and_back(tmp_path: Path, cnn_model: Path) -> None:
    obs: Observed = (await _camera(tmp_path, cnn_model))["camera-unplug"]
    assert obs.detect_s is not None and "unplugged" in obs.said
    # the camera came back by itself (health ok) well inside the supervisor's backoff
    assert obs.faults_after.get("camera_lost", 0) >= 1
    record(
        "camera-unplug", outcome=RUNS, health=obs.health_cell(), motors=obs.motors(),
        resumed="yes" if obs.resumed else "no", detect_s=obs.detect_s,
        resume_s=obs.resume_s, said=obs.said, stop_s=obs.stop_s, test=__name__ + "::test_camera_unplugged_and_back",
    )  # fmt: skip


async def test_frozen_frames(tmp_path: Path, cnn_model: Path) -> None:
    got = await _camera(tmp_path, cnn_model)
    obs: Observed = got["camera-frozen"]
    assert got["frozen_served"] > 5, "the frozen camera did not deliver"
    record(
        "camera-frozen", outcome=RUNS, health=_frozen_health(obs), motors=obs.motors(),
        resumed=NA if obs.states == {"ok"} else "yes" if obs.resumed else "no", detect_s=obs.detect_s, resume_s=obs.resume_s,
        said=obs.said, stop_s=obs.stop_s, test=__name__ + "::test_frozen_frames",
        cnn_results_while_frozen=got["cnn_results_while_frozen"],
    )  # fmt: skip


def _frozen_health(obs: Observed) -> str:
    return "nothing (not detected)" if obs.states == {"ok"} else obs.health_cell()


@pytest.mark.xfail(
    strict=True,
    reason="BUG robotd/daemon/vision.py: a lost camera re-raises HardwareError, the "
    "supervisor's on_failure -> Motion.stop_now drops the operator's velocity/goto "
    "command, so motion never resumes by itself when the camera is back",
)
async def test_motion_resumes_after_the_camera_returns(tmp_path: Path, cnn_model: Path) -> None:
    obs: Observed = (await _camera(tmp_path, cnn_model))["camera-unplug"]
    assert not obs.went_idle, f"the command was dropped ({obs.stop_reason})"


@pytest.mark.xfail(
    strict=True,
    reason="BUG robotd/sensors/camera + robotd/daemon/vision.py: a camera that repeats one "
    "image with fresh timestamps (a wedged V4L2 driver) is reported ok and the CNN keeps "
    "fixing the filter from a stale view",
)
async def test_frozen_frames_are_reported(tmp_path: Path, cnn_model: Path) -> None:
    obs: Observed = (await _camera(tmp_path, cnn_model))["camera-frozen"]
    assert obs.states - {"ok"}, "health never said the camera is frozen"
