"""The pipeline's inputs as the match log holds them: one JSON record per call into
:class:`robotd.daemon.pipeline.Pipeline`, enough to make the same calls again.

A record is ``{"t_ns": ..., "call": NAME, "args": {...}}`` plus, for the calls that return
an estimate, ``"pose": [x, y, theta]`` (m, m, rad), what the live filter answered, and
``"reads": [...]``, the clock's answers to the call itself (the feed's "now"), in order.
``t_ns`` is the pipeline clock's "now" when the call was made (its arrival), the time
every other field is on (the daemon's monotonic scale, capture times included).

The arguments are numbers, lists and the pipeline's own measurement types, written as
``{"type": NAME, ...fields}`` and arrays as ``{"b64": RAW_BYTES, "dtype": "<f4", "shape":
[...]}``; Python's float text and the raw bytes round-trip exactly, so a replay sees the
very numbers the live pipeline saw. A ``pipeline`` message holds the calls made since the
previous one, ``{"calls": [record, ...]}``: the daemon writes them out before each
message it publishes, so the log's order of calls and published messages is the live one. Reading is strict: an unknown call, type or field is a
:class:`~robotd.matchlog.reader.LogReadError` naming it.
"""

from __future__ import annotations

import base64
import binascii
import dataclasses
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np

from robotd import __version__
from robotd.config import Config, dump_toml
from robotd.matchlog.channels import SCHEMA_PREFIX
from robotd.matchlog.reader import LogReadError
from robotd.matchlog.writer import Channel
from robotd.sensors.imu.accel import PlanarAccel
from robotd.sensors.imu.source import GyroSample
from robotd.vision.cnn import CnnResult
from robotd.vision.compass import CompassReading
from robotd.vision.linefit import LineFix

PIPELINE_TOPIC: Final = "pipeline"
CONFIG_TOPIC: Final = "config"

# The calls a replay makes again, with the arguments each takes (positional order).
CALLS: Final[dict[str, tuple[str, ...]]] = {
    "gyro": ("sample",),
    "gyro_seen": ("t_ns",),
    "mcu_seen": ("t_ns",),
    "odometry_message": ("mcu_time_us", "ticks", "t_end_ns", "received_ns", "ticks_per_rev"),
    "odometry_reset": (),
    "plan_frame": ("t_ns",),
    "vision_result": ("t_ns", "result", "reading"),
    "line_fix": ("t_ns", "fix"),
    "pose_fix": ("t_ns", "x", "y", "theta", "cov", "source"),
    "set_pose": ("t_ns", "x", "y", "theta"),
    "heading_button": ("t_ns", "theta"),
    "estimate_at": ("t_ns",),
}
_TYPES: Final[dict[str, type]] = {
    cls.__name__: cls for cls in (GyroSample, PlanarAccel, CnnResult, CompassReading, LineFix)
}

RECORD_SCHEMA: Final = {
    "type": "object",
    "description": "one call into the daemon's pipeline, with its arguments (robotd.daemon.call_log)",
    "required": ["t_ns", "call", "args"],
    "properties": {
        "t_ns": {"type": "integer", "description": "the pipeline clock's now at the call, ns"},
        "call": {"type": "string", "enum": sorted(CALLS)},
        "args": {"type": "object"},
        "pose": {
            "type": "array",
            "items": {"type": "number"},
            "description": "x m, y m, theta rad",
        },
    },
}
CALL_SCHEMA: Final = {
    "type": "object",
    "description": "the calls into the daemon's pipeline since the previous message, in order",
    "required": ["calls"],
    "properties": {"calls": {"type": "array", "items": RECORD_SCHEMA}},
}
CONFIG_SCHEMA: Final = {
    "type": "object",
    "description": "the daemon's effective configuration and model at the start of the log",
    "required": ["toml"],
    "properties": {
        "toml": {"type": "string", "description": "the effective configuration (robotd config)"},
        "model_sha256": {"type": ["string", "null"], "description": "the CNN file's SHA-256"},
        "version": {"type": "string", "description": "robotd's version"},
    },
}


@dataclass(frozen=True)
class LoggedCall:
    """One decoded record: the call, its clock time (ns), its arguments, the live answer."""

    t_ns: int
    call: str
    args: tuple[Any, ...]
    pose: tuple[float, float, float] | None = None
    reads: tuple[int, ...] = ()  # the clock's answers to the call, after t_ns


def _to_json(value: Any) -> Any:
    if isinstance(value, np.ndarray):  # raw little-endian bytes: exact, and 4x shorter
        raw = np.ascontiguousarray(value, dtype=value.dtype.newbyteorder("<")).tobytes()
        return {"b64": base64.b64encode(raw).decode(), "dtype": value.dtype.newbyteorder("<").str,
                "shape": list(value.shape)}  # fmt: skip
    if isinstance(value, np.generic):
        return value.item()
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        if type(value).__name__ not in _TYPES:
            raise TypeError(f"no log form for {type(value).__name__}")
        out = {"type": type(value).__name__}
        for f in dataclasses.fields(value):
            out[f.name] = _to_json(getattr(value, f.name))
        return out
    if isinstance(value, (tuple, list)):
        return [_to_json(v) for v in value]
    return value


