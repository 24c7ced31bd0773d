"""The line fit (robotd.vision.linefit) on rendered and synthetic frames, and the EKF's use of it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robotd.config import load_config
from robotd.config.schema import Config
from robotd.field import Arc, FieldGeometry, Segment
from robotd.fusion import PoseEkf
from robotd.sensors.imu.accel import PlanarAccel
from robotd.sim.omni import OmniRenderer
from robotd.vision.compass import LineCompass
from robotd.vision.linefit import DistanceMap, FieldLines, LinePositionFit

CFG = Config()
MS = 1_000_000


@pytest.fixture(scope="module")
def renderer() -> OmniRenderer:
    return OmniRenderer(CFG, seed=23)


@pytest.fixture(scope="module")
def lines() -> FieldLines:
    fl = FieldLines.from_config(CFG)
    assert fl is not None and fl.fit is not None
    return fl


def _fit(lines: FieldLines) -> LinePositionFit:
    assert lines.fit is not None
    return lines.fit


def test_clean_frames_give_the_position_to_a_centimetre(
    renderer: OmniRenderer, lines: FieldLines
) -> None:
    # Noise-free reference frames, the prior 0.15-0.25 m off: the fit finds the truth.
    rng = np.random.default_rng(3)
    errs = []
    for _ in range(12):
        x, y, th = rng.uniform(0.6, 6.1), rng.uniform(0.6, 8.4), rng.uniform(-math.pi, math.pi)
        a = rng.uniform(0, 2 * math.pi)
        prior = (x + 0.2 * math.cos(a), y + 0.2 * math.sin(a))
        white = lines.grid.whiteness(renderer.render(x, y, th, randomize=False))
        fix = _fit(lines).fit(white, prior, th)
        if fix is None:
            continue
        errs.append(math.hypot(fix.xy[0] - x, fix.xy[1] - y))
    assert len(errs) >= 10
    assert max(errs) < 0.03, errs


def test_match_like_frames_have_the_error_their_covariance_claims(
    renderer: OmniRenderer, lines: FieldLines
) -> None:
    # Randomised frames as the match renders them (scene, people, lighting, noise, ±3 px
    # mirror-centre jitter), other robots near ours, the heading 0.5° off, the prior
    # 0.12 m off: errors of centimetres, and the normalised squared error (NEES, chi² with
    # 2 dof) near its mean of 2, so the EKF weighs the fixes right.
    rng = np.random.default_rng(8)
    errs, nees, refused = [], [], 0
    for _ in range(60):
        x, y, th = rng.uniform(0.2, 6.5), rng.uniform(0.2, 8.8), rng.uniform(-math.pi, math.pi)
        b = rng.uniform(0, 2 * math.pi, 2)
        obstacles = [(x + 0.7 * math.cos(b[0]), y + 0.7 * math.sin(b[0]), 0.25),
                     (x + 1.6 * math.cos(b[1]), y + 1.6 * math.sin(b[1]), 0.25)]  # fmt: skip
        image = renderer.render(x, y, th, obstacles=obstacles, rng=rng)
        off = rng.normal(0.0, 0.12, 2)
        fix = _fit(lines).fit(
            lines.grid.whiteness(image), (x + off[0], y + off[1]), th + math.radians(0.5)
        )
        if fix is None:
            refused += 1
            continue
        e = np.array([fix.xy[0] - x, fix.xy[1] - y])
        errs.append(float(np.hypot(*e)))
        nees.append(float(e @ np.linalg.solve(fix.cov, e)))
    assert refused <= 6
    assert float(np.percentile(errs, 90)) < 0.12, np.percentile(errs, 90)
    assert max(errs) < 0.25, max(errs)
    assert 1.0 < float(np.mean(nees)) < 3.5, np.mean(nees)
    assert float(np.mean(np.asarray(nees) > 13.8)) < 0.05  # the EKF's 99.9 % gate


def test_a_blank_floor_fixes_nothing(lines: FieldLines) -> None:
    size = lines.grid.size
    assert _fit(lines).fit(np.full((size, size), 90.0, np.float32), (3.0, 3.0), 0.0) is None
    assert _fit(lines).fit(np.zeros((size, size), np.float32), (3.0, 3.0), 0.0) is None


def _painted(fit: LinePositionFit, fld: FieldGeometry, x: float, y: float, th: float) -> np.ndarray:
    """A whiteness grid with ``fld``'s markings seen from (x, y, θ): 200 on them, 60 off."""
    xr, yr = np.meshgrid(fit.compass.cell_centres_m, fit.compass.cell_centres_m)
    a = th - math.pi / 2
    xf = x + math.cos(a) * xr - math.sin(a) * yr
    yf = y + math.sin(a) * xr + math.cos(a) * yr
    on = fld.distance_to_lines(xf, yf) < fld.line_width_m / 2
    return np.where(on, 200.0, 60.0).astype(np.float32)


