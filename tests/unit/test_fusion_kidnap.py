"""KidnapDetector: kidnappings and pushes are consistent offsets; outliers and quantisation are not."""

from __future__ import annotations

import numpy as np
import pytest

from robotd.config.schema import Config
from robotd.fusion import PoseEkf
from robotd.fusion.kidnap import KidnapDetector

MS = 1_000_000


def detector() -> KidnapDetector:
    return KidnapDetector(
        window_s=2.0, min_rejects=6, reject_frac=0.75, spread_m=0.4, min_offset_m=0.45, shift_m=1.0
    )


def test_scattered_outliers_give_no_verdict() -> None:
    det, rng = detector(), np.random.default_rng(0)
    for k in range(200):
        r = rng.uniform(-4, 4, 2) if k % 3 == 0 else rng.normal(0, 0.1, 2)
        assert det.observe(k * 80 * MS, r, accepted=k % 3 != 0, z_xy=rng.uniform(0, 6, 2)) is None


def test_consistent_rejected_offset_is_a_kidnapping() -> None:
    det, rng = detector(), np.random.default_rng(1)
    verdicts = [
        det.observe(
            k * 80 * MS, np.array([2.5, -1.0]) + rng.normal(0, 0.15, 2), False, rng.uniform(0, 6, 2)
        )
        for k in range(6)
    ]
    assert verdicts[:5] == [None] * 5
    v = verdicts[5]
    assert v is not None and v.offset_xy == pytest.approx((2.5, -1.0), abs=0.2)


def test_moderate_offset_counts_only_beyond_half_a_cell_and_across_cells() -> None:
    det = detector()
    # 0.3 m off along x for ever: what a cell-centre fix does inside one cell. Never a push.
    for k in range(50):
        assert det.observe(k * 80 * MS, np.array([0.3, 0.0]), True, np.array([1.125, 2.0])) is None
    # 0.6 m off along x from fixes in one cell only: could still be a wrong-cell streak.
    det.reset()
    for k in range(20):
        assert det.observe(k * 80 * MS, np.array([0.6, 0.05]), True, np.array([1.125, 2.0])) is None
    # The same offset while the fixes move over three cells: pushed.
    det.reset()
    out = [
        det.observe(k * 80 * MS, np.array([0.6, 0.05]), True, np.array([1.125 + 0.2 * k, 2.0]))
        for k in range(6)
    ]
    assert out[-1] is not None and out[-1].offset_xy == pytest.approx((0.6, 0.05))


def test_ekf_moves_when_kidnapped_but_only_widens_when_pushed() -> None:
    ekf = PoseEkf.from_config(Config())
    ekf.set_pose(0, 2.0, 2.0, 0.0)
    ekf._resets.shift((0.6, 0.0))  # a push: the estimate stays, its position std grows
    e = ekf.estimate()
    assert (e.x, e.y) == (2.0, 2.0) and e.sigma_xy_m > 0.5
    ekf._resets.shift((2.0, 1.0))  # a kidnapping: the estimate jumps
    e = ekf.estimate()
    assert (e.x, e.y) == pytest.approx((4.0, 3.0)) and e.source == "reinit"


def test_detector_rejects_bad_settings() -> None:
    with pytest.raises(ValueError, match="min_rejects"):
        KidnapDetector(window_s=1.0, min_rejects=1, reject_frac=0.5, spread_m=0.3)


def test_a_mirror_cell_streak_is_not_a_kidnapping_but_a_real_jump_is() -> None:
    c = np.array([3.375, 4.5])
    det = KidnapDetector(
        window_s=2.0, min_rejects=6, reject_frac=0.75, spread_m=0.4, min_offset_m=0.45,
        shift_m=1.0, mirror_center=(3.375, 4.5),
    )  # fmt: skip
    rng = np.random.default_rng(2)
    # The robot drives along +x at 0.5 m/s; the CNN answers with the mirror position.
    for k in range(40):
        est = np.array([1.0 + 0.04 * k, 2.0])
        z = 2 * c - est + rng.normal(0, 0.1, 2)
        assert det.observe(k * 80 * MS, z - est, False, z) is None
    # Same motion after a real kidnapping by (2.5, 3.0): the fixes move with the robot.
    det.reset()
    out = None
    for k in range(8):
        est = np.array([1.0 + 0.04 * k, 2.0])
        z = est + np.array([2.5, 3.0]) + rng.normal(0, 0.1, 2)
        out = det.observe(k * 80 * MS, z - est, False, z) or out
    assert out is not None and out.offset_xy == pytest.approx((2.5, 3.0), abs=0.2)


def test_disputing_means_the_last_fixes_all_disagreed() -> None:
    det = detector()
    assert not det.disputing(2)  # nothing seen yet
    det.observe(0, np.array([0.05, 0.0]), True)
    det.observe(80 * MS, np.array([2.0, 0.0]), False)
    assert det.disputing(1) and not det.disputing(2)
    det.observe(160 * MS, np.array([0.5, 0.0]), True)  # accepted but half a cell off
    assert det.disputing(2)
    det.observe(240 * MS, np.array([0.1, 0.0]), True)
    assert not det.disputing(1) and not det.disputing(0)
    det.reset()
    assert not det.disputing(1)
