"""The messages of the robotd MCU protocol, as data (PROTOCOL.md is the prose of this file).

Each message is a frozen dataclass whose ``LAYOUT`` lists its wire fields in order:
``(name, struct code, count)``, little-endian, no padding. Count > 1 means the field is a
tuple of that many values. Types 0x01-0x7F travel host -> MCU, 0x81-0xFF MCU -> host.
Units are in the field names where they are not counts: ``_rad_s``, ``_us``, ``_ms``, ``_mv``.
"""

from __future__ import annotations

import math
import struct
from dataclasses import astuple, dataclass, fields
from typing import Any, ClassVar

from firmware_iface.errors import FieldError
from firmware_iface.flags import Board as Board  # re-exported: messages is where users look
from firmware_iface.flags import Button as Button
from firmware_iface.flags import Capability as Capability
from firmware_iface.flags import Fault as Fault
from firmware_iface.flags import MsgType as MsgType
from firmware_iface.flags import ResetCause as ResetCause
from firmware_iface.flags import StatusFlag as StatusFlag

PROTOCOL_VERSION = 1

# Header: version u8, type u8, seq u16; then the body; then CRC-16 u16 (all little-endian).
HEADER = struct.Struct("<BBH")
CRC = struct.Struct("<H")
# CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF (binascii.crc_hqx with 0xFFFF); a non-zero
# init makes leading zero bytes count, which XMODEM's init 0 would not.
CRC_INIT = 0xFFFF
MAX_BODY_BYTES = 32  # the largest body (IMU_RAW, 18 B) with room to grow inside v1
MAX_FRAME_BYTES = HEADER.size + MAX_BODY_BYTES + CRC.size
# COBS adds one byte per 254 plus one; +1 for the 0x00 delimiter.
MAX_ENCODED_BYTES = MAX_FRAME_BYTES + MAX_FRAME_BYTES // 254 + 2

DEFAULT_WATCHDOG_TIMEOUT_MS = 200  # PX4/MAVLink-style command-stream failsafe
DEFAULT_LINK_TIMEOUT_MS = 1000  # no valid frame at all: kicker/catcher off too
DEFAULT_ODOMETRY_PERIOD_MS = 10  # 100 Hz
DEFAULT_IMU_PERIOD_MS = 5  # 200 Hz (target: >= 200 Hz gyro)
DEFAULT_STATUS_PERIOD_MS = 100  # 10 Hz
KICK_PULSE_MAX_MS = 50  # longer solenoid pulses heat the coil without kicking harder


Layout = tuple[tuple[str, str, int], ...]


@dataclass(frozen=True)
class Message:
    """Base of every message; subclasses set TYPE and LAYOUT."""

    TYPE: ClassVar[MsgType]
    LAYOUT: ClassVar[Layout]
    STRUCT: ClassVar[struct.Struct]

    def pack_body(self) -> bytes:
        """The body bytes; raises FieldError for values the wire cannot carry."""
        flat: list[Any] = []
        for (name, code, count), value in zip(self.LAYOUT, astuple(self), strict=True):
            if count == 1:
                flat.append(_check(type(self), name, code, value))
            else:
                if len(value) != count:
                    raise FieldError(
                        f"{type(self).__name__}.{name} needs {count} values, got {len(value)}"
                    )
                flat.extend(_check(type(self), name, code, v) for v in value)
        return self.STRUCT.pack(*flat)

    @classmethod
    def unpack_body(cls, body: bytes) -> Message:
        """Build the message from exactly ``STRUCT.size`` body bytes (checked by the caller)."""
        flat = cls.STRUCT.unpack(body)
        values: list[Any] = []
        i = 0
        for _name, _code, count in cls.LAYOUT:
            if count == 1:
                values.append(flat[i])
            else:
                values.append(tuple(flat[i : i + count]))
            i += count
        msg = cls(*values)
        msg.validate()
        return msg

    def validate(self) -> None:
        """Semantic checks beyond the wire types (overridden where a field has a range)."""


_INT_RANGES = {
    "B": (0, 0xFF),
    "b": (-0x80, 0x7F),
    "H": (0, 0xFFFF),
    "h": (-0x8000, 0x7FFF),
    "I": (0, 0xFFFF_FFFF),
    "i": (-0x8000_0000, 0x7FFF_FFFF),
}


def _check(cls: type, name: str, code: str, value: Any) -> Any:
    if code == "f":
        if not isinstance(value, int | float) or not math.isfinite(value):
            raise FieldError(f"{cls.__name__}.{name} must be a finite number, got {value!r}")
        return float(value)
    lo, hi = _INT_RANGES[code]
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise FieldError(f"{cls.__name__}.{name} must be an integer in [{lo}, {hi}], got {value!r}")
    return value


