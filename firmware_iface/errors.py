"""Errors of the MCU protocol and link, inside robotd's one exception tree.

Every malformed frame the decoder meets raises (or, in the streaming decoder, reports)
exactly one :class:`ProtocolError` subclass whose message says what was wrong with the
frame and, where it helps, what to do. Link-level faults (port missing, handshake failed,
link down) are :class:`LinkError`s. Both are :class:`robotd.errors.HardwareError`s, so the
daemon degrades, reports and retries instead of refusing to start.
"""

from __future__ import annotations

from robotd.errors import HardwareError


class ProtocolError(HardwareError):
    """A frame (or a message to encode) breaks PROTOCOL.md."""


class FramingError(ProtocolError):
    """The bytes between two 0x00 delimiters are not valid COBS."""


class FrameTooLongError(ProtocolError):
    """More bytes arrived without a 0x00 delimiter than any valid frame can have."""


class LengthError(ProtocolError):
    """The frame is shorter than header + CRC, or its body has the wrong size for its type."""


class CrcError(ProtocolError):
    """The CRC-16 in the frame does not match its header and body (bit errors, lost bytes)."""


class VersionError(ProtocolError):
    """The frame's protocol version is not the one this codec speaks.

    ``version`` is the version found in the frame, so a handshake can say which firmware
    is on the other end.
    """

    def __init__(self, message: str, version: int) -> None:
        super().__init__(message)
        self.version = version


class UnknownTypeError(ProtocolError):
    """The frame's message type is not defined in this protocol version."""


class FieldError(ProtocolError, ValueError):
    """A field value is outside what PROTOCOL.md allows (NaN speed, int out of range, ...).

    Raised when encoding a message the wire cannot carry and when a decoded frame carries
    a value the receiver must not act on.
    """


class LinkError(HardwareError):
    """The serial link to the MCU is not usable right now."""


class LinkDownError(LinkError):
    """A send was attempted while the link is not connected (or was closed)."""


class HandshakeError(LinkError):
    """The MCU did not answer the identity request, or answered something unusable."""


class VersionMismatchError(HandshakeError):
    """The MCU speaks another protocol version: flash firmware that matches this host."""
