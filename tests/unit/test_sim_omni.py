"""The omni renderer: calibration, the image convention, geometry against robotd.field."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from robotd.config import load_config
from robotd.errors import ConfigError
from robotd.sim.omni import OmniRenderer
from robotd.vision.mirror import MirrorCalibration


@pytest.fixture(scope="module")
def cfg():
    return load_config(env={})


@pytest.fixture(scope="module")
def renderer(cfg):
    return OmniRenderer(cfg, seed=3)


def _profile(img: np.ndarray, center, angle: float, r0: float, r1: float, step: float = 0.05):
    """Red channel sampled along the image ray at ``angle`` (rad, CCW with v up)."""
    r = np.arange(r0, r1, step, dtype=np.float32)
    mx = (center[0] + r * math.cos(angle)).astype(np.float32)[None, :]
    my = (center[1] - r * math.sin(angle)).astype(np.float32)[None, :]
    red = cv2.remap(img[:, :, 2], mx, my, cv2.INTER_LINEAR)[0].astype(np.float64)
    return r, red


def _white_run(r: np.ndarray, red: np.ndarray, level: float) -> tuple[float, float]:
    """Radii where the profile first rises above ``level`` and falls back (interpolated)."""
    above = red > level
    i = int(np.argmax(above))
    assert above[i], "no white line on this ray"
    j = i + int(np.argmax(~above[i:]))
    rise = r[i - 1] + (level - red[i - 1]) / (red[i] - red[i - 1]) * (r[i] - r[i - 1])
    fall = r[j - 1] + (red[j - 1] - level) / (red[j - 1] - red[j]) * (r[j] - r[j - 1])
    return float(rise), float(fall)


def test_calibration_is_monotonic_and_its_two_directions_invert(cfg):
    cal = MirrorCalibration.from_config(cfg.omni)
    d = np.linspace(0.25, 10.0, 200)
    r = cal.ground_to_radius(d)
    assert np.all(np.diff(r) > 0)
    np.testing.assert_allclose(cal.radius_to_ground(r), d, atol=1e-9)
    assert cal.ground_to_radius(1.0) == pytest.approx(90.0)
    assert isinstance(cal.radius_to_ground(120.0), float)


@pytest.mark.parametrize(
    ("radii", "ground"),
    [([10.0, 20.0], [1.0]), ([10.0, 5.0], [1.0, 2.0]), ([10.0, 20.0], [2.0, 2.0])],
)
def test_calibration_rejects_bad_tables(radii, ground):
    with pytest.raises(ConfigError, match="calib"):
        MirrorCalibration(radii, ground, mirror_radius_px=180, robot_mask_radius_px=30)


def test_frame_shape_and_determinism(renderer, cfg):
    a = renderer.render(2.0, 3.0, 0.4, rng=np.random.default_rng(9))
    b = renderer.render(2.0, 3.0, 0.4, rng=np.random.default_rng(9))
    c = renderer.render(2.0, 3.0, 0.4, rng=np.random.default_rng(10))
    assert a.shape == (cfg.camera.height, cfg.camera.width, 3) and a.dtype == np.uint8
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


@pytest.mark.parametrize("theta", [math.pi / 2, 0.0, 2.2, -1.0])
@pytest.mark.parametrize("behind_m", [0.8, 1.5, 2.6])
def test_halfway_line_lands_at_the_calibrated_radius(renderer, theta, behind_m):
    """A line ``behind_m`` metres towards -y_f appears at image angle -90° - θ + 90° = -θ."""
    fg = renderer.field
    cx, cy = fg.center
    # Stand off the centre circle's and marks' way: 1.8 m to the side of the centre spot.
    x, y = cx + 1.8, cy + behind_m
    img = renderer.render(x, y, theta, randomize=False)
    angle = -math.pi / 2 - theta + math.pi / 2  # field direction -y_f in the image
    cal = renderer.calib
    half_w = fg.line_width_m / 2
    r_near, r_far = cal.ground_to_radius(behind_m - half_w), cal.ground_to_radius(behind_m + half_w)
    r, red = _profile(img, renderer.center, angle, r_near - 6, r_far + 6)
    rise, fall = _white_run(r, red, level=(52 + 235) / 2)
    assert rise == pytest.approx(r_near, abs=1.0)
    assert fall == pytest.approx(r_far, abs=1.0)
    # By robotd.field: the ray meets a line's centre at behind_m and no line before it.
    assert float(fg.distance_to_lines(x, y - behind_m)) == pytest.approx(0.0, abs=1e-9)
    before = np.linspace(0.0, behind_m - half_w - 0.01, 50)
    assert np.all(fg.distance_to_lines(np.full_like(before, x), y - before) > half_w)


def test_centre_circle_is_a_ring_at_its_radius(renderer):
    fg = renderer.field
    cx, cy = fg.center
    img = renderer.render(cx, cy, 1.0, randomize=False)
    target = renderer.calib.ground_to_radius(1.0)  # the centre circle's radius, m
    for angle in np.linspace(0.3, 2 * math.pi, 7, endpoint=False):
        phi = angle + 1.0 - math.pi / 2  # field direction of this image ray
        if abs(math.sin(phi)) < 0.2:
            continue  # this ray runs along the halfway line
        r, red = _profile(img, renderer.center, angle, target - 10, target + 10)
        rise, fall = _white_run(r, red, level=(52 + 235) / 2)
        assert (rise + fall) / 2 == pytest.approx(target, abs=1.0)


def test_forward_is_image_up_and_right_is_image_right(renderer):
    """The robot frame convention: forward obstacle straight up, right-hand ball to the right."""
    x, y, theta = 2.0, 2.0, 0.0  # facing +x_f: forward = +x_f, right = -y_f
    img = renderer.render(
        x, y, theta, obstacles=[(x + 1.5, y, 0.25)], ball=(x, y - 1.0), randomize=False
    )
    cu, cv = renderer.center
    up = img[round(cv - renderer.calib.ground_to_radius(1.6)), round(cu)]
    assert up.max() < 80  # dark robot cover, not green carpet
    right = img[round(cv), round(cu + renderer.calib.ground_to_radius(1.0))]
    assert right[2] > 180 and right[0] < 80  # orange ball: lots of red, little blue


def test_tall_obstacle_hides_everything_radially_behind(renderer):
    cx, cy = renderer.field.center
    clear = renderer.render(cx, cy - 2.5, math.pi / 2, randomize=False)
    hidden = renderer.render(
        cx, cy - 2.5, math.pi / 2, obstacles=[(cx, cy - 1.5, 0.25)], randomize=False
    )
    cu, cv = renderer.center
    cal = renderer.calib
    column = [round(cv - cal.ground_to_radius(d)) for d in (1.3, 2.0, 3.0, 6.0)]
    green_hidden = cv2.inRange(
        cv2.cvtColor(hidden, cv2.COLOR_BGR2HSV), (35, 60, 40), (85, 255, 255)
    )
    green_clear = cv2.inRange(cv2.cvtColor(clear, cv2.COLOR_BGR2HSV), (35, 60, 40), (85, 255, 255))
    for row in column:
        assert green_hidden[row, round(cu)] == 0  # robot cover or its team band
        assert green_clear[row, round(cu)] == 255
    # In front of the obstacle nothing changed.
    row = round(cv - cal.ground_to_radius(0.5))
    assert np.array_equal(hidden[row, round(cu)], clear[row, round(cu)])


def test_randomized_frames_vary_surroundings_but_keep_the_carpet(renderer):
    rng = np.random.default_rng(1)
    frames = [renderer.render(3.0, 4.0, 0.0, rng=rng) for _ in range(6)]
    ring = np.zeros(frames[0].shape[:2], np.uint8)
    cv2.circle(ring, (320, 180), 175, 255, 6)
    outer = [f[ring > 0].mean(axis=0) for f in frames]
    assert np.std(outer, axis=0).max() > 5  # walls, people, floor differ frame to frame
    for f in frames:
        hsv = cv2.cvtColor(f, cv2.COLOR_BGR2HSV)
        green = cv2.inRange(hsv, (35, 60, 40), (85, 255, 255))
        assert green[180 - 60 : 180 + 60, 320 - 60 : 320 + 60].mean() > 0.5 * 255


def test_two_renderers_with_one_seed_draw_identical_sequences(cfg):
    """No stale buffer or uninitialised texel may leak into a frame (datasets must resume)."""
    a, b = OmniRenderer(cfg, seed=4), OmniRenderer(cfg, seed=4)
    rng = np.random.default_rng(0)
    poses = rng.uniform((0, 0, -3), (6.75, 9, 3), (30, 3))
    for x, y, th in poses:
        fa = a.render(
            x, y, th, obstacles=[(3, 4, 0.25)], ball=(2, 2), rng=np.random.default_rng(int(x * 1e3))
        )
        fb = b.render(
            x, y, th, obstacles=[(3, 4, 0.25)], ball=(2, 2), rng=np.random.default_rng(int(x * 1e3))
        )
        assert np.array_equal(fa, fb)


def test_pictures_for_the_docs(tmp_path):
    from robotd.sim.pictures import make_pictures

    paths = make_pictures(tmp_path)
    assert sorted(p.name for p in paths) == [
        "omni_match.png",
        "omni_plain.png",
        "omni_variations.png",
    ]
    assert cv2.imread(str(paths[0])).shape == (360, 640, 3)


def test_configured_centre_offset_moves_the_mirror_image():
    cfg = load_config(env={}, overrides=["omni.center_offset_px=[6.0, -4.0]"])
    r = OmniRenderer(cfg, seed=0)
    assert r.center == (319.5 + 6.0, 179.5 - 4.0)
    cx, cy = r.field.center
    img = r.render(cx, cy, 1.0, randomize=False)
    target = r.calib.ground_to_radius(1.0)
    rr, red = _profile(img, r.center, 0.3, target - 10, target + 10)
    rise, fall = _white_run(rr, red, level=(52 + 235) / 2)
    assert (rise + fall) / 2 == pytest.approx(target, abs=1.0)


def test_fixed_variant_and_lighting(renderer):
    from robotd.sim.omni_paint import Lighting

    dark = renderer.render(2, 3, 0, variant=2, lighting=Lighting(gain=0.7, noise_level=-1))
    bright = renderer.render(2, 3, 0, variant=2, lighting=Lighting(gain=1.3, noise_level=-1))
    assert bright.mean() > dark.mean() + 10
    with pytest.raises(ValueError, match="scene variant"):
        renderer.render(2, 3, 0, variant=99)
