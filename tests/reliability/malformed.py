"""Malformed commands, invalid by construction, in every class a peer could send.

Each generator breaks one rule of the command contract (robotd/net/messages.schema.json)
for certain, so no payload here may ever be accepted, and the classes are chosen from
what a fuzzer found or a careless client sends: any JSON value that is not an object, an
unknown or non-string ``cmd``, unknown fields, wrong types, huge or out-of-range numbers,
the NaN/Infinity tokens, truncated JSON, invalid UTF-8, deep nesting (2000 brackets fit in
the 4 KiB limit), oversize, a wrong version, a duplicate key whose last value is bad.

The validity of a generator's output is not checked against the parser under test (that
would hide its bugs): it follows from how the payload is built.
"""

from __future__ import annotations

import json
import random
from collections.abc import Callable
from typing import Any, Final

# Valid commands, compact (no trailing blank: every strict prefix is then invalid JSON).
VALID: Final[list[dict[str, Any]]] = [
    {"cmd": "status"},
    {"cmd": "start"},
    {"cmd": "stop"},
    {"cmd": "goto", "x": 1.0, "y": 2.0},
    {"cmd": "goto", "x": 1.0, "y": 2.0, "theta": 0.5},
    {"cmd": "velocity", "vx": 0.1, "vy": 0.0, "omega": 0.2},
    {"cmd": "velocity", "vx": 0.0, "vy": 0.0, "omega": 0.0, "timeout": 1.0},
    {"cmd": "set_heading_offset", "theta": 0.0},
    {"cmd": "set_pose", "x": 1.0, "y": 1.0, "theta": 0.0},
    {"cmd": "set_rate", "hz": 10.0},
]
COMMANDS: Final = ("status", "start", "stop", "goto", "velocity", "set_heading_offset",
                   "set_pose", "set_rate")  # fmt: skip
ARGS: Final = ("x", "y", "theta", "vx", "vy", "omega", "timeout", "hz")
MAX_COMMAND_BYTES: Final = 4096
# Bytes that never occur in UTF-8 (RFC 3629): one of them makes any byte string invalid.
NEVER_UTF8: Final = bytes([0xC0, 0xC1, *range(0xF5, 0x100)])
# Numbers outside every argument's range, or not finite, as JSON text.
BAD_NUMBERS: Final = ("1e999", "-1e999", "1e308", "-1e308", "123456789", "1" + "0" * 400,
                      "-" + "9" * 4000)  # fmt: skip
WRONG_TYPES: Final[list[Any]] = ["1", "", "north", True, False, [], [1.0], {}, {"x": 1},
                                  "\u0000", "\ud800"]  # fmt: skip


def _compact(value: Any) -> bytes:
    return json.dumps(value, separators=(",", ":")).encode()


def random_json(rng: random.Random, depth: int = 0) -> Any:
    """Any JSON value, nested at most 4 deep."""
    kind = rng.randrange(7 if depth < 4 else 5)
    if kind == 0:
        return None
    if kind == 1:
        return rng.random() < 0.5
    if kind == 2:
        return rng.choice([rng.randint(-(2**70), 2**70), rng.uniform(-1e6, 1e6), 0, -0.0])
    if kind == 3:
        return "".join(chr(rng.randrange(0x20, 0x3000)) for _ in range(rng.randrange(12)))
    if kind == 4:
        return rng.choice(WRONG_TYPES)
    if kind == 5:
        return [random_json(rng, depth + 1) for _ in range(rng.randrange(5))]
    keys = [rng.choice([*ARGS, "cmd", "v", "zz", ""]) for _ in range(rng.randrange(6))]
    return {k: random_json(rng, depth + 1) for k in keys}


def _not_an_object(rng: random.Random) -> bytes:
    value = random_json(rng)
    while isinstance(value, dict):
        value = random_json(rng)
    return _compact(value)


def _bad_cmd(rng: random.Random) -> bytes:
    obj = random_json(rng, depth=3)
    obj = obj if isinstance(obj, dict) else {}
    name = random_json(rng, depth=3)
    if isinstance(name, str) and name in COMMANDS:
        name = name.upper() + "!"
    if rng.random() < 0.2:
        obj.pop("cmd", None)  # no cmd at all
    else:
        obj["cmd"] = name
    return _compact(obj)


