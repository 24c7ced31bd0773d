"""The simulated 360 camera (robotd/daemon/simpano.py): the field's hall from the shipped
marker map, frames rendered at a field pose and localized back to that pose."""

from __future__ import annotations

import math
from importlib import resources

import numpy as np
import pytest

from robotd.angles import wrap_angle
from robotd.config import load_config
from robotd.daemon.markers_fix import Mount
from robotd.daemon.simpano import FIELD_MARKER_MAP, PanoramaCamera, hall_from_map, sim_map_path
from robotd.errors import ConfigError
from robotd.field import krsbi_field
from robotd.markers.localizer import MarkerLocalizer
from robotd.markers.map import load_marker_map, parse_marker_map

# The tests' resolution (the default is 2048 x 1024). At 1024 x 512 the far walls' 0.7 m
# markers are at the detector's limit (~20 px) and from a carpet corner only 2-4 are read.
W, H = 1536, 768
FIELD_MAP = load_marker_map(FIELD_MARKER_MAP)


def cfg_for(*extra: str):
    return load_config(
        env={},
        overrides=["vision.method=markers", f"markers.equirect_width={W}",
                   f"markers.equirect_height={H}", *extra],
    )  # fmt: skip


def test_the_field_map_ships_as_package_data_in_frame_f() -> None:
    shipped = resources.files("robotd.daemon").joinpath("data/field_markers.toml")
    assert shipped.is_file()
    assert 8 <= len(FIELD_MAP) <= 12 and FIELD_MAP.room is None
    assert len(set(FIELD_MAP.ids)) == len(FIELD_MAP)
    # frame F: the walls lie beyond the krsbi carpet, at negative coordinates too
    x0, y0, x1, y1 = krsbi_field().carpet
    xs = [m.center[0] for m in FIELD_MAP.markers]
    ys = [m.center[1] for m in FIELD_MAP.markers]
    assert min(xs) < x0 < x1 < max(xs) and min(ys) < y0 < y1 < max(ys)


def test_hall_is_the_box_of_the_marker_walls_around_the_carpet() -> None:
    hall = hall_from_map(FIELD_MAP, krsbi_field().carpet)
    assert (hall.origin_x, hall.origin_y) == (-1.625, -2.0)
    assert (hall.room.size_x_m, hall.room.size_y_m) == (10.0, 13.0)
    assert hall.room.height_m >= 4.0
    assert hall.to_hall(0.0, 0.0) == (1.625, 2.0)
    for m in FIELD_MAP.markers:  # every marker on a wall of the box (hall frame)
        hx, hy = hall.to_hall(m.center[0], m.center[1])
        on_wall = min(abs(hx), abs(hx - 10.0), abs(hy), abs(hy - 13.0))
        assert on_wall < 1e-9


def _map(markers: str) -> object:
    import tomllib

    text = 'format = 1\ndictionary = "DICT_4X4_50"\n' + markers
    return parse_marker_map(tomllib.loads(text), "test.toml")


WALLS = """
[[markers]]
id = 0
center_m = [-2.0, 4.0, 1.2]
normal = [1.0, 0.0, 0.0]
size_m = 0.7
[[markers]]
id = 1
center_m = [9.0, 4.0, 1.2]
normal = [-1.0, 0.0, 0.0]
size_m = 0.7
[[markers]]
id = 2
center_m = [3.0, -2.0, 1.2]
normal = [0.0, 1.0, 0.0]
size_m = 0.7
"""


def test_hall_refuses_maps_that_are_no_box_around_the_carpet() -> None:
    carpet = krsbi_field().carpet
    with pytest.raises(ConfigError, match="no marker on the north wall"):
        hall_from_map(_map(WALLS), carpet)
    floor = "[[markers]]\nid = 3\ncenter_m = [3.0, 11.0, 0.0]\nnormal = [0.0, 0.0, 1.0]\nsize_m = 0.7\nup = [0.0, 1.0, 0.0]\n"
    with pytest.raises(ConfigError, match=r"marker 3 faces \[0.0, 0.0, 1.0\].*box hall"):
        hall_from_map(_map(WALLS + floor), carpet)
    inside = (
        "[[markers]]\nid = 3\ncenter_m = [3.0, 9.0, 1.2]\nnormal = [0.0, -1.0, 0.0]\nsize_m = 0.7\n"
    )
    with pytest.raises(ConfigError, match="do not enclose the carpet"):
        hall_from_map(_map(WALLS + inside), carpet)
    two = WALLS + (
        "[[markers]]\nid = 4\ncenter_m = [8.5, 6.0, 1.2]\nnormal = [-1.0, 0.0, 0.0]\nsize_m = 0.7\n"
        "[[markers]]\nid = 5\ncenter_m = [3.0, 11.0, 1.2]\nnormal = [0.0, -1.0, 0.0]\nsize_m = 0.7\n"
    )
    with pytest.raises(ConfigError, match=r"east wall's markers lie 8\.500\.\.9\.000 m"):
        hall_from_map(_map(two), carpet)


def test_sim_map_is_the_configured_one_or_the_field_hall(tmp_path) -> None:
    assert sim_map_path(cfg_for()) == FIELD_MARKER_MAP
    other = tmp_path / "m.toml"
    assert sim_map_path(cfg_for(f"markers.map_file={other}")) == other


@pytest.fixture(scope="module")
def camera() -> PanoramaCamera:
    cfg = cfg_for("markers.mount_offset_m=[0.05, -0.1]", "markers.mount_yaw_deg=20")
    return PanoramaCamera(cfg, seed=4)


@pytest.mark.parametrize(
    ("x", "y", "theta"),
    [(3.375, 4.5, math.pi / 2), (0.2, 8.7, -2.4), (6.9, -0.5, 0.3)],
)
def test_rendered_frames_localize_to_the_field_pose(camera, x, y, theta) -> None:
    """Frame F in, frame F out: the renderer's hall frame never leaks into a fix."""
    cfg = camera.cfg
    localizer = MarkerLocalizer.from_config(cfg, FIELD_MAP)
    image = camera.render(x, y, theta, obstacles=[(x + 1.5, y, 0.25)])
    assert image.shape == (H, W, 3) and image.dtype == np.uint8
    fix = localizer.locate(image)
    assert fix.ok, fix.reason
    assert fix.n_markers >= 4  # enough to reject one wrong marker
    mount = Mount.from_config(cfg.markers)
    rx, ry, rth, _ = mount.robot_from_camera(fix.x, fix.y, fix.yaw)
    assert math.hypot(rx - x, ry - y) < 0.02
    assert abs(wrap_angle(rth - theta)) < math.radians(0.2)
    assert abs(fix.z - cfg.markers.camera_height_m) < 0.02


def test_hidden_markers_are_not_drawn_and_too_few_give_no_fix(camera) -> None:
    localizer = MarkerLocalizer.from_config(camera.cfg, FIELD_MAP)
    camera.hide_markers(i for i in FIELD_MAP.ids if i not in (1, 6))
    try:
        fix = localizer.locate(camera.render(3.375, 4.5, math.pi / 2))
    finally:
        camera.hide_markers()
    assert not fix.ok
    assert fix.reason == "not enough markers: 2 seen [1, 6], need 3"
    assert localizer.locate(camera.render(3.375, 4.5, math.pi / 2)).ok
