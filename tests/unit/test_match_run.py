"""run_match end to end on the real pipeline (renderer, shipped ONNX model, fake gyro, MCU model)."""

from __future__ import annotations

import math

import pytest

from robotd.config import Config
from robotd.errors import ModelError
from robotd.vision.cnn import resolve_model_path

CFG = Config()
pytestmark = pytest.mark.skipif(
    not resolve_model_path(CFG.vision.model).is_file(),
    reason=f"needs the shipped CNN model {CFG.vision.model} (robotd train makes one)",
)


def test_short_match_tracks_finds_the_kidnapped_robot_and_plots(tmp_path) -> None:
    from robotd.evaluation.match import run_match

    out = tmp_path / "m.png"
    res = run_match(CFG, 6.0, seed=3, plot=str(out))
    for key in ("rmse_m", "max_err_m", "heading_rmse_deg", "recover_s", "vision_reject_frac"):
        assert key in res
    assert res["vision_fixes"] >= 60  # one inference at a time, ~12 per second
    assert res["kidnap_detections"] >= 1
    assert res["recover_s"] is not None and res["recover_s"] < 3.0
    assert math.isfinite(res["rmse_m"]) and res["rmse_m"] < 0.3
    assert res["heading_rmse_deg"] < 2.0
    assert out.is_file() and out.stat().st_size > 10_000


def test_match_is_deterministic_for_a_seed() -> None:
    from robotd.evaluation.match import run_match

    a = run_match(CFG, 1.5, seed=5)
    b = run_match(CFG, 1.5, seed=5)
    keys = ("rmse_m", "max_err_m", "heading_rmse_deg", "vision_fixes", "vision_reject_frac")
    assert [a[k] for k in keys] == [b[k] for k in keys]


def test_bad_duration_and_missing_model_raise() -> None:
    import dataclasses

    from robotd.evaluation.match import run_match

    with pytest.raises(ValueError, match="duration"):
        run_match(CFG, 0.0, seed=1)
    cfg = dataclasses.replace(CFG, vision=dataclasses.replace(CFG.vision, model="models/none.onnx"))
    with pytest.raises(ModelError, match="not found"):
        run_match(cfg, 1.0, seed=1)


class _ParkedThenGone:
    """An opponent's trajectory: standing on (x, y) until ``leave_s``, then far away."""

    def __init__(self, x: float, y: float, leave_s: float) -> None:
        self.x, self.y, self.leave_s = x, y, leave_s

    def pose_at(self, t_s: float) -> tuple[float, float, float]:
        return (self.x, self.y, 0.0) if t_s < self.leave_s else (-50.0, -50.0, 0.0)

    def velocity_at(self, t_s: float) -> tuple[float, float, float]:
        return (0.0, 0.0, 0.0)


def test_kick_off_waits_until_no_robot_stands_on_the_spot() -> None:
    """The referee never puts our robot down inside another (seed 10207 had 5.5 cm overlap)."""
    from robotd.evaluation.match import MatchRig
    from robotd.sim.world import Opponent

    rig = MatchRig(CFG, 0.05, seed=7)
    x, y, _ = rig.ref.pose_at(0.0)
    leave_s = 2.5  # after the gyro calibration's still window
    rig.world.opponents = [Opponent(_ParkedThenGone(x + 0.3, y, leave_s), 0.25)]
    seen: list[tuple[float, list[tuple[float, float, float]], int]] = []
    set_pose = rig.ekf.set_pose

    def spy(t_ns: int, *pose: float) -> None:
        seen.append((rig.world.t_s, rig.world.obstacles, rig.world.contacts))
        set_pose(t_ns, *pose)

    rig.ekf.set_pose = spy  # type: ignore[method-assign]
    rig.run()
    ((t_kick, others, contacts),) = seen
    assert t_kick >= leave_s  # it waited for the other robot to drive off
    assert all(math.hypot(ox - x, oy - y) > 1.0 for ox, oy, _ in others)
    assert contacts >= 1  # it had shoved ours off the spot while the gyro calibrated
    assert rig.world.contacts == contacts  # no overlap resolved by a jump at kick-off


def test_the_kidnapping_moves_the_robot_from_where_it_is_not_from_the_reference() -> None:
    """The spot is drawn from the reference's pose; a driver lagging it by metres once got
    a 0.36 m "kidnapping" (seed 10606). Then the spot is drawn again from the robot."""
    from robotd.evaluation.match import KIDNAP_MAX_M, KIDNAP_MIN_M, MatchRig

    rig = MatchRig(CFG, 20.0, seed=7)
    x, y, th = rig.world.pose
    rig.kidnap.to = (x + 0.3, y)  # as if the driver had lagged to next to the spot
    rig._kidnap_now()
    tx, ty, th_after = rig.world.pose
    assert KIDNAP_MIN_M <= math.hypot(tx - x, ty - y) <= KIDNAP_MAX_M
    assert (tx, ty) == rig.kidnap.to and rig._spot_clear(tx, ty) and th_after == th
    rx, ry, _ = rig.ref.pose_at(rig.kidnap.t_s + 1e-3)  # the reference goes on from there
    assert math.hypot(rx - tx, ry - ty) < 0.01
    far = (tx + KIDNAP_MIN_M + 0.5, ty)  # a spot far enough away is kept
    rig.kidnap.to, rig.kidnap.done = far, False
    rig._kidnap_now()
    assert rig.world.pose[:2] == far
