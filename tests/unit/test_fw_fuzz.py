"""Fuzzing the decoder with hypothesis: random and mutated byte streams.

Properties: decode_frame raises nothing but ProtocolError; the streaming decoder never
raises, never buffers more than MAX_ENCODED_BYTES, and after any garbage it loses at most
the first valid frame that follows (none if the garbage ended in a delimiter).
"""

from __future__ import annotations

import json

from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_iface import codec, errors, vectors_gen
from firmware_iface import messages as m

VECTORS = json.loads(vectors_gen.VECTORS_PATH.read_text())
VALID_FRAMES = [bytes.fromhex(v["frame"]) for v in VECTORS["valid"]]

FUZZ = settings(max_examples=300, deadline=None)


@st.composite
def mutated_frames(draw: st.DrawFn) -> bytes:
    """A valid frame with bit flips, deletions, insertions or truncation."""
    frame = bytearray(draw(st.sampled_from(VALID_FRAMES)))
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["flip", "delete", "insert", "truncate"]))
        if not frame:
            break
        i = draw(st.integers(0, len(frame) - 1))
        if op == "flip":
            frame[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "delete":
            del frame[i]
        elif op == "insert":
            frame.insert(i, draw(st.integers(0, 255)))
        else:
            del frame[i:]
    return bytes(frame)


@FUZZ
@given(st.one_of(st.binary(max_size=80), mutated_frames()))
def test_decode_frame_raises_only_protocol_errors(data):
    try:
        pkt = codec.decode_frame(data)
    except errors.ProtocolError as err:
        assert str(err)
    else:
        # Whatever survives must re-encode to a valid frame of the same message.
        assert codec.decode_frame(codec.encode(pkt.msg, pkt.seq)).msg == pkt.msg


def _valid_stream(draw: st.DrawFn) -> tuple[list[m.Message], bytes]:
    picks = draw(st.lists(st.sampled_from(range(len(VECTORS["valid"]))), min_size=2, max_size=6))
    msgs = [codec.decode_frame(VALID_FRAMES[i]).msg for i in picks]
    return msgs, b"".join(VALID_FRAMES[i] for i in picks)


@FUZZ
@given(
    st.data(),
    st.one_of(st.binary(max_size=300), mutated_frames()),
    st.integers(1, 64),
)
def test_stream_resyncs_within_one_frame(data, garbage, chunk):
    msgs, stream = _valid_stream(data.draw)
    dec = codec.FrameDecoder()
    got: list[m.Message] = []
    blob = garbage + stream
    for i in range(0, len(blob), chunk):
        got += dec.feed(blob[i : i + chunk])
        assert dec.pending_bytes <= m.MAX_ENCODED_BYTES
    # Everything after the first valid frame is decoded, in order; the first one too
    # when the garbage ended in a delimiter (it then cannot be glued to the frame).
    assert got[-(len(msgs) - 1) :] == msgs[1:]
    if garbage.endswith(b"\x00") or not garbage:
        assert got[-len(msgs) :] == msgs


@FUZZ
@given(st.lists(st.one_of(st.binary(max_size=120), mutated_frames()), max_size=20))
def test_decoder_never_raises_and_stays_bounded(chunks):
    seen: list[errors.ProtocolError] = []
    dec = codec.FrameDecoder(on_error=seen.append)
    for c in chunks:
        for msg in dec.feed(c):
            assert isinstance(msg, m.Message)
        assert dec.pending_bytes <= m.MAX_ENCODED_BYTES
    assert all(isinstance(e, errors.ProtocolError) for e in seen)
    assert len(dec.recent_errors) <= 16
    assert dec.errors == len(seen)


@FUZZ
@given(
    st.floats(width=32, allow_nan=False, allow_infinity=False),
    st.integers(0, 0xFFFF),
    st.integers(-(2**31), 2**31 - 1),
    st.integers(0, 2**32 - 1),
)
def test_round_trip_arbitrary_values(speed, seq, ticks, t_us):
    for msg in (
        m.WheelSpeeds(wheel_rad_s=(speed, -speed, 0.0, speed)),
        m.Odometry(mcu_time_us=t_us, ticks=(ticks, -ticks if ticks > -(2**31) else 0, 0, 1)),
    ):
        pkt = codec.decode_frame(codec.encode(msg, seq))
        assert pkt.msg == msg and pkt.seq == seq