def _field(*segments: Segment, arcs: tuple[Arc, ...] = ()) -> FieldGeometry:
    return FieldGeometry(
        name="test", carpet=(0.0, 0.0, 6.0, 6.0), playing_area=(0.5, 0.5, 5.5, 5.5),
        line_width_m=0.08, segments=segments, arcs=arcs, penalty_marks=(),
        goal_width_m=1.0, goal_depth_m=0.5,
    )  # fmt: skip


def test_one_line_fixes_only_the_distance_across_it() -> None:
    # A single marking along x: y is fixed to centimetres, x not at all (its std huge).
    fld = _field(Segment(0.0, 3.0, 6.0, 3.0))
    fit = LinePositionFit(LineCompass.from_config(CFG), DistanceMap.of(fld, 0.02))
    fix = fit.fit(_painted(fit, fld, 2.5, 3.6, 0.4), (2.6, 3.75), 0.4)
    assert fix is not None
    assert fix.xy[1] == pytest.approx(3.6, abs=0.02)
    sx, sy = math.sqrt(fix.cov[0, 0]), math.sqrt(fix.cov[1, 1])
    assert sy < 0.06 and sx > 10 * sy, (sx, sy)


def test_two_parallel_lines_the_prior_cannot_tell_apart_are_refused() -> None:
    # Markings at y = 3.0 and 3.3; the camera shows only the one at 3.0, 0.9 m behind the
    # robot. From a prior 0.15 m too far forward the points land midway between the two:
    # either marking fits them as well, so the fit refuses instead of guessing.
    fld = _field(Segment(0.0, 3.0, 6.0, 3.0), Segment(0.0, 3.3, 6.0, 3.3))
    seen = _field(Segment(0.0, 3.0, 6.0, 3.0))  # what the camera shows: one line
    fit = LinePositionFit(LineCompass.from_config(CFG), DistanceMap.of(fld, 0.02))
    assert fit.fit(_painted(fit, seen, 2.5, 3.9, 0.0), (2.5, 4.05), 0.0) is None
    # With both lines in the picture the pair is unambiguous.
    fix = fit.fit(_painted(fit, fld, 2.5, 3.9, 0.0), (2.5, 4.05), 0.0)
    assert fix is not None and fix.xy[1] == pytest.approx(3.9, abs=0.02)


def test_field_lines_from_config_follow_the_switches() -> None:
    assert FieldLines.from_config(load_config(None, overrides=[
        "vision.line_compass=false", "vision.line_fit=false"])) is None  # fmt: skip
    only_compass = FieldLines.from_config(load_config(None, overrides=["vision.line_fit=false"]))
    assert only_compass is not None and only_compass.fit is None
    only_fit = FieldLines.from_config(load_config(None, overrides=["vision.line_compass=false"]))
    assert only_fit is not None and only_fit.fit is not None and not only_fit.use_compass


def test_read_skips_what_is_not_asked(renderer: OmniRenderer, lines: FieldLines) -> None:
    image = renderer.render(3.0, 2.2, 0.3, randomize=False)
    both = lines.read(image, (3.05, 2.15, 0.3))
    assert both.compass is not None and both.fix is not None
    no_prior = lines.read(image, None)
    assert no_prior.fix is None and no_prior.compass is not None
    no_compass = lines.read(image, (3.05, 2.15, 0.3), compass=False)
    assert no_compass.compass is None and no_compass.fix is not None


def test_bad_fit_parameters_are_named() -> None:
    with pytest.raises(ValueError, match="step_m"):
        LinePositionFit(
            LineCompass.from_config(CFG), DistanceMap.of(_field(Segment(0, 1, 1, 1)), 0.05),
            step_m=0.5, search_m=0.2,
        )  # fmt: skip