def encode_call(
    t_ns: int,
    call: str,
    args: tuple[Any, ...],
    pose: tuple[float, float, float] | None = None,
    *,
    reads: list[int] | None = None,
) -> bytes:
    """The record of ``call`` with positional ``args`` at clock time ``t_ns``; ``reads``:
    the clock's answers to the call itself, in order."""
    names = CALLS[call]
    if len(args) != len(names):
        raise TypeError(f"{call} takes {len(names)} arguments, got {len(args)}")
    rec: dict[str, Any] = {
        "t_ns": int(t_ns),
        "call": call,
        "args": {n: _to_json(a) for n, a in zip(names, args, strict=True)},
    }
    if pose is not None:
        rec["pose"] = [float(v) for v in pose]
    if reads:
        rec["reads"] = [int(r) for r in reads]
    return json.dumps(rec, separators=(",", ":")).encode()


def _from_json(value: Any, where: str) -> Any:
    if isinstance(value, list):
        return [_from_json(v, where) for v in value]
    if not isinstance(value, dict):
        return value
    if "b64" in value:
        try:
            raw = base64.b64decode(value["b64"], validate=True)
            dtype = np.dtype(value["dtype"])
            if dtype.kind not in "fiub":
                raise ValueError(f"dtype {dtype} is not a number type")
            return np.frombuffer(raw, dtype=dtype).reshape(value["shape"]).copy()
        except (KeyError, TypeError, ValueError, binascii.Error) as err:
            raise LogReadError(f"{where}: a malformed array ({err})") from None
    name = value.get("type")
    cls = _TYPES.get(name) if isinstance(name, str) else None
    if cls is None:
        raise LogReadError(f"{where}: unknown value type {name!r} (a log of another version?)")
    fields = {f.name for f in dataclasses.fields(cls)}
    given = {k: _from_json(v, where) for k, v in value.items() if k != "type"}
    if set(given) != fields:
        raise LogReadError(
            f"{where}: {name} has fields {sorted(given)}, this version's has {sorted(fields)}"
        )
    if cls is LineFix:
        given["xy"] = tuple(given["xy"])
    return cls(**given)


def encode_batch(records: list[bytes]) -> bytes:
    """One ``pipeline`` message holding ``records`` (:func:`encode_call`'s), in order."""
    return b'{"calls":[' + b",".join(records) + b"]}"


def decode_batch(data: bytes, where: str) -> list[LoggedCall]:
    """The calls of one ``pipeline`` message, in order (LogReadError naming ``where``)."""
    try:
        msg = json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as err:
        raise LogReadError(f"{where}: a pipeline message that is not JSON ({err})") from None
    calls = msg.get("calls") if isinstance(msg, dict) else None
    if not isinstance(calls, list):
        raise LogReadError(f"{where}: a pipeline message without its list of calls")
    return [decode_call(rec, f"{where}, call {i}") for i, rec in enumerate(calls)]


def decode_call(data: bytes | dict[str, Any], where: str) -> LoggedCall:
    """The call recorded in ``data`` (a record's bytes or its parsed object); ``where``
    names it in errors (file and offset)."""
    rec: Any = data
    if isinstance(data, bytes):
        try:
            rec = json.loads(data)
        except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as err:
            raise LogReadError(f"{where}: a pipeline record that is not JSON ({err})") from None
    if not isinstance(rec, dict):
        raise LogReadError(f"{where}: a pipeline record that is not an object")
    call, args, t_ns = rec.get("call"), rec.get("args"), rec.get("t_ns")
    if call not in CALLS:
        raise LogReadError(f"{where}: unknown pipeline call {call!r} (a log of another version?)")
    if not isinstance(args, dict) or set(args) != set(CALLS[call]) or not isinstance(t_ns, int):
        raise LogReadError(
            f"{where}: {call} needs t_ns and the arguments {list(CALLS[call])}, got {rec}"[:300]
        )
    values = tuple(_from_json(args[n], where) for n in CALLS[call])
    if call == "odometry_message":  # ticks are a tuple in the pipeline
        values = (values[0], tuple(values[1]), *values[2:])
    pose = rec.get("pose")
    if pose is not None:
        if not (isinstance(pose, list) and len(pose) == 3):
            raise LogReadError(f"{where}: {call}'s pose must be [x, y, theta]")
        pose = (float(pose[0]), float(pose[1]), float(pose[2]))
    reads = rec.get("reads", [])
    if not (isinstance(reads, list) and all(isinstance(r, int) for r in reads)):
        raise LogReadError(f"{where}: {call}'s clock reads must be a list of integers")
    return LoggedCall(t_ns, call, values, pose, tuple(reads))


def config_record(cfg: Config) -> bytes:
    """The ``config`` record: the effective configuration as TOML, the model's SHA-256."""
    model = Path(cfg.vision.model) if cfg.vision.model else None
    digest = None
    if model is not None and model.is_file():
        digest = hashlib.sha256(model.read_bytes()).hexdigest()
    return json.dumps(
        {"toml": dump_toml(cfg), "model_sha256": digest, "version": __version__}
    ).encode()


def logged_config_toml(data: bytes, where: str) -> str:
    """The configuration TOML a ``config`` record holds (LogReadError naming ``where``)."""
    try:
        toml = json.loads(data)["toml"]
    except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as err:
        raise LogReadError(f"{where}: a config record without its TOML ({err})") from None
    if not isinstance(toml, str):
        raise LogReadError(f"{where}: the config record's toml is not text")
    return toml


def pipeline_channels() -> list[Channel]:
    """The match log's channels for the pipeline's calls and the config record."""
    return [
        Channel(PIPELINE_TOPIC, SCHEMA_PREFIX + PIPELINE_TOPIC, "jsonschema",
                json.dumps(CALL_SCHEMA).encode()),
        Channel(CONFIG_TOPIC, SCHEMA_PREFIX + CONFIG_TOPIC, "jsonschema",
                json.dumps(CONFIG_SCHEMA).encode()),
    ]  # fmt: skip
