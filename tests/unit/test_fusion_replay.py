"""Delayed measurements (history + replay), the kidnapped robot, and a synthetic run."""

from __future__ import annotations

import dataclasses
import logging
import math

import numpy as np
import pytest

from robotd.config.schema import Config
from robotd.fusion import PoseEkf
from robotd.fusion.synthetic import QUANT_VAR_M2, ScenarioSpec, scenario

MS = 1_000_000
CFG = Config()


def feed_motion(
    ekf: PoseEkf, t0: int, n: int, rng: np.random.Generator
) -> list[tuple[int, float, float, float]]:
    out = []
    t = t0
    for _ in range(n):
        t += 10 * MS
        om = 0.4 + rng.normal(0, 0.01)
        vx, vy = 0.6 + rng.normal(0, 0.02), 0.2 + rng.normal(0, 0.02)
        out.append((t, vx, vy, om))
    return out


def apply(ekf: PoseEkf, samples: list[tuple[int, float, float, float]]) -> None:
    for t, vx, vy, om in samples:
        ekf.update_gyro(t, om)
        ekf.update_odometry(t, vx, vy, om)


def test_late_fix_gives_the_same_state_as_an_on_time_fix() -> None:
    rng = np.random.default_rng(0)
    samples = feed_motion(PoseEkf.from_config(CFG), 0, 50, rng)
    fix_t = samples[19][0] + 3 * MS  # between two odometry samples
    fix = ((2.5, 3.1), np.diag([0.05, 0.04]))

    on_time = PoseEkf.from_config(CFG)
    on_time.set_pose(0, 2.0, 3.0, 0.3)
    apply(on_time, [s for s in samples if s[0] < fix_t])
    on_time.update_position(fix_t, *fix)
    apply(on_time, [s for s in samples if s[0] > fix_t])

    late = PoseEkf.from_config(CFG)
    late.set_pose(0, 2.0, 3.0, 0.3)
    apply(late, samples)
    assert late.update_position(fix_t, *fix)  # arrives 300 ms after capture

    np.testing.assert_allclose(late.state, on_time.state, atol=1e-9)
    np.testing.assert_allclose(late.covariance, on_time.covariance, atol=1e-12)
    assert late.stats.replays == 1
    assert late.stats.replayed_events == 2 * len([s for s in samples if s[0] > fix_t])
    assert late.t_ns == samples[-1][0]


def test_a_fix_older_than_the_history_is_refused() -> None:
    ekf = PoseEkf.from_config(CFG)
    ekf.set_pose(0, 2.0, 3.0, 0.0)
    apply(ekf, feed_motion(ekf, 0, 300, np.random.default_rng(1)))  # 3 s
    before = ekf.state
    assert not ekf.update_position(500 * MS, (2.0, 3.0), np.eye(2) * 0.05)
    assert ekf.stats.too_old == 1
    np.testing.assert_array_equal(ekf.state, before)


def test_repeated_fixes_at_rest_are_down_weighted() -> None:
    """The same cell reported 30 times while standing still is one piece of evidence."""

    def pull(max_inflation: float) -> float:
        fusion = dataclasses.replace(
            CFG.fusion, vision_max_inflation=max_inflation, set_pose_sigma_m=0.1
        )
        cfg = dataclasses.replace(CFG, fusion=fusion)
        ekf = PoseEkf.from_config(cfg)
        ekf.set_pose(0, 2.0, 3.0, 0.0)
        t = 0
        for k in range(300):
            t += 10 * MS
            ekf.update_gyro(t, 0.0)
            ekf.update_odometry(t, 0.0, 0.0, 0.0)
            if k % 10 == 0:
                ekf.update_position(t, (2.3, 3.0), np.eye(2) * QUANT_VAR_M2)
        return ekf.estimate().x - 2.0

    honest, naive = pull(CFG.fusion.vision_max_inflation), pull(1.0)
    assert naive > 0.2  # trusted as 30 independent fixes: dragged most of the way
    assert honest < 0.5 * naive


def run_synthetic(spec: ScenarioSpec, seed: int) -> tuple[PoseEkf, np.ndarray]:
    ekf = PoseEkf.from_config(CFG)
    errors = []
    truth = None
    for s in scenario(spec, seed):
        if s.kind == "truth":
            if truth is None:
                ekf.set_pose(s.t_ns, *s.value)
            truth = s.value
        elif s.kind == "gyro":
            ekf.update_gyro(s.t_ns, s.value[0])
            e = ekf.estimate()
            errors.append((s.t_ns / 1e9, math.hypot(e.x - truth[0], e.y - truth[1])))  # type: ignore[index]
        elif s.kind == "odo":
            u, v, om = s.value
            th = ekf.estimate().theta
            # Body -> field with the filter's heading, as the daemon does (eq. 3 transposed).
            ekf.update_odometry(
                s.t_ns,
                math.sin(th) * u + math.cos(th) * v,
                -math.cos(th) * u + math.sin(th) * v,
                om,
            )
        elif s.kind == "pos":
            ekf.update_position(s.t_ns, s.value[:2], np.eye(2) * s.value[2])
    return ekf, np.asarray(errors)


@pytest.mark.parametrize("seed", [11, 12])
def test_synthetic_run_tracks_and_rejects_wrong_cells(seed: int) -> None:
    spec = ScenarioSpec(duration_s=30.0, gyro_bias_rad_s=0.001, outlier_p=0.15)
    ekf, err = run_synthetic(spec, seed)
    rmse = math.sqrt(float(np.mean(err[:, 1] ** 2)))
    assert rmse < 0.15
    assert err[:, 1].max() < 0.45
    assert ekf.stats.reject_fraction("cnn") > 0.03  # far wrong cells were refused
    assert ekf.stats.kidnaps == 0  # scattered outliers are not a kidnapping
    assert ekf.stats.replays > 0


def test_kidnapped_robot_is_found_again_within_seconds(caplog: pytest.LogCaptureFixture) -> None:
    spec = ScenarioSpec(
        duration_s=25.0, outlier_p=0.05, kidnap_at_s=12.0, kidnap_offset_m=(2.5, -2.5)
    )
    with caplog.at_level(logging.WARNING, logger="robotd.fusion.ekf"):
        ekf, err = run_synthetic(spec, seed=5)
    assert ekf.stats.kidnaps == 1
    assert "kidnapped robot" in caplog.text
    t, e = err[:, 0], err[:, 1]
    assert e[(t > 12.0) & (t < 12.2)].max() > 3.0  # the jump itself
    late = e[t > 14.0]
    assert late.max() < 0.5  # re-initialised from vision within 2 s
    assert ekf.stats.last_kidnap_t_ns is not None
    assert 12.0 < ekf.stats.last_kidnap_t_ns / 1e9 < 13.5
