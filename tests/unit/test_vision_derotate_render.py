"""De-rotation against the real omni renderer: same place, other heading, same picture.

A wrong rotation sign still trains (just badly), so only a geometric test like this one
catches it. Also checks the line mark against the rendered field: it points at
the far (+y_f) goal.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

omni = pytest.importorskip("robotd.sim.omni", reason="needs the simulator's omni renderer")

from robotd.config import Config  # noqa: E402
from robotd.vision.linemark import derotate, draw_line_mark  # noqa: E402
from robotd.vision.preprocess import Preprocessor  # noqa: E402


@pytest.fixture(scope="module")
def setup() -> tuple[object, Preprocessor]:
    cfg = Config()
    return omni.OmniRenderer(cfg, seed=0), Preprocessor.from_config(cfg, out_px=360)


def ip(setup: tuple[object, Preprocessor], x: float, y: float, theta: float) -> np.ndarray:
    renderer, pre = setup
    frame = renderer.render(x, y, theta, randomize=False)  # type: ignore[attr-defined]
    return pre.run(frame).image


def diff(a: np.ndarray, b: np.ndarray) -> float:
    """Mean absolute grey difference where both images show something, away from the rim."""
    c = (a.shape[0] - 1) / 2
    yy, xx = np.mgrid[: a.shape[0], : a.shape[1]]
    r = np.hypot(xx - c, yy - c)
    both = (a.any(axis=2)) & (b.any(axis=2)) & (r > 40) & (r < 150)
    return float(np.abs(a.astype(np.int16) - b.astype(np.int16))[both].mean())


@pytest.mark.parametrize(
    ("x", "y", "t1", "t2"),
    [(2.0, 3.0, 0.3, 2.2), (5.1, 7.4, -2.5, 1.0), (3.375, 1.2, math.pi / 2, -0.4)],
)
def test_two_headings_agree_after_derotation(
    setup: tuple[object, Preprocessor], x: float, y: float, t1: float, t2: float
) -> None:
    a, b = ip(setup, x, y, t1), ip(setup, x, y, t2)
    good = diff(derotate(a, t1), derotate(b, t2))
    # A sign slip: rotating by (90° - θ) instead of (θ - 90°).
    bad = diff(derotate(a, math.pi - t1), derotate(b, math.pi - t2))
    raw = diff(a, b)
    assert good < 6.0, good
    assert bad > 3 * good and raw > 3 * good, (good, bad, raw)


def test_derotated_view_matches_heading_plus_y(setup: tuple[object, Preprocessor]) -> None:
    """De-rotation shows what the robot would see facing +y_f (θ = 90°)."""
    x, y, t = 1.5, 6.0, -1.1
    ref = ip(setup, x, y, math.pi / 2)
    assert diff(derotate(ip(setup, x, y, t), t), ref) < 6.0


def test_line_mark_points_to_the_plus_y_goal(setup: tuple[object, Preprocessor]) -> None:
    """The mark points along +y_f: at (3.375, 3.3) the halfway line (y_f = 4.5) is 1.2 m
    ahead along the mark, while 1.2 m the other way (y_f = 2.1) is plain carpet."""
    renderer, pre = setup
    gx, gy = 3.375, 3.3  # on the field's centre line x, 1.2 m short of the halfway line
    c = 179.5
    r = renderer.calib.ground_to_radius(4.5 - gy)  # type: ignore[attr-defined]
    for theta in (0.0, 1.0, 2.5, -2.0):
        img = pre.run(renderer.render(gx, gy, theta, randomize=False)).image  # type: ignore[attr-defined]
        marked = draw_line_mark(img, theta, 9, 60)
        red = (marked[..., 2] == 255) & (marked[..., 1] == 0) & (marked[..., 0] == 0)
        v, u = np.nonzero(red)
        a = math.atan2(-(v.mean() - c), u.mean() - c)

        def at(angle: float, img: np.ndarray = img) -> np.ndarray:
            return img[round(c - r * math.sin(angle)), round(c + r * math.cos(angle))]

        assert at(a).min() > 150, (theta, at(a))  # white line ahead
        behind = at(a + math.pi).astype(int)
        assert behind[1] > behind[0] + 40 and behind[1] > behind[2] + 40, (theta, behind)  # green
