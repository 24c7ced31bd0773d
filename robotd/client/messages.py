"""Check a robot's messages (robotd/net/messages.schema.json) before base-station code uses them.

Nothing received over the network is trusted: a message that breaks the contract is
refused with a BadMessageError naming the field (the monitor counts it and shows it to
the operator: never dropped in silence, never drawn half-right).
"""

from __future__ import annotations

import math
import re
from typing import Any, Final

from robotd import untrusted_json
from robotd.errors import ConfigError, RobotdError

SCHEMA_VERSION: Final = 1
POSE_TOPIC: Final = b"pose"
HEALTH_TOPIC: Final = b"health"
TRUTH_TOPIC: Final = b"truth"  # where the robot really is (simulator or global camera)
TRUTH_SOURCES: Final = ("sim", "global_camera")
# The commands the page may send (the schema's commands); anything else is refused here,
# before it reaches a robot.
ALLOWED_COMMANDS: Final = frozenset(
    {"status", "start", "stop", "goto", "velocity", "set_heading_offset", "set_pose", "set_rate"}
)

_POSE_FLOATS: Final = ("t", "x", "y", "theta", "vx", "vy", "omega")
_ENDPOINT_RE: Final = re.compile(r"^tcp://(?P<host>\[[0-9a-fA-F:.]+\]|[^:/\s]+):(?P<port>\d+)$")


class BadMessageError(RobotdError):
    """A pose, health or reply message does not follow the contract (messages.schema.json)."""


def _finite(value: Any, what: str) -> float:
    """``value`` as a finite float; BadMessageError naming ``what`` otherwise."""
    try:
        return untrusted_json.finite_number(value)
    except untrusted_json.UntrustedJsonError as err:
        raise BadMessageError(f"{what} {err}") from None


def _number(msg: dict[str, Any], key: str, *, nullable: bool = False) -> float | None:
    value = msg.get(key)
    if value is None and nullable and key in msg:
        return None
    return _finite(value, f"field {key!r}")


def _header(msg: Any, topic: str) -> dict[str, Any]:
    if not isinstance(msg, dict):
        raise BadMessageError(f"{topic} payload must be a JSON object, got {type(msg).__name__}")
    if msg.get("v") != SCHEMA_VERSION:
        raise BadMessageError(
            f"{topic} message has schema version v={msg.get('v')!r:.20}; this monitor reads "
            f"v={SCHEMA_VERSION} (update robotd on the base station or the robot)"
        )
    if not isinstance(msg.get("robot"), str) or not msg["robot"]:
        raise BadMessageError(f"{topic} message needs a non-empty string 'robot'")
    return msg


def decode_json(payload: bytes | str, what: str) -> Any:
    """The JSON value in a UTF-8 ``payload``; BadMessageError naming ``what`` otherwise."""
    try:
        # NaN is not JSON, but another robotd version may send it: check_health turns it
        # into null, check_pose refuses it by name.
        return untrusted_json.loads(payload, what=what, allow_nonfinite=True)
    except untrusted_json.UntrustedJsonError as err:
        raise BadMessageError(str(err)) from None


def check_pose(msg: Any) -> dict[str, Any]:
    """Validate a ``pose`` message and return it (any NaN or infinity in a field the
    contract does not name as null); BadMessageError names the first bad field.

    Units: x, y in m (frame F), theta in rad, vx, vy in m/s, omega in rad/s, t in unix s,
    cov the 3x3 covariance of (x, y, theta) row-major (m², m·rad, rad²).
    """
    msg = _header(msg, "pose")
    seq = msg.get("seq")
    if isinstance(seq, bool) or not isinstance(seq, int) or seq < 0:
        raise BadMessageError(f"field 'seq' must be a non-negative integer, got {seq!r:.40}")
    for key in _POSE_FLOATS:
        _number(msg, key)
    cov = msg.get("cov")
    if not isinstance(cov, list) or len(cov) != 9:
        raise BadMessageError(f"field 'cov' must be a list of 9 numbers, got {cov!r:.80}")
    for i, c in enumerate(cov):
        _finite(c, f"cov[{i}]")
    if not isinstance(msg.get("source"), str):
        raise BadMessageError(f"field 'source' must be a string, got {msg.get('source')!r:.40}")
    cell = msg.get("cell")
    if cell is not None and (isinstance(cell, bool) or not isinstance(cell, int)):
        raise BadMessageError(f"field 'cell' must be an integer or null, got {cell!r:.40}")
    if "cell_p" in msg:
        _number(msg, "cell_p", nullable=True)
    # Fields the contract does not name are passed on to the page, which cannot read NaN.
    checked: dict[str, Any] = _finite_or_null(msg)
    return checked