def _register(cls: type[Message]) -> type[Message]:
    fmt = "<" + "".join(code * count for _n, code, count in cls.LAYOUT)
    cls.STRUCT = struct.Struct(fmt)
    names = [f.name for f in fields(cls)]
    if names != [n for n, _c, _k in cls.LAYOUT]:
        raise TypeError(f"{cls.__name__}: LAYOUT {cls.LAYOUT} does not match fields {names}")
    if cls.STRUCT.size > MAX_BODY_BYTES:
        raise TypeError(f"{cls.__name__}: body {cls.STRUCT.size} B > {MAX_BODY_BYTES} B")
    MESSAGE_TYPES[cls.TYPE] = cls
    return cls


MESSAGE_TYPES: dict[int, type[Message]] = {}

# --- host -> MCU ----------------------------------------------------------------------


@_register
@dataclass(frozen=True)
class IdentityRequest(Message):
    """Ask who is there; the MCU answers IDENTITY echoing ``nonce`` (any protocol version)."""

    TYPE = MsgType.IDENTITY_REQUEST
    LAYOUT = (("nonce", "I", 1),)
    nonce: int


@_register
@dataclass(frozen=True)
class WheelSpeeds(Message):
    """Wheel angular speed set-points, rad/s, wheels 0-3 as in drive.alpha_deg (eq. 5).

    The only proof of life for motion: the MCU zeroes the motors when none arrives within
    watchdog_timeout_ms. The host sends it at the control rate (100 Hz), zeros included.
    """

    TYPE = MsgType.WHEEL_SPEEDS
    LAYOUT = (("wheel_rad_s", "f", 4),)
    wheel_rad_s: tuple[float, float, float, float]

    def validate(self) -> None:
        # A NaN set-point must never reach a motor driver (the wire can carry one).
        if not all(math.isfinite(w) for w in self.wheel_rad_s):
            raise FieldError(f"WheelSpeeds.wheel_rad_s must be finite, got {self.wheel_rad_s}")


@_register
@dataclass(frozen=True)
class Heartbeat(Message):
    """Link liveness and clock sync; the MCU answers HEARTBEAT_ACK echoing ``token``.

    Does NOT feed the motor watchdog (a host whose control loop died may still beat).
    """

    TYPE = MsgType.HEARTBEAT
    LAYOUT = (("token", "I", 1),)
    token: int


@_register
@dataclass(frozen=True)
class Kick(Message):
    """Fire the kicker solenoid for ``pulse_ms`` (1-50 ms); refused while the watchdog is tripped."""

    TYPE = MsgType.KICK
    LAYOUT = (("pulse_ms", "H", 1),)
    pulse_ms: int

    def validate(self) -> None:
        if not 1 <= self.pulse_ms <= KICK_PULSE_MAX_MS:
            raise FieldError(f"Kick.pulse_ms must be 1..{KICK_PULSE_MAX_MS}, got {self.pulse_ms}")

    def pack_body(self) -> bytes:
        self.validate()
        return super().pack_body()


@_register
@dataclass(frozen=True)
class Catcher(Message):
    """Ball-catcher roller duty, per mille of full voltage (-1000..1000; + pulls the ball in)."""

    TYPE = MsgType.CATCHER
    LAYOUT = (("duty_permille", "h", 1),)
    duty_permille: int

    def validate(self) -> None:
        if not -1000 <= self.duty_permille <= 1000:
            raise FieldError(f"Catcher.duty_permille must be -1000..1000, got {self.duty_permille}")

    def pack_body(self) -> bytes:
        self.validate()
        return super().pack_body()


_CONFIG_LAYOUT: Layout = (
    ("watchdog_timeout_ms", "H", 1),
    ("link_timeout_ms", "H", 1),
    ("odometry_period_ms", "H", 1),
    ("imu_period_ms", "H", 1),
    ("status_period_ms", "H", 1),
)
# Allowed ranges (inclusive); the MCU clamps into them and CONFIG_ACK says what it applied.
CONFIG_LIMITS_MS = {
    "watchdog_timeout_ms": (20, 5000),
    "link_timeout_ms": (100, 10000),
    "odometry_period_ms": (5, 1000),
    "imu_period_ms": (0, 1000),  # 0 = IMU relay off
    "status_period_ms": (10, 5000),
}


@_register
@dataclass(frozen=True)
class SetConfig(Message):
    """Timeouts and telemetry periods, ms. The MCU clamps to CONFIG_LIMITS_MS, answers CONFIG_ACK."""

    TYPE = MsgType.SET_CONFIG
    LAYOUT = _CONFIG_LAYOUT
    watchdog_timeout_ms: int = DEFAULT_WATCHDOG_TIMEOUT_MS
    link_timeout_ms: int = DEFAULT_LINK_TIMEOUT_MS
    odometry_period_ms: int = DEFAULT_ODOMETRY_PERIOD_MS
    imu_period_ms: int = DEFAULT_IMU_PERIOD_MS
    status_period_ms: int = DEFAULT_STATUS_PERIOD_MS

    def clamped(self) -> SetConfig:
        """The values an MCU applies (each clamped into CONFIG_LIMITS_MS)."""
        vals = {n: min(max(getattr(self, n), lo), hi) for n, (lo, hi) in CONFIG_LIMITS_MS.items()}
        return SetConfig(**vals)


