"""The message contract: the JSON Schema file, the builders and the command validator agree."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robotd.config import load_config
from robotd.errors import CommandError
from robotd.net.schema import (
    MAX_COMMAND_BYTES,
    CommandLimits,
    command_table,
    encode,
    error_reply,
    load_schema,
    ok_reply,
    parse_command,
    pose_message,
    truth_message,
)

jsonschema = pytest.importorskip("jsonschema", reason="pip install jsonschema (dev extra)")


def _validator(definition: str) -> jsonschema.Draft202012Validator:
    schema = load_schema()
    sub = {"$ref": f"#/$defs/{definition}", "$defs": schema["$defs"]}
    return jsonschema.Draft202012Validator(sub)


def _pose(**over: object) -> dict[str, object]:
    base = dict(
        robot="r1", seq=3, t=1.7e9, x=1.0, y=2.0, theta=0.5, vx=0.1, vy=0.0, omega=0.2,
        cov=[0.01, 0, 0, 0, 0.01, 0, 0, 0, 0.001], source="odometry", cell=None, cell_p=None,
    )  # fmt: skip
    base.update(over)
    return pose_message(**base)  # type: ignore[arg-type]


def test_schema_file_is_a_valid_json_schema() -> None:
    jsonschema.Draft202012Validator.check_schema(load_schema())


def test_pose_message_has_exactly_the_contract_fields() -> None:
    msg = _pose(cell=40, cell_p=0.9)
    assert list(msg) == [
        "v", "robot", "seq", "t", "x", "y", "theta", "vx", "vy", "omega", "cov",
        "source", "cell", "cell_p",
    ]  # fmt: skip
    assert msg["v"] == 1
    _validator("pose").validate(json.loads(encode(msg)))


def test_truth_message_is_marked_with_its_source_and_validates() -> None:
    msg = truth_message(robot="r1", seq=3, t=1.5e9, x=1.0, y=2.0, theta=4.0, source="sim")
    assert list(msg) == ["v", "robot", "seq", "t", "x", "y", "theta", "source"]
    assert msg["theta"] == pytest.approx(4.0 - 2 * math.pi)  # wrapped to (-pi, pi]
    v = _validator("truth")
    v.validate(json.loads(encode(msg)))
    assert not v.is_valid({**msg, "source": "cnn"})  # only the world or a global camera
    assert not v.is_valid({**msg, "cov": [0.0] * 9})  # a truth has no covariance
    with pytest.raises(ValueError, match="truth source"):
        truth_message(robot="r1", seq=0, t=0.0, x=0, y=0, theta=0, source="guess")


def test_pose_schema_rejects_an_extra_or_a_short_cov() -> None:
    v = _validator("pose")
    msg = json.loads(encode(_pose()))
    assert v.is_valid(msg)
    assert not v.is_valid({**msg, "extra": 1})
    assert not v.is_valid({**msg, "cov": [0.0] * 8})
    assert not v.is_valid({**msg, "v": 2})


def test_pose_message_refuses_a_wrong_cov_length() -> None:
    with pytest.raises(ValueError, match="9 entries"):
        _pose(cov=[0.0] * 4)


def test_encode_refuses_nan() -> None:
    with pytest.raises(ValueError):
        encode({"x": math.nan})


def test_replies_validate() -> None:
    v = _validator("reply")
    v.validate(ok_reply(state="idle"))
    v.validate(error_reply("bad"))
    assert not v.is_valid({"v": 1, "ok": False})


@pytest.mark.parametrize(
    "raw",
    [
        b'{"cmd": "status"}',
        b'{"cmd": "start", "v": 1}',
        b'{"cmd": "goto", "x": 1.0, "y": 2}',
        b'{"cmd": "goto", "x": 1.0, "y": 2, "theta": -3.0}',
        b'{"cmd": "velocity", "vx": 0.5, "vy": -0.5, "omega": 1, "timeout": 0.3}',
        b'{"cmd": "set_heading_offset"}',
        b'{"cmd": "set_pose", "x": 0, "y": 0, "theta": 1.5707963}',
        b'{"cmd": "set_rate", "hz": 10}',
    ],
)
def test_good_commands_parse_and_validate(raw: bytes) -> None:
    cmd = parse_command(raw, CommandLimits())
    obj = json.loads(raw)
    assert cmd.name == obj["cmd"]
    assert all(isinstance(v, float) for v in cmd.args.values())
    _validator("command").validate(obj)


@pytest.mark.parametrize(
    ("raw", "needle"),
    [
        (b"not json", "not UTF-8 JSON"),
        (b"\xff\xfe", "not UTF-8 JSON"),
        (b"[1, 2]", "JSON object"),
        (b'{"x": 1}', 'missing "cmd"'),
        (b'{"cmd": 5}', 'missing "cmd"'),
        (b'{"cmd": "fly"}', "unknown cmd 'fly'"),
        (b'{"cmd": "status", "v": 2}', "version"),
        (b'{"cmd": "status", "extra": 1}', "unknown argument(s) extra"),
        (b'{"cmd": "goto", "x": 1}', "missing y"),
        (b'{"cmd": "goto", "x": "1", "y": 1}', "x must be a number"),
        (b'{"cmd": "goto", "x": true, "y": 1}', "x must be a number"),
        (b'{"cmd": "goto", "x": 100, "y": 1}', "out of range"),
        (b'{"cmd": "goto", "x": NaN, "y": 1}', "not UTF-8 JSON"),
        (b'{"cmd": "goto", "x": 1e400, "y": 1}', "finite"),
        (b'{"cmd": "goto", "x": 1' + b"0" * 500 + b', "y": 1}', "out of range"),
        (b'{"cmd": "velocity", "vx": 9, "vy": 0, "omega": 0}', "vx = 9 m/s is out of range"),
        (b'{"cmd": "velocity", "vx": 0, "vy": 0, "omega": 0, "timeout": 0}', "timeout"),
        (b'{"cmd": "set_rate", "hz": 0}', "out of range"),
        (b'{"cmd": "set_rate", "hz": [10]}', "hz must be a number"),
        (b'{"cmd": "set_pose", "x": 1, "y": 1, "theta": 4}', "theta = 4 rad"),
        # Nesting: 2000 brackets fit in the 4 KiB limit and once escaped the parser as
        # RecursionError, which ended the commands task.
        (b"[" * 2000 + b"]" * 2000, "nested too deeply"),
        (b'{"cmd": "status", "x": ' + b"[" * 1500 + b"]" * 1500 + b"}", "nested too deeply"),
        (b'{"cmd": "goto", "x": [[[[1]]]], "y": 1}', "nested 5 levels deep; the limit is 4"),
        (b'{"cmd": "goto", "x": 1' + b"1" * 4050 + b', "y": 1}', "x is far out of range"),
        (b'{"cmd": "goto", "x": -Infinity, "y": 1}', "-Infinity is not a JSON number"),
        (b'{"cmd": "st\xe9tus"}', "invalid UTF-8 byte 0xe9 at offset 11"),
        (b'{"cmd": "goto", "x": 1, "y": 1', "not UTF-8 JSON"),
    ],
)
def test_bad_commands_are_refused_with_a_reason(raw: bytes, needle: str) -> None:
    with pytest.raises(CommandError) as info:
        parse_command(raw, CommandLimits())
    assert needle in str(info.value)


def test_oversize_command_is_refused_before_parsing() -> None:
    raw = b'{"cmd": "status", "pad": "' + b"x" * MAX_COMMAND_BYTES + b'"}'
    with pytest.raises(CommandError, match="limit is 4096"):
        parse_command(raw, CommandLimits())


def test_default_limits_are_the_default_configs() -> None:
    assert CommandLimits.from_config(load_config(env={})) == CommandLimits()


def test_limits_follow_the_config() -> None:
    cfg = load_config(env={}, overrides=["field.preset=msl", "control.max_speed_m_s=1.0"])
    limits = CommandLimits.from_config(cfg)
    parse_command(b'{"cmd": "goto", "x": 12.5, "y": 18.5}', limits)
    with pytest.raises(CommandError, match=r"vx = 1\.5"):
        parse_command(b'{"cmd": "velocity", "vx": 1.5, "vy": 0, "omega": 0}', limits)


def test_schema_file_commands_match_the_table() -> None:
    """The file documents exactly the fields, requiredness and default bounds we enforce."""
    defs = load_schema()["$defs"]
    table = command_table(CommandLimits())
    listed = {ref["$ref"].rsplit("_", 1)[0] for ref in defs["command"]["oneOf"]}
    assert len(defs["command"]["oneOf"]) == len(table) and listed
    for name, spec in table.items():
        d = defs[f"cmd_{name}"]
        assert d["properties"]["cmd"] == {"const": name}
        assert set(d["properties"]) == {"cmd", "v", *spec}, name
        assert set(d["required"]) == {"cmd"} | {k for k, n in spec.items() if n.required}, name
        assert d["additionalProperties"] is False
        for key, num in spec.items():
            prop = d["properties"][key]
            assert prop["minimum"] == pytest.approx(num.min), (name, key)
            assert prop["maximum"] == pytest.approx(num.max), (name, key)


_json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3)
    ),
    max_leaves=8,
)


@settings(max_examples=300, deadline=None)
@given(
    name=st.sampled_from([*command_table(CommandLimits()), "bogus"]),
    args=st.dictionaries(
        st.sampled_from(["x", "y", "theta", "vx", "vy", "omega", "timeout", "hz", "other"]),
        _json_values,
        max_size=5,
    ),
)
def test_validator_accepts_exactly_what_the_schema_accepts(name: str, args: dict) -> None:
    """Property: for any object, our validator and the JSON Schema give the same verdict."""
    obj = {"cmd": name, **args}
    raw = json.dumps(obj).encode()
    if len(raw) > MAX_COMMAND_BYTES:
        return
    schema_ok = _validator("command").is_valid(obj)
    try:
        parse_command(raw, CommandLimits())
        ours_ok = True
    except CommandError:
        ours_ok = False
    assert ours_ok == schema_ok, obj
