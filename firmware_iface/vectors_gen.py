"""Generate firmware_iface/vectors/protocol_v1.json: messages and their exact wire bytes.

The JSON is the contract both ends are tested against: the Python tests and the C host
test (firmware/test/test_codec.c) read the same file. Regenerate only on purpose, when
the protocol changes (and bump PROTOCOL_VERSION when the change is incompatible):

    .venv/bin/python -m firmware_iface.vectors_gen

A unit test fails when the committed file and this generator disagree. Values are chosen
exactly representable in float32 and to exercise COBS (runs of zeros, no zeros, 0xFF).
"""

from __future__ import annotations

import json
import math
import struct
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

from cobs import cobs

from firmware_iface import codec
from firmware_iface import messages as m

VECTORS_PATH = Path(__file__).parent / "vectors" / "protocol_v1.json"

VALID: list[tuple[str, int, m.Message]] = [
    ("identity_request", 0, m.IdentityRequest(nonce=0xDEADBEEF)),
    ("identity_request_zero_nonce", 1, m.IdentityRequest(nonce=0)),
    ("wheel_speeds", 7, m.WheelSpeeds(wheel_rad_s=(1.5, -2.25, 10.0, -60.0))),
    ("wheel_speeds_zero", 0xFFFF, m.WheelSpeeds(wheel_rad_s=(0.0, 0.0, 0.0, 0.0))),
    ("wheel_speeds_fractions", 300, m.WheelSpeeds(wheel_rad_s=(0.125, -0.5, 3.0625, 59.75))),
    ("heartbeat", 42, m.Heartbeat(token=0x01020304)),
    ("kick", 3, m.Kick(pulse_ms=20)),
    ("catcher_in", 4, m.Catcher(duty_permille=750)),
    ("catcher_out", 5, m.Catcher(duty_permille=-1000)),
    ("set_config_default", 6, m.SetConfig()),
    (
        "set_config_custom",
        8,
        m.SetConfig(
            watchdog_timeout_ms=150,
            link_timeout_ms=800,
            odometry_period_ms=20,
            imu_period_ms=0,
            status_period_ms=250,
        ),
    ),
    (
        "identity",
        0,
        m.Identity(
            nonce=0xDEADBEEF,
            fw_major=1,
            fw_minor=2,
            fw_patch=3,
            board=m.Board.ATMEGA2560,
            ticks_per_rev=2048,
            watchdog_timeout_ms=200,
            capabilities=0x3F,
            reset_cause=m.ResetCause.POWER_ON,
        ),
    ),
    (
        "odometry",
        100,
        m.Odometry(mcu_time_us=123456789, ticks=(1000, -1000, 2147483647, -2147483648)),
    ),
    ("odometry_zeros", 0, m.Odometry(mcu_time_us=0, ticks=(0, 0, 0, 0))),
    (
        "imu_raw",
        65000,
        m.ImuRaw(
            mcu_time_us=0xFFFFFFFF, accel=(16384, -1, 0), gyro=(-32768, 32767, 131), temp=-521
        ),
    ),
    ("buttons", 11, m.Buttons(mcu_time_us=5000, state=m.Button.HEADING_OFFSET, heading_presses=2)),
    ("ball", 12, m.Ball(mcu_time_us=6000, present=1, raw=873)),
    (
        "status",
        13,
        m.Status(
            mcu_time_us=7000,
            battery_mv=15800,
            faults=m.Fault.MOTOR2_STALL | m.Fault.BATTERY_LOW,
            flags=m.StatusFlag.WATCHDOG_TRIPPED | m.StatusFlag.KICKER_READY,
            kicks=9,
            watchdog_trips=3,
            rx_errors=17,
            cmd_age_ms=65535,
        ),
    ),
    ("heartbeat_ack", 14, m.HeartbeatAck(token=0x01020304, mcu_time_us=8000)),
    (
        "config_ack",
        15,
        m.ConfigAck(
            watchdog_timeout_ms=200,
            link_timeout_ms=1000,
            odometry_period_ms=10,
            imu_period_ms=5,
            status_period_ms=100,
        ),
    ),
]

# The C decoder reports these kinds; the Python codec raises the named class.
ERROR_KINDS = {
    "FramingError": "cobs",
    "FrameTooLongError": "too_long",
    "LengthError": "length",
    "CrcError": "crc",
    "VersionError": "version",
    "UnknownTypeError": "type",
    "FieldError": "field",
}


