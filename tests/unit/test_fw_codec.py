"""The Python codec against the shared vectors, and its error contract."""

from __future__ import annotations

import json
import math

import pytest
from cobs import cobs

from firmware_iface import codec, errors, vectors_gen
from firmware_iface import messages as m
from firmware_iface.messages import MESSAGE_TYPES

VECTORS = json.loads(vectors_gen.VECTORS_PATH.read_text())


def _from_fields(type_name: str, fields: dict) -> m.Message:
    cls = MESSAGE_TYPES[m.MsgType[type_name]]
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in fields.items()})


def test_committed_vectors_match_the_generator():
    assert vectors_gen.VECTORS_PATH.read_text() == vectors_gen.render(), (
        "firmware_iface/vectors/protocol_v1.json is stale: run "
        ".venv/bin/python -m firmware_iface.vectors_gen (and bump PROTOCOL_VERSION if the "
        "change is incompatible)"
    )


def test_every_message_type_has_a_vector():
    assert {v["type_id"] for v in VECTORS["valid"]} == set(MESSAGE_TYPES)


def test_crc_is_ccitt_false():
    crc = VECTORS["crc"]
    assert codec.crc16(bytes.fromhex(crc["input"])) == crc["check"] == 0x29B1


@pytest.mark.parametrize("vec", VECTORS["valid"], ids=lambda v: v["name"])
def test_valid_vector_round_trip(vec):
    msg = _from_fields(vec["type"], vec["fields"])
    frame = bytes.fromhex(vec["frame"])
    assert codec.encode(msg, vec["seq"]) == frame
    pkt = codec.decode_frame(frame)
    assert pkt.msg == msg
    assert pkt.seq == vec["seq"]
    assert pkt.version == VECTORS["protocol_version"]
    # COBS guarantees exactly one zero byte: the delimiter.
    assert frame.count(0) == 1 and frame[-1] == 0
    assert len(frame) <= VECTORS["max_encoded_bytes"]


@pytest.mark.parametrize("vec", VECTORS["malformed"], ids=lambda v: v["name"])
def test_malformed_vector_raises_its_error(vec):
    cls = getattr(errors, vec["error"])
    assert issubclass(cls, errors.ProtocolError)
    with pytest.raises(cls) as info:
        codec.decode_frame(bytes.fromhex(vec["frame"]))
    assert str(info.value)  # a message a person can act on


@pytest.mark.parametrize("vec", VECTORS["malformed"], ids=lambda v: v["name"])
def test_streaming_decoder_counts_malformed_and_keeps_going(vec):
    good = codec.encode(m.Heartbeat(token=5), 1)
    dec = codec.FrameDecoder()
    got = dec.feed(bytes.fromhex(vec["frame"]) + good)
    assert got == [m.Heartbeat(token=5)]
    assert dec.errors == 1
    assert dec.errors_by_kind[vec["error"]] == 1
    assert type(dec.recent_errors[-1]).__name__ == vec["error"]


def test_version_error_carries_the_version_seen():
    frame = bytes.fromhex(
        next(v for v in VECTORS["malformed"] if v["name"] == "wrong_version")["frame"]
    )
    with pytest.raises(errors.VersionError) as info:
        codec.decode_frame(frame)
    assert info.value.version == 2
    assert "flash firmware" in str(info.value)


def test_decoder_with_other_version_accepts_it():
    frame = codec.encode(m.Heartbeat(token=1), 0, version=2)
    assert codec.decode_frame(frame, version=2).msg == m.Heartbeat(token=1)


@pytest.mark.parametrize(
    "msg, text",
    [
        (m.WheelSpeeds(wheel_rad_s=(math.nan, 0.0, 0.0, 0.0)), "finite"),
        (m.WheelSpeeds(wheel_rad_s=(0.0, 0.0, 0.0)), "needs 4 values"),  # type: ignore[arg-type]
        (m.Heartbeat(token=-1), "integer in [0, 4294967295]"),
        (m.Heartbeat(token=1.5), "integer"),  # type: ignore[arg-type]
        (m.Kick(pulse_ms=0), "1..50"),
        (m.Catcher(duty_permille=-1001), "-1000..1000"),
        (m.Buttons(mcu_time_us=0, state=256, heading_presses=0), "state"),
    ],
)
def test_encode_rejects_what_the_wire_cannot_carry(msg, text):
    with pytest.raises(errors.FieldError, match=text.replace("[", r"\[").replace("]", r"\]")):
        codec.encode(msg)


def test_stream_in_single_bytes_and_seq_gaps():
    enc = codec.FrameEncoder()
    frames = [enc.encode(m.Heartbeat(token=i)) for i in range(5)]
    del frames[2]  # one frame lost on the line
    dec = codec.FrameDecoder()
    got = []
    for b in b"".join(frames):
        got += dec.feed(bytes([b]))
    assert [g.token for g in got] == [0, 1, 3, 4]  # type: ignore[attr-defined]
    assert dec.lost_frames == 1
    assert dec.frames_ok == 4
    assert dec.errors == 0


def test_sender_restart_is_not_counted_as_65k_losses():
    dec = codec.FrameDecoder()
    dec.feed(codec.encode(m.Heartbeat(token=1), 500))
    dec.feed(codec.encode(m.Heartbeat(token=2), 0))  # MCU rebooted, counter restarts
    assert dec.lost_frames == 0


def test_idle_delimiters_are_not_frames():
    dec = codec.FrameDecoder()
    assert dec.feed(b"\x00\x00\x00" + codec.encode(m.Kick(pulse_ms=3)) + b"\x00") == [
        m.Kick(pulse_ms=3)
    ]
    assert dec.errors == 0


def test_overlong_garbage_is_dropped_with_bounded_memory():
    dec = codec.FrameDecoder()
    for _ in range(100):
        dec.feed(b"\x55" * 97)
        assert dec.pending_bytes <= m.MAX_ENCODED_BYTES
    assert dec.errors_by_kind["FrameTooLongError"] == 1  # one report per run, not per chunk
    # The delimiter that ends the garbage is consumed with it; the next frame decodes.
    assert dec.feed(b"\x00" + codec.encode(m.Kick(pulse_ms=9))) == [m.Kick(pulse_ms=9)]


def test_frame_with_valid_crc_but_cobs_overhead_ok():
    # A body without zero bytes still COBS-encodes to exactly one delimiter.
    raw = m.HEADER.pack(1, m.MsgType.HEARTBEAT, 0x0101) + b"\xff\xff\xff\xff"
    raw += m.CRC.pack(codec.crc16(raw))
    frame = cobs.encode(raw) + b"\x00"
    assert codec.decode_frame(frame).msg == m.Heartbeat(token=0xFFFFFFFF)


def test_set_config_clamps_into_limits():
    c = m.SetConfig(
        watchdog_timeout_ms=1,
        link_timeout_ms=60000,
        odometry_period_ms=5,
        imu_period_ms=0,
        status_period_ms=9,
    )
    got = c.clamped()
    assert (got.watchdog_timeout_ms, got.link_timeout_ms, got.status_period_ms) == (20, 10000, 10)
    assert got.imu_period_ms == 0 and got.odometry_period_ms == 5