# --- MCU -> host ----------------------------------------------------------------------


@_register
@dataclass(frozen=True)
class Identity(Message):
    """Who the MCU is. Sent in answer to IDENTITY_REQUEST and once, unsolicited (nonce 0), at boot."""

    TYPE = MsgType.IDENTITY
    LAYOUT = (
        ("nonce", "I", 1),
        ("fw_major", "B", 1),
        ("fw_minor", "B", 1),
        ("fw_patch", "B", 1),
        ("board", "B", 1),
        ("ticks_per_rev", "I", 1),
        ("watchdog_timeout_ms", "H", 1),
        ("capabilities", "B", 1),
        ("reset_cause", "B", 1),
    )
    nonce: int
    fw_major: int
    fw_minor: int
    fw_patch: int
    board: int
    ticks_per_rev: int
    watchdog_timeout_ms: int
    capabilities: int
    reset_cause: int


@_register
@dataclass(frozen=True)
class Odometry(Message):
    """Cumulative encoder ticks per wheel (int32, wrapping) at MCU time ``mcu_time_us`` (u32, wrapping)."""

    TYPE = MsgType.ODOMETRY
    LAYOUT = (("mcu_time_us", "I", 1), ("ticks", "i", 4))
    mcu_time_us: int
    ticks: tuple[int, int, int, int]


@_register
@dataclass(frozen=True)
class ImuRaw(Message):
    """One MPU6050 burst (0x3B-0x48) relayed as read: raw counts, chip axes."""

    TYPE = MsgType.IMU_RAW
    LAYOUT = (("mcu_time_us", "I", 1), ("accel", "h", 3), ("gyro", "h", 3), ("temp", "h", 1))
    mcu_time_us: int
    accel: tuple[int, int, int]
    gyro: tuple[int, int, int]
    temp: int


@_register
@dataclass(frozen=True)
class Buttons(Message):
    """Button state bits (Button) and the cumulative count of heading-offset presses."""

    TYPE = MsgType.BUTTONS
    LAYOUT = (("mcu_time_us", "I", 1), ("state", "B", 1), ("heading_presses", "H", 1))
    mcu_time_us: int
    state: int
    heading_presses: int


@_register
@dataclass(frozen=True)
class Ball(Message):
    """Ball sensor: ``present`` 0/1 and the raw ADC reading (0-1023) it was judged from."""

    TYPE = MsgType.BALL
    LAYOUT = (("mcu_time_us", "I", 1), ("present", "B", 1), ("raw", "H", 1))
    mcu_time_us: int
    present: int
    raw: int


@_register
@dataclass(frozen=True)
class Status(Message):
    """The MCU's health and safety state (Fault, StatusFlag bit fields)."""

    TYPE = MsgType.STATUS
    LAYOUT = (
        ("mcu_time_us", "I", 1),
        ("battery_mv", "H", 1),
        ("faults", "H", 1),
        ("flags", "B", 1),
        ("kicks", "B", 1),
        ("watchdog_trips", "H", 1),
        ("rx_errors", "H", 1),
        ("cmd_age_ms", "H", 1),
    )
    mcu_time_us: int
    battery_mv: int
    faults: int
    flags: int
    kicks: int
    watchdog_trips: int
    rx_errors: int
    cmd_age_ms: int

    @property
    def watchdog_tripped(self) -> bool:
        """True when the MCU has zeroed the motors for lack of WHEEL_SPEEDS."""
        return bool(self.flags & StatusFlag.WATCHDOG_TRIPPED)


@_register
@dataclass(frozen=True)
class HeartbeatAck(Message):
    """Answer to HEARTBEAT: the host's token and the MCU clock when it was handled."""

    TYPE = MsgType.HEARTBEAT_ACK
    LAYOUT = (("token", "I", 1), ("mcu_time_us", "I", 1))
    token: int
    mcu_time_us: int


@_register
@dataclass(frozen=True)
class ConfigAck(Message):
    """The configuration the MCU now applies (after clamping), answer to SET_CONFIG."""

    TYPE = MsgType.CONFIG_ACK
    LAYOUT = _CONFIG_LAYOUT
    watchdog_timeout_ms: int
    link_timeout_ms: int
    odometry_period_ms: int
    imu_period_ms: int
    status_period_ms: int


HOST_TO_MCU = tuple(t for t in MESSAGE_TYPES if t < 0x80)
MCU_TO_HOST = tuple(t for t in MESSAGE_TYPES if t >= 0x80)