def _base(rng: random.Random, with_args: bool = False) -> dict[str, Any]:
    choices = [c for c in VALID if len(c) > 1] if with_args else VALID
    return dict(rng.choice(choices))


def _unknown_field(rng: random.Random) -> bytes:
    obj = _base(rng)
    key = rng.choice(["zz", "X", "speed", "cmd2", "", "\u00e9", *[a + "_" for a in ARGS]])
    obj[key] = random_json(rng, depth=2)
    return _compact(obj)


def _wrong_type(rng: random.Random) -> bytes:
    obj = _base(rng, with_args=True)
    key = rng.choice([k for k in obj if k != "cmd"])
    obj[key] = rng.choice(WRONG_TYPES)
    return _compact(obj)


def _bad_number(rng: random.Random) -> bytes:
    obj = _base(rng, with_args=True)
    key = rng.choice([k for k in obj if k != "cmd"])
    marker = "__NUMBER__"
    obj[key] = marker
    return _compact(obj).replace(f'"{marker}"'.encode(), rng.choice(BAD_NUMBERS).encode())


def _nonfinite_token(rng: random.Random) -> bytes:
    obj = _base(rng, with_args=True)
    key = rng.choice([k for k in obj if k != "cmd"])
    obj[key] = "__TOKEN__"
    token = rng.choice(["NaN", "Infinity", "-Infinity", "nan", "inf"])
    return _compact(obj).replace(b'"__TOKEN__"', token.encode())


def _truncated(rng: random.Random) -> bytes:
    raw = _compact(_base(rng))
    return raw[: rng.randrange(0, len(raw))]


def _invalid_utf8(rng: random.Random) -> bytes:
    raw = bytearray(_compact(_base(rng)))
    raw.insert(rng.randrange(len(raw) + 1), rng.choice(NEVER_UTF8))
    return bytes(raw)


def _deep(rng: random.Random) -> bytes:
    depth = rng.choice([5, 6, 33, 100, 999, 1001, 1500, 2000, rng.randrange(5, 2040)])
    opening, closing = rng.choice([(b"[", b"]"), (b'{"a":', b"}")])
    if opening == b"[" and rng.random() < 0.5:
        return opening * depth + closing * depth  # a bare nest
    depth = min(depth, (MAX_COMMAND_BYTES - 40) // (len(opening) + 1))
    inner = opening * depth + b"1" + closing * depth
    return b'{"cmd":"goto","x":' + inner + b',"y":1}'


def _oversize(rng: random.Random) -> bytes:
    pad = "x" * rng.randrange(MAX_COMMAND_BYTES, 3 * MAX_COMMAND_BYTES)
    return _compact({**_base(rng), "pad": pad})


def _wrong_version(rng: random.Random) -> bytes:
    return _compact({**_base(rng), "v": rng.choice([0, 2, "1", 1.0, None, [1], -1])})


def _duplicate_key(rng: random.Random) -> bytes:
    obj = _base(rng, with_args=True)
    key = rng.choice([k for k in obj if k != "cmd"])
    raw = _compact(obj)
    return raw[:-1] + b',"' + key.encode() + b'":"again"}'


CLASSES: Final[dict[str, Callable[[random.Random], bytes]]] = {
    "not an object": _not_an_object,
    "unknown or non-string cmd": _bad_cmd,
    "unknown field": _unknown_field,
    "wrong type": _wrong_type,
    "huge or out-of-range number": _bad_number,
    "NaN/Infinity text": _nonfinite_token,
    "truncated JSON": _truncated,
    "invalid UTF-8": _invalid_utf8,
    "deep nesting": _deep,
    "oversize": _oversize,
    "wrong version": _wrong_version,
    "duplicate key, bad last value": _duplicate_key,
}


def malformed_commands(rng: random.Random, n: int) -> list[tuple[str, bytes]]:
    """``n`` (class, payload) pairs, the classes in turn, each payload invalid."""
    names = list(CLASSES)
    return [(names[i % len(names)], CLASSES[names[i % len(names)]](rng)) for i in range(n)]
