"""The marker-map file: the shipped room, corner order, and every validation message."""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from robotd.errors import ConfigError
from robotd.markers.map import load_marker_map, parse_marker_map

GOOD: dict[str, Any] = {
    "format": 1,
    "name": "t",
    "dictionary": "DICT_4X4_50",
    "room": {"size_x_m": 10.0, "size_y_m": 10.0, "height_m": 6.0},
    "markers": [
        {"id": 3, "center_m": [3.0, 0.0, 4.0], "normal": [0, 2, 0], "size_m": 0.6},
        {"id": 4, "center_m": [10.0, 5.0, 4.0], "normal": [-1, 0, 0], "size_m": 0.6},
    ],
}


def _with(**changes: Any) -> dict[str, Any]:
    data = copy.deepcopy(GOOD)
    for key, value in changes.items():
        if key.startswith("m0_"):
            data["markers"][0][key[3:]] = value
        else:
            data[key] = value
    return data


def test_shipped_room_is_the_reports() -> None:
    m = load_marker_map()
    assert len(m) == 8 and m.dictionary == "DICT_4X4_50"
    assert m.room is not None and (m.room.size_x_m, m.room.size_y_m) == (10.0, 10.0)
    for marker in m.markers:  # two per wall, each on its wall, facing into the room
        c = marker.center
        on_wall = min(c[0], 10 - c[0], c[1], 10 - c[1])
        assert on_wall == pytest.approx(0.0)
        assert np.linalg.norm(c[:2] + marker.normal[:2] - 5.0) < np.linalg.norm(c[:2] - 5.0)


def test_corner_order_as_seen_from_in_front() -> None:
    m = parse_marker_map(GOOD)
    marker = m.get(3)
    assert marker is not None
    tl, tr, br, bl = marker.corners()
    # viewer at y > 0 looking south (-y): their right is west (-x), so TL has the larger x
    assert tl[0] > tr[0] and tl[2] > bl[2] and br[0] < bl[0]
    assert np.linalg.norm(tr - tl) == pytest.approx(0.6)
    assert np.allclose(marker.normal, [0, 1, 0])  # normalised
    assert np.allclose(marker.corners().mean(axis=0), marker.center)


@pytest.mark.parametrize(
    ("data", "match"),
    [
        (_with(format=2), "format = 1"),
        (_with(dictionary="DICT_4X4_51"), "not an OpenCV dictionary"),
        (_with(m0_id=50), r"0\.\.49"),
        (_with(m0_id=4), "already used"),
        (_with(m0_normal=[0, 0, 0]), "must not be zero"),
        (_with(m0_up=[0, 1, 0.05]), "from the normal"),
        (_with(m0_size_m=60), "must be > 0"),
        (_with(m0_center_m=[3.0, 0.0]), "three finite numbers"),
        (_with(m0_center_m=[3.0, -1.0, 4.0]), "outside the room"),
        (_with(m0_sise_m=1.0), "did you mean 'size_m'"),
        (_with(markers=[]), "no \\[\\[markers\\]\\]"),
        (_with(colour="red"), "unknown key 'colour'"),
    ],
)
def test_validation_messages(data: dict[str, Any], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        parse_marker_map(data, "room.toml")


def test_file_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_marker_map(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("format = [\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_marker_map(bad)


def test_marker_without_room_is_fine_and_up_is_made_in_plane() -> None:
    data = _with(m0_up=[0.0, 0.3, 1.0])
    del data["room"]
    marker = parse_marker_map(data).get(3)
    assert marker is not None
    assert abs(float(marker.up @ marker.normal)) < 1e-12


# Inputs of the fuzz target "marker_map" (tests/fuzz) that escaped as another exception
# type (the test id names it) before.
@pytest.mark.parametrize(
    ("text", "match"),
    [
        pytest.param(b'format = 1\nname = "\xff"\n', "not UTF-8 text", id="UnicodeDecodeError"),
        pytest.param(
            b"format = 1\nmarkers = " + b"[" * 600 + b"]" * 600,
            "nested too deeply",
            id="RecursionError",
        ),
        pytest.param(b"format = " + b"1" * 4400, "not valid TOML", id="ValueError-digits"),
    ],
)
def test_undecodable_map_files_are_config_errors(tmp_path: Path, text: bytes, match: str) -> None:
    f = tmp_path / "map.toml"
    f.write_bytes(text)
    with pytest.raises(ConfigError, match=match) as info:
        load_marker_map(f)
    assert str(f) in str(info.value)


@pytest.mark.parametrize(
    "changes",
    [
        pytest.param({"m0_center_m": [10**400, 0, 4]}, id="OverflowError-vector"),
        pytest.param({"m0_size_m": 10**400}, id="OverflowError-number"),
        pytest.param({"m0_center_m": [math.nan, 0.0, math.inf]}, id="nan"),
    ],
)
def test_huge_integers_and_nan_are_refused_by_name(changes: dict[str, Any]) -> None:
    with pytest.raises(ConfigError, match="finite number"):
        parse_marker_map(_with(**changes), "room.toml")


def test_normals_of_huge_or_tiny_components_are_unit_vectors() -> None:
    # 1e308 overflowed the norm: the marker got a zero normal, silently.
    for normal in ([1e308, 1e308, 0.0], [1e-200, 1e-200, 0.0]):
        marker = parse_marker_map(_with(m0_normal=normal)).get(3)
        assert marker is not None
        assert np.allclose(marker.normal, [2**-0.5, 2**-0.5, 0.0])
        assert abs(float(marker.up @ marker.normal)) < 1e-12
