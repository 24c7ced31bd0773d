"""robotd.client.messages and maps: what the monitor accepts, refuses, and draws."""

from __future__ import annotations

import copy
import json
import math
from typing import Any

import pytest

from robotd.client.messages import (
    BadMessageError,
    check_command,
    check_connect_endpoint,
    check_health,
    check_pose,
    check_reply,
    check_truth,
    decode_json,
    derive_command_endpoint,
)
from robotd.errors import ConfigError
from robotd.field import field_preset
from robotd.monitor.maps import MAP_PRESETS, ROOM_SIZE_M, map_for, marker_room_map, room_map
from robotd.net.schema import load_schema, pose_message, truth_message
from tests.browser.fake_robot import FakeRobot


def good_pose() -> dict[str, Any]:
    return pose_message(
        robot="robot1",
        seq=7,
        t=1.7e9,
        x=1.0,
        y=2.0,
        theta=0.5,
        vx=0.1,
        vy=0.0,
        omega=0.0,
        cov=[0.01, 0, 0, 0, 0.01, 0, 0, 0, 0.001],
        source="cnn",
        cell=20,
        cell_p=0.9,
    )


def test_a_contract_pose_passes_unchanged() -> None:
    msg = good_pose()
    assert check_pose(copy.deepcopy(msg)) == msg
    assert check_pose({**msg, "cell": None, "cell_p": None})["cell"] is None


@pytest.mark.parametrize(
    ("change", "names"),
    [
        ({"v": 2}, "v=2"),
        ({"robot": ""}, "robot"),
        ({"seq": -1}, "seq"),
        ({"seq": True}, "seq"),
        ({"x": "1.0"}, "'x'"),
        ({"theta": float("nan")}, "'theta'"),
        ({"cov": [0.0] * 8}, "cov"),
        ({"cov": [0.0] * 8 + [float("inf")]}, "cov[8]"),
        ({"source": None}, "source"),
        ({"cell": 1.5}, "cell"),
        ({"cell_p": "high"}, "cell_p"),
    ],
)
def test_a_bad_pose_is_refused_naming_the_field(change: dict[str, Any], names: str) -> None:
    with pytest.raises(BadMessageError, match=names.replace("[", r"\[").replace("]", r"\]")):
        check_pose({**good_pose(), **change})


def test_missing_pose_fields_are_named() -> None:
    msg = good_pose()
    del msg["omega"]
    with pytest.raises(BadMessageError, match="'omega'"):
        check_pose(msg)
    with pytest.raises(BadMessageError, match="JSON object"):
        check_pose([1, 2])


def test_decode_json_says_what_was_unreadable() -> None:
    assert decode_json(b'{"a": 1}', "pose") == {"a": 1}
    with pytest.raises(
        BadMessageError, match="pose payload is not UTF-8 JSON: invalid UTF-8 byte 0xff"
    ):
        decode_json(b"\xff{", "pose payload")
    with pytest.raises(BadMessageError, match="pose payload is nested too deeply"):
        decode_json(b"[" * 5000 + b"]" * 5000, "pose payload")


def test_health_keeps_its_body_and_turns_nan_into_null() -> None:
    raw = b'{"v": 1, "robot": "r", "components": {"imu": {"state": "ok", "rate": NaN}}}'
    msg = check_health(decode_json(raw, "health"))
    assert msg["components"]["imu"] == {"state": "ok", "rate": None}
    json.dumps(msg, allow_nan=False)  # the browser's JSON.parse can read it
    with pytest.raises(BadMessageError, match="version"):
        check_health({"robot": "r"})


def test_the_fake_robots_messages_follow_the_json_schema() -> None:
    jsonschema = pytest.importorskip("jsonschema")
    schema = load_schema()
    robot = FakeRobot()
    for defn, msg in (("pose", robot.pose()), ("health", robot.health())):
        validator = jsonschema.Draft202012Validator({**schema, "$ref": f"#/$defs/{defn}"})
        errors = [e.message for e in validator.iter_errors(msg)]
        assert errors == [], (defn, errors)
        check_pose(msg) if defn == "pose" else check_health(msg)


def test_replies() -> None:
    assert check_reply({"v": 1, "ok": True, "hz": 5.0}) == {"v": 1, "ok": True, "hz": 5.0}
    assert check_reply({"v": 1, "ok": False, "error": "no"})["error"] == "no"
    for bad in ({"ok": "yes"}, {"ok": False}, [True], {"v": 1}):
        with pytest.raises(BadMessageError):
            check_reply(bad)


def test_commands_outside_the_contract_never_leave_the_monitor() -> None:
    assert check_command({"cmd": "goto", "x": 1, "y": 2}) == {"cmd": "goto", "x": 1, "y": 2}
    with pytest.raises(BadMessageError, match="unknown command 'reboot'"):
        check_command({"cmd": "reboot"})
    with pytest.raises(BadMessageError, match="string 'cmd'"):
        check_command({"command": "start"})


