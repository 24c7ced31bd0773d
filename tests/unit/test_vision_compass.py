"""The field-line compass on rendered omni frames, and the EKF's heading-mod-90° update."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robotd.config.schema import Config
from robotd.fusion import PoseEkf
from robotd.sim.omni import OmniRenderer
from robotd.vision.compass import CompassReading, LineCompass

CFG = Config()
MS = 1_000_000


def _wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


@pytest.fixture(scope="module")
def renderer() -> OmniRenderer:
    return OmniRenderer(CFG, seed=11)


def test_heading_from_randomised_frames_within_a_degree(renderer: OmniRenderer) -> None:
    # Match-like frames: scene variants, people, lighting, noise, centre jitter, other
    # robots and the ball near ours. The prior is the truth +- 3° (a drifted gyro).
    compass = LineCompass.from_config(CFG)
    rng = np.random.default_rng(5)
    errors, refused = [], 0
    for _ in range(40):
        x, y, th = rng.uniform(0.6, 6.1), rng.uniform(0.3, 8.7), rng.uniform(-math.pi, math.pi)
        obstacles = [(x + 0.8, y - 0.3, 0.25), (x - 0.5, y + 1.1, 0.25)]
        reading = compass.measure(renderer.render(x, y, th, obstacles=obstacles, ball=(x, y + 0.6)))
        if reading is None:
            refused += 1
            continue
        est = reading.heading_near(th + math.radians(rng.uniform(-3, 3)))
        errors.append(_wrap_deg(math.degrees(est - th)))
    assert refused <= 2
    err = np.abs(errors)
    assert err.max() < 1.5, err.max()
    assert float(np.sqrt(np.mean(err**2))) < 0.5


def test_the_reading_turns_with_the_robot(renderer: OmniRenderer) -> None:
    # Same spot, heading +10°: the line families turn by -10° in the robot frame.
    compass = LineCompass.from_config(CFG)
    a = compass.measure(renderer.render(3.0, 2.2, 0.3, randomize=False))
    b = compass.measure(renderer.render(3.0, 2.2, 0.3 + math.radians(10), randomize=False))
    assert a is not None and b is not None
    turned = _wrap_deg(math.degrees(b.heading_near(0.3 + math.radians(10)) - a.heading_near(0.3)))
    assert turned == pytest.approx(10.0, abs=0.3)


def test_no_lines_no_reading() -> None:
    # An evenly green frame (carpet without markings) and a black one: nothing to measure.
    compass = LineCompass.from_config(CFG)
    green = np.zeros((CFG.camera.height, CFG.camera.width, 3), np.uint8)
    green[:] = (40, 140, 40)
    noise = np.random.default_rng(1).normal(0, 2, green.shape)
    assert compass.measure(np.clip(green + noise, 0, 255).astype(np.uint8)) is None
    assert compass.measure(np.zeros_like(green)) is None


def test_heading_near_picks_the_nearest_multiple_of_90_degrees() -> None:
    r = CompassReading(psi_rad=math.radians(10.0), sigma_rad=0.01, aligned=0.8, votes=500)
    # θ ≡ -10° (mod 90°): candidates -10, 80, 170, -100 ...
    assert math.degrees(r.heading_near(math.radians(75))) == pytest.approx(80.0)
    assert math.degrees(r.heading_near(math.radians(-170))) == pytest.approx(170.0)  # -190, wrapped
    assert math.degrees(r.heading_near(math.radians(-95))) == pytest.approx(-100.0)
    assert math.degrees(r.heading_near(math.radians(179))) == pytest.approx(170.0)


def test_bad_grid_is_refused() -> None:
    from robotd.vision.mirror import MirrorCalibration

    calib = MirrorCalibration.from_config(CFG.omni)
    with pytest.raises(ValueError, match="min_range_m < range_m"):
        LineCompass(calib, (320.0, 180.0), range_m=0.3, min_range_m=0.5)


def _ekf(theta: float) -> PoseEkf:
    ekf = PoseEkf.from_config(CFG)
    ekf.set_pose(0, 3.0, 4.0, theta)
    return ekf


def _creep(ekf: PoseEkf, t0: int, seconds: float, rate: float, every: int, theta: float) -> int:
    """Gyro ``rate`` and creeping wheels (never a zero-velocity update) at 100 Hz; a line
    heading (θ mod 90° = ``theta``, 0.5° std) every ``every`` samples. Returns the end time."""
    t = t0
    for k in range(1, round(seconds * 100) + 1):
        t = t0 + k * 10 * MS
        ekf.update_gyro(t, rate)
        ekf.update_wheels(t, np.full(4, 1e-3))
        if every and k % every == 0:
            ekf.update_heading_mod(t, theta - math.pi / 2 * 3, math.radians(0.5))
    return t


def test_heading_mod_learns_the_bias_the_calibration_missed() -> None:
    # The gyro reads 0.0002 rad/s (0.011 °/s, twice the usual calibration error plus
    # walk) too high. Without lines the heading is 3.4° off after 300 s; line headings at
    # 10 Hz hold it and teach the filter the bias, which then holds it without them.
    bias = 2e-4
    alone = _ekf(0.2)
    _creep(alone, 0, 300.0, bias, 0, 0.2)
    assert abs(math.degrees(alone.estimate().theta - 0.2)) > 2.0
    ekf = _ekf(0.2)
    t = _creep(ekf, 0, 120.0, bias, 10, 0.2)
    assert ekf.stats.accepted["lines"] == 1200
    assert abs(math.degrees(ekf.estimate().theta - 0.2)) < 0.2
    assert ekf.estimate().gyro_bias == pytest.approx(bias, abs=5e-5)
    _creep(ekf, t, 60.0, bias, 0, 0.2)  # a minute without lines
    assert abs(math.degrees(ekf.estimate().theta - 0.2)) < 0.4


def test_heading_mod_brings_back_a_confident_filter_that_drifted() -> None:
    # A bias far beyond the filter's prior (0.01 rad/s): its heading runs off faster than
    # the lines pull, P_θθ says 0.1°, yet the lines within line_heading_gate_deg keep
    # passing: the error stays bounded instead of growing for good.
    ekf = _ekf(0.2)
    _creep(ekf, 0, 30.0, 0.01, 10, 0.2)
    assert ekf.stats.rejected.get("lines", 0) == 0
    assert abs(math.degrees(ekf.estimate().theta - 0.2)) < 2.0


def test_heading_mod_refused_far_off_or_while_the_heading_is_unknown() -> None:
    ekf = _ekf(0.0)
    ekf.update_gyro(10 * MS, 0.0)
    assert not ekf.update_heading_mod(20 * MS, math.radians(20.0), math.radians(0.5))
    assert ekf.stats.rejected["lines"] == 1
    # A heading std beyond line_heading_max_prior_deg: 20° could be 20° or -70°: refused.
    wide = PoseEkf.from_config(CFG)
    wide.predict_to(0)
    before = wide.estimate().theta
    assert not wide.update_heading_mod(10 * MS, 0.1, math.radians(0.5))
    assert wide.estimate().theta == before


def test_heading_mod_across_the_wrap() -> None:
    ekf = _ekf(math.pi - 0.01)
    # The reading says -π + 0.01 (≡ π + 0.01): 0.02 rad from the filter, not 2π - 0.02.
    assert ekf.update_heading_mod(10 * MS, -math.pi + 0.01, math.radians(0.2))
    th = ekf.estimate().theta
    assert abs(_wrap_deg(math.degrees(th - (math.pi + 0.01)))) < 0.8


@pytest.mark.parametrize("args", [(math.nan, 0.01), (0.0, 0.0), (0.0, -1.0), (math.inf, 0.01)])
def test_heading_mod_bad_input(args: tuple[float, float]) -> None:
    with pytest.raises(ValueError, match="heading fix"):
        _ekf(0.0).update_heading_mod(10 * MS, *args)