# --- the EKF ------------------------------------------------------------------------------


def _settled(x: float, y: float) -> PoseEkf:
    """A filter that knows it stands at (x, y), heading 90°, to a few centimetres."""
    ekf = PoseEkf.from_config(CFG)
    ekf.set_pose(0, x, y, math.pi / 2)
    return ekf


def test_an_unsure_filter_takes_line_fixes_only_where_the_cnn_agrees() -> None:
    ekf = PoseEkf.from_config(CFG)  # position std 3 m: the fit's search could be anywhere
    assert not ekf.update_line_position(10 * MS, (3.0, 3.0), np.eye(2) * 0.05**2)
    assert ekf.stats.rejected.get("line_fix") == 1
    # Unsure, it takes a line fix only where the CNN's fix of the same moment agrees.
    ekf.update_position(12 * MS, (3.9, 3.0), np.eye(2) * 0.3**2, "cnn")
    assert ekf.estimate().sigma_xy_m > 0.25
    assert not ekf.update_line_position(12 * MS, (3.0, 3.0), np.eye(2) * 0.05**2)  # 0.9 m off
    assert ekf.update_line_position(12 * MS, (3.7, 3.1), np.eye(2) * 0.05**2)  # 0.22 m off
    ekf.set_pose(20 * MS, 3.0, 3.0, 0.0)
    assert ekf.update_line_position(30 * MS, (3.02, 2.99), np.eye(2) * 0.05**2)
    assert ekf.stats.accepted.get("line_fix") == 2


def test_a_near_line_fix_passes_a_confident_filter_that_is_wrong() -> None:
    # The filter is sure to 2 cm but 0.3 m off (wheels that skid before the traction check
    # calls it): the chi2 gate alone refuses the fix that shows it; the line fit searched
    # only near the prior, so within 0.35 m it passes.
    def confident(cfg: Config = CFG) -> PoseEkf:
        ekf = PoseEkf.from_config(cfg)
        ekf.set_pose(0, 3.0, 3.0, 0.0)
        for k in range(1, 6):
            ekf.update_line_position(k * 10 * MS, (3.0, 3.0), np.eye(2) * 0.02**2)
        assert ekf.estimate().sigma_xy_m < 0.02
        return ekf

    chi2_only = confident(load_config(None, overrides=["fusion.line_fit_gate_m=0"]))
    assert not chi2_only.update_line_position(60 * MS, (3.3, 3.0), np.eye(2) * 0.045**2)
    ekf = confident()
    assert ekf.update_line_position(60 * MS, (3.3, 3.0), np.eye(2) * 0.045**2)
    for k in range(7, 12):  # a few more bring it over
        assert ekf.update_line_position(k * 10 * MS, (3.3, 3.0), np.eye(2) * 0.045**2)
    assert ekf.estimate().x > 3.2
    far = confident()  # further than the fit could have searched: the chi2 gate again
    assert not far.update_line_position(60 * MS, (3.5, 3.0), np.eye(2) * 0.045**2)


def test_line_fixes_wait_while_the_cnn_disputes_the_prior() -> None:
    # Two fixes in a row 2 m off (refused: a kidnapping not yet confirmed): the fit would
    # have searched around the old place, so its answer is not taken either.
    ekf = PoseEkf.from_config(CFG)
    ekf.set_pose(0, 3.0, 3.0, 0.0)
    assert ekf.update_line_position(10 * MS, (3.01, 3.0), np.eye(2) * 0.045**2)
    for k in (2, 3):
        assert not ekf.update_position(k * 10 * MS, (5.0, 3.0), np.eye(2) * 0.2**2)
    assert not ekf.update_line_position(40 * MS, (3.01, 3.0), np.eye(2) * 0.045**2)
    assert ekf.update_position(50 * MS, (3.05, 3.0), np.eye(2) * 0.2**2)  # agrees again
    assert ekf.update_line_position(60 * MS, (3.01, 3.0), np.eye(2) * 0.045**2)
    off = PoseEkf.from_config(load_config(None, overrides=["fusion.line_fit_disputed_after=0"]))
    off.set_pose(0, 3.0, 3.0, 0.0)
    for k in (2, 3):
        off.update_position(k * 10 * MS, (5.0, 3.0), np.eye(2) * 0.2**2)
    assert off.update_line_position(40 * MS, (3.01, 3.0), np.eye(2) * 0.045**2)


