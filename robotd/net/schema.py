"""The ZeroMQ message contract, version ``"v": 1``.

The JSON Schema beside this file (``messages.schema.json``) documents every message for
outside readers; this module builds the published messages and validates incoming
commands. ``tests/unit/test_net_schema.py`` checks that the two agree: every message we
build validates against the file, and the command table below has the same fields and
bounds as the file's command definitions.

Validation is written here rather than run through a JSON Schema library at run time
because some bounds depend on the config (the field's size, the speed limits) and
because the daemon should not need another runtime dependency to say "no".
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from importlib import resources
from typing import Any, Final

from robotd import untrusted_json
from robotd.angles import wrap_angle
from robotd.config import Config
from robotd.errors import CommandError
from robotd.field import field_preset

SCHEMA_VERSION: Final = 1
SCHEMA_FILE: Final = "messages.schema.json"
# Commands are a few dozen bytes; anything this large is a mistake or an attack. The server
# socket also sets ZMQ_MAXMSGSIZE (commands.py) so a huge frame is never even buffered.
MAX_COMMAND_BYTES: Final = 4096
# A command is one flat object; arguments are numbers. Deeper input is refused by the
# decoder before anything looks at it (its values could only be wrong-typed anyway).
COMMAND_MAX_DEPTH: Final = 4

TOPIC_POSE: Final = b"pose"
TOPIC_HEALTH: Final = b"health"
TOPIC_CNN: Final = b"cnn"
TOPIC_MARKERS: Final = b"markers"  # one marker localization per solved 360 frame
# Where the robot really is (the simulator's world, or a base-station camera): evaluation only.
TOPIC_TRUTH: Final = b"truth"
TOPICS: Final = (TOPIC_POSE, TOPIC_HEALTH, TOPIC_CNN, TOPIC_MARKERS, TOPIC_TRUTH)
TRUTH_SOURCES: Final = ("sim", "global_camera")

COMPONENT_STATES: Final = ("ok", "degraded", "failed")


def load_schema() -> dict[str, Any]:
    """The JSON Schema document shipped with the package."""
    text = resources.files("robotd.net").joinpath(SCHEMA_FILE).read_text(encoding="utf-8")
    schema: dict[str, Any] = json.loads(text)
    return schema


def _finite_or_none(value: float) -> float | None:
    return value if math.isfinite(value) else None


def _placed(robot: str, seq: int, t: float, x: float, y: float, theta: float) -> dict[str, Any]:
    """The fields a pose and a truth share, in the contract's order."""
    return {"v": SCHEMA_VERSION, "robot": robot, "seq": seq, "t": t,
            "x": float(x), "y": float(y), "theta": float(theta)}  # fmt: skip


def pose_message(
    *,
    robot: str,
    seq: int,
    t: float,
    x: float,
    y: float,
    theta: float,
    vx: float,
    vy: float,
    omega: float,
    cov: list[float],
    source: str,
    cell: int | None,
    cell_p: float | None,
) -> dict[str, Any]:
    """The ``pose`` payload: exactly the contract's fields.

    ``t`` is wall-clock unix seconds; x, y in m (frame F), theta in rad (CCW from +x_f,
    wrapped to (-pi, pi]), vx, vy in m/s (frame F), omega in rad/s; ``cov`` the 3x3
    covariance of (x, y, theta) row-major as 9 floats; ``source`` names what updated the
    estimate last; ``cell`` / ``cell_p`` the last CNN cell and its probability or None.
    """
    if len(cov) != 9:
        raise ValueError(f"cov must have 9 entries (3x3 row-major), got {len(cov)}")
    return {
        **_placed(robot, seq, t, x, y, theta),
        "vx": float(vx),
        "vy": float(vy),
        "omega": float(omega),
        "cov": [float(c) for c in cov],
        "source": source,
        "cell": None if cell is None else int(cell),
        "cell_p": None if cell_p is None else float(cell_p),
    }


def truth_message(
    *, robot: str, seq: int, t: float, x: float, y: float, theta: float, source: str
) -> dict[str, Any]:
    """The ``truth`` payload: where the robot really is at wall-clock ``t`` (unix s).

    x, y in m (frame F), theta in rad (wrapped to (-pi, pi]); ``source`` is ``"sim"`` (the
    simulated world's pose, not a measurement) or ``"global_camera"``. Never an input of
    the robot's estimate: it is there to measure it.
    """
    if source not in TRUTH_SOURCES:
        raise ValueError(f"truth source must be one of {TRUTH_SOURCES}, got {source!r}")
    return {
        **_placed(robot, seq, t, x, y, wrap_angle(theta)),
        "source": source,
    }


def encode(payload: dict[str, Any]) -> bytes:
    """Compact UTF-8 JSON; NaN and infinity are not JSON, so they must not get here."""
    return json.dumps(payload, separators=(",", ":"), allow_nan=False).encode("utf-8")


# --- Commands ------------------------------------------------------------------------


@dataclass(frozen=True)
class Num:
    """One numeric command argument: bounds are inclusive, units in ``unit``."""

    unit: str
    min: float
    max: float
    required: bool = True
    integer: bool = False


