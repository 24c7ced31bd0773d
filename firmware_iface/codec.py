"""Encode and decode frames of the robotd MCU protocol (PROTOCOL.md).

A frame on the wire is ``COBS(header | body | crc16) 0x00``: COBS from the ``cobs``
package, CRC-16/CCITT-FALSE from :func:`binascii.crc_hqx`. :func:`decode_frame` is the
strict per-frame decoder: it returns a :class:`Packet` or raises exactly one
:class:`~firmware_iface.errors.ProtocolError` subclass. :class:`FrameDecoder` is the
streaming decoder a serial reader feeds arbitrary chunks into: it never raises on bad
input, resynchronises on the next 0x00, keeps memory bounded by ``MAX_ENCODED_BYTES``
and counts what it rejected.
"""

from __future__ import annotations

import binascii
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass

from cobs import cobs

from firmware_iface.errors import (
    CrcError,
    FieldError,
    FrameTooLongError,
    FramingError,
    LengthError,
    ProtocolError,
    UnknownTypeError,
    VersionError,
)
from firmware_iface.messages import *  # noqa: F403  (the codec is where users import messages from)
from firmware_iface.messages import (
    CRC,
    CRC_INIT,
    HEADER,
    MAX_ENCODED_BYTES,
    MAX_FRAME_BYTES,
    MESSAGE_TYPES,
    PROTOCOL_VERSION,
    Message,
)

