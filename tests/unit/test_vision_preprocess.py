"""Pre-processing (paper 3.1) on hand-made frames with known green / non-green areas."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from robotd.config import Config
from robotd.errors import ConfigError
from robotd.vision.preprocess import Preprocessor

GREEN = (40, 160, 40)  # BGR: H ≈ 60 (OpenCV), well inside the default threshold
WHITE = (255, 255, 255)
BLUE = (200, 60, 20)


def frame() -> np.ndarray:
    """640x360 Io: a green field disc (r 150) with a white line, a blue wall ring outside
    it, a green blob outside the mirror circle, a grey robot body at the centre."""
    img = np.full((360, 640, 3), 30, np.uint8)
    c = (320, 180)  # the pixel nearest the frame centre (319.5, 179.5)
    cv2.circle(img, c, 178, BLUE, -1)
    cv2.circle(img, c, 150, GREEN, -1)
    cv2.line(img, (170, 180), (470, 180), WHITE, 6)  # the halfway line cuts the disc in two
    cv2.circle(img, c, 25, (90, 90, 90), -1)
    cv2.circle(img, (40, 40), 30, GREEN, -1)  # green outside the mirror: must be ignored
    return img


def pre(**kw: object) -> Preprocessor:
    args = {"inner_radius_px": 30.0, "outer_radius_px": 180.0, "ip_px": 360, "out_px": 360}
    args.update(kw)
    return Preprocessor(**args)  # type: ignore[arg-type]


def test_field_kept_everything_else_black() -> None:
    out = pre().run(frame())
    ip = out.image
    assert ip.shape == (360, 360, 3) and ip.dtype == np.uint8
    c = 179.5
    # Green field pixels survive in both halves (the white line does not split the mask).
    assert tuple(ip[round(c - 80), round(c)]) == GREEN
    assert tuple(ip[round(c + 80), round(c)]) == GREEN
    assert tuple(ip[round(c), round(c + 100)]) == WHITE  # the line inside the field stays
    assert not ip[round(c), round(c)].any()  # robot body masked (inner circle)
    assert not ip[round(c - 165), round(c)].any()  # blue wall ring: outside the hull
    assert not ip[0, 0].any() and not ip[359, 359].any()  # outside the Ip circle
    assert 0.6 < out.field_fraction < 0.8  # disc r 150 in the 30..180 ring: ≈ 0.68


def test_resize_to_cnn_input() -> None:
    big = pre().run(frame()).image
    small = pre(out_px=96).run(frame())
    assert small.image.shape == (96, 96, 3)
    expect = cv2.resize(big, (96, 96), interpolation=cv2.INTER_AREA)
    assert np.array_equal(small.image, expect)


def test_no_green_gives_black_and_zero_fraction() -> None:
    img = np.full((360, 640, 3), (200, 60, 20), np.uint8)
    out = pre().run(img)
    assert out.field_fraction == 0.0 and not out.image.any()


def test_centre_offset_moves_the_crop() -> None:
    img = frame()
    shifted = np.zeros_like(img)
    shifted[:, 10:] = img[:, :-10]  # mirror centre 10 px to the right
    a = pre().run(img).image
    b = pre(center_offset_px=(10.0, 0.0)).run(shifted).image
    assert np.array_equal(a, b)


def test_crop_pads_when_leaving_the_frame() -> None:
    img = frame()
    p = pre(center_offset_px=(0.0, 30.0))
    crop = p.crop(img)
    assert crop.shape == (360, 360, 3)
    assert not crop[-30:].any()  # below the frame: zero padding


def test_bad_inputs() -> None:
    with pytest.raises(ValueError, match="uint8 BGR"):
        pre().run(np.zeros((360, 640), np.uint8))
    with pytest.raises(ValueError, match="uint8 BGR"):
        pre().run(np.zeros((360, 640, 3), np.float32))
    with pytest.raises(ConfigError, match="robot mask radius"):
        pre(inner_radius_px=200.0)


def test_from_config_checks_hsv_triplets() -> None:
    from dataclasses import replace

    cfg = Config()
    p = Preprocessor.from_config(cfg)
    assert p.out_px == cfg.vision.input_px and p.ip_px == cfg.vision.ip_px
    bad = replace(cfg, vision=replace(cfg.vision, green_hsv_min=[35, 60]))
    with pytest.raises(ConfigError, match="green_hsv_min"):
        Preprocessor.from_config(bad)