@dataclass(frozen=True)
class CommandLimits:
    """The config-dependent bounds of command arguments.

    The defaults are what :meth:`from_config` gives the default config (the KRSBI
    carpet, the default speed limits); the JSON Schema file shows these same numbers.
    """

    x_min_m: float = -0.625
    x_max_m: float = 7.375
    y_min_m: float = -1.0
    y_max_m: float = 10.0
    max_speed_m_s: float = 2.0
    max_turn_rate_rad_s: float = 4.0
    max_velocity_timeout_s: float = 10.0
    min_rate_hz: float = 0.1
    max_rate_hz: float = 1000.0

    @classmethod
    def from_config(cls, cfg: Config) -> CommandLimits:
        """Positions on the configured field's carpet, speeds within [control] limits."""
        x0, y0, x1, y1 = field_preset(cfg.field.preset).carpet
        return cls(
            x_min_m=x0,
            x_max_m=x1,
            y_min_m=y0,
            y_max_m=y1,
            max_speed_m_s=cfg.control.max_speed_m_s,
            max_turn_rate_rad_s=cfg.control.max_turn_rate_rad_s,
        )


def command_table(limits: CommandLimits) -> dict[str, dict[str, Num]]:
    """Each command's arguments with the bounds that ``limits`` gives them."""
    x = Num("m", limits.x_min_m, limits.x_max_m)
    y = Num("m", limits.y_min_m, limits.y_max_m)
    theta = Num("rad", -math.pi, math.pi)
    v = Num("m/s", -limits.max_speed_m_s, limits.max_speed_m_s)
    return {
        "status": {},
        "start": {},
        "stop": {},
        "goto": {"x": x, "y": y, "theta": Num("rad", -math.pi, math.pi, required=False)},
        "velocity": {
            "vx": v,
            "vy": v,
            "omega": Num("rad/s", -limits.max_turn_rate_rad_s, limits.max_turn_rate_rad_s),
            "timeout": Num("s", 0.01, limits.max_velocity_timeout_s, required=False),
        },
        "set_heading_offset": {"theta": Num("rad", -math.pi, math.pi, required=False)},
        "set_pose": {"x": x, "y": y, "theta": theta},
        "set_rate": {"hz": Num("Hz", limits.min_rate_hz, limits.max_rate_hz)},
    }


@dataclass(frozen=True)
class Command:
    """A validated command: its name and its numeric arguments (SI units)."""

    name: str
    args: dict[str, float] = field(default_factory=dict)


def parse_command(raw: bytes, limits: CommandLimits) -> Command:
    """Decode and validate one command; raises CommandError with a one-line reason.

    Accepts ``{"cmd": NAME, ...arguments}`` with an optional ``"v": 1``. Rejects: over
    MAX_COMMAND_BYTES, not UTF-8 JSON (robotd.untrusted_json: nested more than
    COMMAND_MAX_DEPTH, NaN/Infinity tokens, overlong integers), not an object, unknown or missing ``cmd``, unknown
    keys, missing required arguments, non-numbers (booleans are not numbers), NaN or
    infinity, and values outside the bounds of :func:`command_table`.
    """
    if len(raw) > MAX_COMMAND_BYTES:
        raise CommandError(f"command is {len(raw)} bytes; the limit is {MAX_COMMAND_BYTES}")
    try:
        obj = untrusted_json.loads(raw, what="command", max_depth=COMMAND_MAX_DEPTH)
    except untrusted_json.UntrustedJsonError as err:
        raise CommandError(str(err)) from None
    if not isinstance(obj, dict):
        raise CommandError(
            f'command must be a JSON object like {{"cmd": "status"}}, got {obj!r:.60}'
        )
    table = command_table(limits)
    name = obj.get("cmd")
    if not isinstance(name, str):
        raise CommandError(f'missing "cmd" (a string; one of {", ".join(table)})')
    if name not in table:
        raise CommandError(f"unknown cmd {name!r:.40}; one of {', '.join(table)}")
    if "v" in obj and (type(obj["v"]) is not int or obj["v"] != SCHEMA_VERSION):
        raise CommandError(
            f"unsupported message version v={obj['v']!r:.20}; this is v{SCHEMA_VERSION}"
        )
    spec = table[name]
    unknown = sorted(set(obj) - {"cmd", "v"} - set(spec))
    if unknown:
        allowed = ", ".join(spec) if spec else "none"
        raise CommandError(
            f"{name}: unknown argument(s) {', '.join(unknown)[:80]}; allowed: {allowed}"
        )
    args: dict[str, float] = {}
    for key, num in spec.items():
        if key not in obj or obj[key] is None:
            if num.required:
                raise CommandError(f"{name}: missing {key} ({num.unit})")
            continue
        args[key] = _check_number(name, key, obj[key], num)
    return Command(name, args)


def _check_number(cmd: str, key: str, value: Any, num: Num) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise CommandError(f"{cmd}: {key} must be a number ({num.unit}), got {value!r:.40}")
    if num.integer and not float(value).is_integer():
        raise CommandError(f"{cmd}: {key} must be an integer, got {value!r}")
    try:
        v = float(value)
    except OverflowError:  # a JSON integer beyond float range
        raise CommandError(f"{cmd}: {key} is far out of range [{num.min:g}, {num.max:g}]") from None
    if not math.isfinite(v):
        raise CommandError(f"{cmd}: {key} must be finite, got {value!r}")
    if not num.min <= v <= num.max:
        raise CommandError(
            f"{cmd}: {key} = {v:g} {num.unit} is out of range [{num.min:g}, {num.max:g}]"
        )
    return v


def ok_reply(**fields: Any) -> dict[str, Any]:
    """A success reply ``{"v": 1, "ok": true, ...}``."""
    return {"v": SCHEMA_VERSION, "ok": True, **fields}


def error_reply(error: str) -> dict[str, Any]:
    """A failure reply ``{"v": 1, "ok": false, "error": "..."}``."""
    return {"v": SCHEMA_VERSION, "ok": False, "error": error}