T0 = 10**12
GYRO_NS = 5 * MS


def _shoved(with_line_fixes: bool, clipped: bool = True) -> tuple[PoseEkf, tuple[float, float]]:
    """A robot driving at 1 m/s along +x_f (facing +y_f), shoved along +y_f to 1.5 m/s; the
    filter 1 s later and the true (x, y) (m). ``clipped``: the push's one accelerometer
    sample sits at the ±16 g rail, so the filter felt 0.78 of the 1.5 m/s (the misses of
    docs/FUSION.md); the wheels go on saying 1 m/s along x. Else no shove."""
    ekf = PoseEkf.from_config(CFG)
    ekf.set_pose(T0, 2.0, 4.0, math.pi / 2)
    quiet = PlanarAccel(0.0, 0.0)
    wheels = ekf.drive.wheel_speeds(1.0, 0.0, 0.0, math.pi / 2)
    for k in range(1, 201):  # 1 s at 1 m/s
        ekf.update_gyro(T0 + k * GYRO_NS, 0.0, None, accel=quiet)
        if k % 2 == 0:
            ekf.update_wheels(T0 + k * GYRO_NS, wheels)
    t_hit = T0 + 201 * GYRO_NS
    x_hit = 2.0 + 1.0 * 201 * GYRO_NS / 1e9
    vy = 0.0
    if clipped:
        ekf.update_gyro(
            t_hit, 0.0, None, accel=PlanarAccel(0.0, 157.0, saturated=True, rail_y=True)
        )
        vy = 1.5
    rng = np.random.default_rng(4)
    truth = (x_hit, 4.0)
    for k in range(1, 201):
        t = t_hit + k * GYRO_NS
        dt = k * GYRO_NS / 1e9
        truth = (x_hit + 1.0 * dt, 4.0 + vy * dt)
        ekf.update_gyro(t, 0.0, None, accel=quiet)
        if k % 2 == 0:
            ekf.update_wheels(t, wheels)
        if with_line_fixes and k % 16 == 0:  # 12.5 Hz, 4.5 cm errors
            xy = (truth[0] + rng.normal(0, 0.045), truth[1] + rng.normal(0, 0.045))
            ekf.update_line_position(t, xy, np.eye(2) * 0.045**2)
    return ekf, truth


def test_line_fixes_measure_the_velocity_a_clipped_shove_left_out() -> None:
    # The accelerometer at its rail felt 0.78 of the 1.5 m/s; the wheels, still saying
    # 1 m/s along x, cannot tell. Alone the filter ends 0.7 m behind; line fixes put the
    # velocity right within a few frames.
    blind, truth = _shoved(with_line_fixes=False)
    assert truth[1] - blind.estimate().y > 0.5
    ekf, truth = _shoved(with_line_fixes=True)
    e = ekf.estimate()
    assert ekf.stats.accepted.get("line_fix", 0) >= 10
    assert math.hypot(e.x - truth[0], e.y - truth[1]) < 0.1, (e.x, e.y, truth)
    assert e.vy == pytest.approx(1.5, abs=0.25)


def test_with_grip_line_fixes_leave_the_velocity_to_the_wheels() -> None:
    # Driving at 1 m/s with grip: no slip episode, the wheels carry the velocity and the
    # fixes (noisy by 4.5 cm) only the position.
    ekf, truth = _shoved(with_line_fixes=True, clipped=False)
    e = ekf.estimate()
    assert ekf.stats.slip_events == 0 and ekf.stats.accepted.get("line_fix", 0) >= 10
    assert e.vx == pytest.approx(1.0, abs=0.03) and e.vy == pytest.approx(0.0, abs=0.03)
    assert math.hypot(e.x - truth[0], e.y - truth[1]) < 0.05


def test_a_malformed_line_fix_is_named() -> None:
    ekf = _settled(1.0, 1.0)
    with pytest.raises(ValueError, match="line fix needs finite xy"):
        ekf.update_line_position(MS, (1.0, math.nan), np.eye(2))
    with pytest.raises(ValueError, match="line fix"):
        ekf.update_line_position(MS, (1.0, 1.0), np.eye(3))