def _raw_frame(version: int, mtype: int, seq: int, body: bytes) -> bytes:
    """A frame with a correct CRC around arbitrary header fields and body."""
    raw = m.HEADER.pack(version, mtype, seq) + body
    return cobs.encode(raw + m.CRC.pack(codec.crc16(raw))) + b"\x00"


def _malformed() -> list[tuple[str, bytes, str]]:
    good = codec.encode(m.WheelSpeeds(wheel_rad_s=(1.5, -2.25, 10.0, -60.0)), 7)
    raw = bytearray(cobs.decode(good[:-1]))
    flipped = bytearray(raw)
    flipped[6] ^= 0x10  # one bit error in the body
    wheel_body = struct.pack("<4f", 1.0, 2.0, 3.0, 4.0)
    return [
        ("bad_crc", cobs.encode(bytes(flipped)) + b"\x00", "CrcError"),
        (
            "bad_crc_in_crc",
            cobs.encode(bytes(raw[:-1]) + bytes([raw[-1] ^ 0xFF])) + b"\x00",
            "CrcError",
        ),
        ("too_short", cobs.encode(b"\x01\x02\x00") + b"\x00", "LengthError"),
        (
            "wrong_body_length",
            _raw_frame(1, m.MsgType.WHEEL_SPEEDS, 1, wheel_body[:12]),
            "LengthError",
        ),
        (
            "body_too_long_for_type",
            _raw_frame(1, m.MsgType.KICK, 1, b"\x14\x00\x00"),
            "LengthError",
        ),
        ("unknown_type", _raw_frame(1, 0x7E, 1, b"\x01\x02"), "UnknownTypeError"),
        (
            "wrong_version",
            _raw_frame(2, m.MsgType.HEARTBEAT, 1, b"\x01\x02\x03\x04"),
            "VersionError",
        ),
        (
            "version_zero",
            _raw_frame(0, m.MsgType.HEARTBEAT, 1, b"\x01\x02\x03\x04"),
            "VersionError",
        ),
        ("cobs_code_past_end", b"\x09\x01\x02\x03\x00", "FramingError"),
        ("cobs_second_block_short", b"\x02\x01\x05\x01\x00", "FramingError"),
        (
            "nan_wheel_speed",
            _raw_frame(1, m.MsgType.WHEEL_SPEEDS, 1, struct.pack("<4f", 0.0, math.nan, 0.0, 0.0)),
            "FieldError",
        ),
        (
            "inf_wheel_speed",
            _raw_frame(1, m.MsgType.WHEEL_SPEEDS, 1, struct.pack("<4f", math.inf, 0.0, 0.0, 0.0)),
            "FieldError",
        ),
        ("kick_zero_pulse", _raw_frame(1, m.MsgType.KICK, 1, b"\x00\x00"), "FieldError"),
        ("kick_pulse_too_long", _raw_frame(1, m.MsgType.KICK, 1, b"\x33\x00"), "FieldError"),
        (
            "catcher_out_of_range",
            _raw_frame(1, m.MsgType.CATCHER, 1, struct.pack("<h", 1001)),
            "FieldError",
        ),
        ("too_long", b"\x01" * (m.MAX_ENCODED_BYTES + 1) + b"\x00", "FrameTooLongError"),
    ]


def _jsonable(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, float):
        return value
    return int(value)


def build() -> dict[str, Any]:
    """The vectors document (what the JSON file holds)."""
    valid = []
    for name, seq, msg in VALID:
        valid.append(
            {
                "name": name,
                "type": msg.TYPE.name,
                "type_id": int(msg.TYPE),
                "seq": seq,
                "fields": {k: _jsonable(v) for k, v in asdict(msg).items()},
                "frame": codec.encode(msg, seq).hex(),
            }
        )
    malformed = [
        {"name": name, "frame": frame.hex(), "error": err, "kind": ERROR_KINDS[err]}
        for name, frame, err in _malformed()
    ]
    return {
        "protocol_version": m.PROTOCOL_VERSION,
        "crc": {"algorithm": "CRC-16/CCITT-FALSE", "input": "313233343536373839", "check": 0x29B1},
        "max_encoded_bytes": m.MAX_ENCODED_BYTES,
        "valid": valid,
        "malformed": malformed,
    }


def render() -> str:
    """The file's exact text."""
    return json.dumps(build(), indent=1) + "\n"


def main() -> int:
    """Write the vectors file; returns 0."""
    VECTORS_PATH.parent.mkdir(parents=True, exist_ok=True)
    VECTORS_PATH.write_text(render())
    print(f"wrote {VECTORS_PATH} ({len(VALID)} valid, {len(_malformed())} malformed)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