def check_truth(msg: Any) -> dict[str, Any]:
    """Validate a ``truth`` message (x, y m, theta rad, t unix s; ``source`` sim or
    global_camera) and return it; BadMessageError names the first bad field."""
    msg = _header(msg, "truth")
    seq = msg.get("seq")
    if isinstance(seq, bool) or not isinstance(seq, int) or seq < 0:
        raise BadMessageError(f"field 'seq' must be a non-negative integer, got {seq!r:.40}")
    for key in ("t", "x", "y", "theta"):
        _number(msg, key)
    if msg.get("source") not in TRUTH_SOURCES:
        raise BadMessageError(
            f"field 'source' must be one of {', '.join(TRUTH_SOURCES)}, got {msg.get('source')!r:.40}"
        )
    checked: dict[str, Any] = _finite_or_null(msg)
    return checked


def check_health(msg: Any) -> dict[str, Any]:
    """Validate a ``health`` message's header (v, robot); return it with NaN/inf as null.

    The body (each component's state, rates, latencies, faults) is the daemon's to
    extend; the page shows whatever components it finds.
    """
    return _finite_or_null(_header(msg, "health"))


def _finite_or_null(value: Any) -> Any:
    # Python's json reads NaN and Infinity; the browser's JSON.parse does not.
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): _finite_or_null(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite_or_null(v) for v in value]
    return value


def check_reply(reply: Any) -> dict[str, Any]:
    """A command reply must be ``{"ok": true, ...}`` or ``{"ok": false, "error": str}``."""
    if not isinstance(reply, dict) or not isinstance(reply.get("ok"), bool):
        raise BadMessageError(f"reply must be a JSON object with a boolean 'ok', got {reply!r:.80}")
    if not reply["ok"] and not isinstance(reply.get("error"), str):
        raise BadMessageError(f"an error reply must carry a string 'error', got {reply!r:.80}")
    return dict(_finite_or_null(reply))


def check_command(cmd: Any) -> dict[str, Any]:
    """A command the page asks for: ``{"cmd": name, ...}`` with a name the contract knows.

    Raises BadMessageError naming the allowed commands. Field checks (types, ranges) are
    the daemon's: it answers each bad one with an error reply that the page shows.
    """
    if not isinstance(cmd, dict) or not isinstance(cmd.get("cmd"), str):
        raise BadMessageError(
            f"a command must be a JSON object with a string 'cmd', got {cmd!r:.80}"
        )
    if cmd["cmd"] not in ALLOWED_COMMANDS:
        raise BadMessageError(
            f"unknown command {cmd['cmd']!r:.40}; the monitor sends {sorted(ALLOWED_COMMANDS)}"
        )
    return cmd


def check_connect_endpoint(endpoint: str) -> tuple[str, int]:
    """``(host, port)`` of a ``tcp://HOST:PORT`` endpoint to connect to; ConfigError otherwise."""
    m = _ENDPOINT_RE.match(endpoint.strip())
    if not m:
        raise ConfigError(
            f"endpoint {endpoint!r} must look like tcp://HOST:PORT (e.g. tcp://robot1.local:5556)"
        )
    host, port = m["host"], int(m["port"])
    if host == "*":
        raise ConfigError(
            f"endpoint {endpoint!r}: '*' is a bind address; connect to the robot's host name or IP"
        )
    if not 0 < port < 65535:
        raise ConfigError(f"endpoint {endpoint!r}: port {port} is outside 1..65534")
    return host, port


def derive_command_endpoint(pub_endpoint: str) -> str:
    """The command socket beside a pose stream: same host, port + 1 (the defaults 5556 -> 5557).

    Raises ConfigError for an endpoint that is not ``tcp://HOST:PORT``.
    """
    host, port = check_connect_endpoint(pub_endpoint)
    return f"tcp://{host}:{port + 1}"