def test_endpoints() -> None:
    assert check_connect_endpoint("tcp://robot1.local:5556") == ("robot1.local", 5556)
    assert check_connect_endpoint("tcp://[::1]:6000") == ("[::1]", 6000)
    assert derive_command_endpoint("tcp://10.0.0.7:5556") == "tcp://10.0.0.7:5557"
    for bad, why in (
        ("tcp://*:5556", "bind address"),
        ("udp://host:5556", "tcp://HOST:PORT"),
        ("tcp://host", "tcp://HOST:PORT"),
        ("tcp://host:0", "outside"),
    ):
        with pytest.raises(ConfigError, match=why):
            derive_command_endpoint(bad)


def test_field_map_carries_the_fields_markings_to_scale() -> None:
    for preset in ("krsbi", "msl"):
        geo = field_preset(preset)
        m = map_for(preset)
        assert m["kind"] == "field" and m["name"] == preset
        assert len(m["segments"]) == len(geo.segments)
        assert len(m["arcs"]) == len(geo.arcs)
        assert m["carpet"] == pytest.approx(list(geo.carpet))
        x0, y0, x1, y1 = m["bounds"]
        assert x0 <= geo.carpet[0] and y0 <= geo.carpet[1]
        assert x1 >= geo.carpet[2] and y1 >= geo.carpet[3]
        assert m["grid"] == {"cols": 9, "rows": 12, "cell_m": 0.75}
        json.dumps(m, allow_nan=False)


def test_room_map_is_the_reports_10_m_room_with_its_markers() -> None:
    m = room_map([{"id": 3, "x": 0.0, "y": 5.0, "z": 1.5}])
    assert m["bounds"] == [0.0, 0.0, ROOM_SIZE_M, ROOM_SIZE_M] == [0.0, 0.0, 10.0, 10.0]
    assert m["markers"] == [{"id": 3, "x": 0.0, "y": 5.0, "z": 1.5}]
    assert m["grid"] is None
    with pytest.raises(ValueError, match="numeric 'x'"):
        room_map([{"id": 1, "y": 2.0}])
    with pytest.raises(ValueError, match="non-finite"):
        room_map([{"id": 1, "x": math.inf, "y": 2.0}])
    with pytest.raises(ValueError, match="choose one of"):
        map_for("wembley")
    assert set(MAP_PRESETS) == {"krsbi", "msl", "room"}


def test_the_room_view_shows_the_installers_markers_on_the_walls() -> None:
    m = marker_room_map("")  # the shipped map of the report's room
    assert m["bounds"] == [0.0, 0.0, 10.0, 10.0]
    assert sorted(mk["id"] for mk in m["markers"]) == list(range(8))
    for mk in m["markers"]:
        on_wall = min(mk["x"], mk["y"], 10.0 - mk["x"], 10.0 - mk["y"]) < 1e-6
        assert on_wall, mk
        nx, ny = mk["normal"]
        # the normal points into the room
        assert 0.0 < mk["x"] + nx < 10.0 and 0.0 < mk["y"] + ny < 10.0
    with pytest.raises(ConfigError, match="cannot read"):
        marker_room_map("/nonexistent/markers.toml")


def test_a_huge_integer_or_an_unchecked_nan_cannot_break_the_stream() -> None:
    """A 400-digit integer in a number field raised OverflowError out of the checks (the
    stream task died); NaN in a field the contract does not name reached the page's
    encoder, which refuses it."""
    msg = good_pose()
    msg["x"] = 10**400
    with pytest.raises(BadMessageError, match="'x' is an integer beyond float range"):
        check_pose(msg)
    msg = good_pose()
    msg["cov"][4] = -(10**400)
    with pytest.raises(BadMessageError, match=r"cov\[4\] is an integer beyond float range"):
        check_pose(msg)
    msg = good_pose()
    msg["extra"] = float("nan")
    checked = check_pose(msg)
    assert checked["extra"] is None
    json.dumps(checked, allow_nan=False)


def test_a_daemons_truth_passes_and_a_bad_one_is_refused_by_name() -> None:
    msg = truth_message(robot="r1", seq=4, t=1.7e9, x=2.0, y=3.0, theta=0.5, source="sim")
    assert check_truth(json.loads(json.dumps(msg))) == msg
    with pytest.raises(BadMessageError, match="'source' must be one of sim, global_camera"):
        check_truth({**msg, "source": "cnn"})
    with pytest.raises(BadMessageError, match="'x'"):
        check_truth({**msg, "x": float("nan")})
    with pytest.raises(BadMessageError, match="'seq'"):
        check_truth({**msg, "seq": -1})