DELIMITER = b"\x00"
_MIN_FRAME = HEADER.size + CRC.size
_ERRORS_KEPT = 16  # recent errors kept for diagnostics; counts are kept for all


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (check value of b"123456789" is 0x29B1)."""
    return binascii.crc_hqx(data, CRC_INIT)


@dataclass(frozen=True, slots=True)
class Packet:
    """A decoded frame: its header fields and the message."""

    version: int
    seq: int
    msg: Message


def encode(msg: Message, seq: int = 0, *, version: int = PROTOCOL_VERSION) -> bytes:
    """The complete wire frame of ``msg`` (COBS-encoded, trailing 0x00 included).

    ``seq`` is taken modulo 2**16. Raises FieldError for values the wire cannot carry.
    """
    raw = HEADER.pack(version, msg.TYPE, seq & 0xFFFF) + msg.pack_body()
    raw += CRC.pack(crc16(raw))
    return cobs.encode(raw) + DELIMITER


def decode_frame(
    frame: bytes, *, version: int = PROTOCOL_VERSION, any_version: frozenset[int] = frozenset()
) -> Packet:
    """Decode one frame's bytes (between delimiters, with or without the trailing 0x00).

    Raises FramingError, LengthError, CrcError, VersionError, UnknownTypeError or
    FieldError (all ProtocolError), checked in that order: a frame damaged in transit
    fails the CRC before its header fields are believed. Types in ``any_version`` are
    accepted whatever the header's version: an MCU passes {IDENTITY_REQUEST}, whose layout
    is frozen across versions, so that it can answer a host of another version.
    """
    if frame.endswith(DELIMITER):
        frame = frame[:-1]
    if len(frame) > MAX_ENCODED_BYTES:
        raise FrameTooLongError(
            f"frame of {len(frame)} bytes exceeds the {MAX_ENCODED_BYTES}-byte maximum"
        )
    try:
        raw = cobs.decode(frame)
    except cobs.DecodeError as err:
        raise FramingError(f"invalid COBS in {len(frame)}-byte frame: {err}") from err
    if len(raw) < _MIN_FRAME:
        raise LengthError(
            f"frame of {len(raw)} bytes is shorter than header + CRC ({_MIN_FRAME} bytes)"
        )
    if len(raw) > MAX_FRAME_BYTES:
        raise LengthError(f"frame of {len(raw)} bytes exceeds {MAX_FRAME_BYTES} bytes")
    (got_crc,) = CRC.unpack_from(raw, len(raw) - CRC.size)
    want_crc = crc16(raw[: -CRC.size])
    if got_crc != want_crc:
        raise CrcError(
            f"CRC mismatch: frame says 0x{got_crc:04x}, contents give 0x{want_crc:04x} "
            "(bytes corrupted or lost on the line)"
        )
    ver, mtype, seq = HEADER.unpack_from(raw)
    if ver != version and mtype not in any_version:
        raise VersionError(
            f"frame has protocol version {ver}, this codec speaks {version}: "
            "flash firmware built for this protocol version",
            ver,
        )
    cls = MESSAGE_TYPES.get(mtype)
    if cls is None:
        raise UnknownTypeError(f"unknown message type 0x{mtype:02x} in protocol v{ver}")
    body = raw[HEADER.size : -CRC.size]
    if len(body) != cls.STRUCT.size:
        raise LengthError(
            f"{cls.__name__} body is {len(body)} bytes, protocol v{ver} defines {cls.STRUCT.size}"
        )
    try:
        msg = cls.unpack_body(body)
    except FieldError:
        raise
    except (ValueError, TypeError) as err:  # an enum-less field cannot fail; belt and braces
        raise FieldError(f"{cls.__name__}: {err}") from err
    return Packet(ver, seq, msg)


class FrameEncoder:
    """Encodes messages with a running sequence number (one per direction and link)."""

    def __init__(self, *, version: int = PROTOCOL_VERSION) -> None:
        self.version = version
        self.seq = 0

    def encode(self, msg: Message) -> bytes:
        """The next frame; increments ``seq`` (wrapping at 2**16)."""
        frame = encode(msg, self.seq, version=self.version)
        self.seq = (self.seq + 1) & 0xFFFF
        return frame


class FrameDecoder:
    """Streaming decoder: feed it any chunks of bytes, get whole messages back.

    Never raises on malformed input. Each rejected frame is counted in ``errors_by_kind``
    (keyed by the ProtocolError class name), the latest few kept in ``recent_errors``,
    and passed to ``on_error`` if given. Sequence gaps count as ``lost_frames``.
    Memory: the pending buffer never exceeds MAX_ENCODED_BYTES; a longer run without a
    0x00 is dropped (one FrameTooLongError) up to the next delimiter.
    """

    def __init__(
        self,
        *,
        version: int = PROTOCOL_VERSION,
        on_error: Callable[[ProtocolError], None] | None = None,
        any_version: frozenset[int] = frozenset(),
    ) -> None:
        self.version = version
        self.any_version = any_version
        self.on_error = on_error
        self._buf = bytearray()
        self._discarding = False
        self._last_seq: int | None = None
        self.frames_ok = 0
        self.lost_frames = 0
        self.bytes_in = 0
        self.errors_by_kind: Counter[str] = Counter()
        self.recent_errors: deque[ProtocolError] = deque(maxlen=_ERRORS_KEPT)

    @property
    def errors(self) -> int:
        """Frames rejected so far."""
        return sum(self.errors_by_kind.values())

    @property
    def pending_bytes(self) -> int:
        """Bytes buffered waiting for a delimiter (bounded by MAX_ENCODED_BYTES)."""
        return len(self._buf)

    def reset(self) -> None:
        """Forget any partial frame and the sequence history (after a reconnect)."""
        self._buf.clear()
        self._discarding = False
        self._last_seq = None

    def feed(self, data: bytes) -> list[Message]:
        """The messages completed by ``data``, in order."""
        return [p.msg for p in self.feed_packets(data)]

    def feed_packets(self, data: bytes) -> list[Packet]:
        """Like :meth:`feed` but with header fields (version, seq)."""
        self.bytes_in += len(data)
        out: list[Packet] = []
        start = 0
        n = len(data)
        while start < n:
            end = data.find(0, start)
            if end < 0:
                self._append(data[start:])
                break
            if self._discarding:
                self._discarding = False
                self._buf.clear()
            else:
                self._buf += data[start:end]
                if self._buf:  # back-to-back delimiters are idle fill, not frames
                    self._decode(bytes(self._buf), out)
                    self._buf.clear()
            start = end + 1
        return out

    def _append(self, chunk: bytes) -> None:
        if self._discarding:
            return
        self._buf += chunk
        if len(self._buf) > MAX_ENCODED_BYTES:
            self._buf.clear()
            self._discarding = True
            self._error(
                FrameTooLongError(
                    f"more than {MAX_ENCODED_BYTES} bytes without a 0x00 delimiter: "
                    "dropping up to the next delimiter (garbage or wrong baud rate?)"
                )
            )

    def _decode(self, frame: bytes, out: list[Packet]) -> None:
        try:
            pkt = decode_frame(frame, version=self.version, any_version=self.any_version)
        except ProtocolError as err:
            self._error(err)
            return
        if self._last_seq is not None:
            gap = (pkt.seq - self._last_seq - 1) & 0xFFFF
            # A huge "gap" is a restart of the sender's counter (MCU reset), not 65k losses.
            if gap < 0x8000:
                self.lost_frames += gap
        self._last_seq = pkt.seq
        self.frames_ok += 1
        out.append(pkt)

    def _error(self, err: ProtocolError) -> None:
        self.errors_by_kind[type(err).__name__] += 1
        self.recent_errors.append(err)
        if self.on_error is not None:
            self.on_error(err)
