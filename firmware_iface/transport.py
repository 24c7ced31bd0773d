"""How McuLink reaches the port: pyserial-asyncio-fast by default, injectable for tests.

pyserial-asyncio-fast (a maintained fork of pyserial-asyncio, used by Home Assistant's
serial integrations) gives an asyncio Transport over pyserial: reads and writes on the
non-blocking fd from the event loop (add_reader/add_writer), open and close in an
executor. It needs a real fd: a serial device or a pty, not pyserial's ``loop://``.
"""

from __future__ import annotations

import asyncio
import errno
from collections.abc import Awaitable, Callable
from typing import Any, Protocol

import serial
import serial_asyncio_fast

from firmware_iface.errors import LinkError
from robotd.errors import DeviceNotFoundError, DevicePermissionError


class _LinkCallbacks(Protocol):
    def _on_data(self, data: bytes) -> None: ...
    def _on_lost(self, exc: Exception | None) -> None: ...


TransportFactory = Callable[
    [asyncio.AbstractEventLoop, Callable[[], asyncio.Protocol], str, int],
    Awaitable[tuple[asyncio.Transport, asyncio.Protocol]],
]


async def open_serial(
    loop: asyncio.AbstractEventLoop,
    protocol_factory: Callable[[], asyncio.Protocol],
    port: str,
    baud: int,
) -> tuple[asyncio.Transport, asyncio.Protocol]:
    """Default transport: pyserial-asyncio-fast on ``port`` (raw 8N1, no flow control)."""
    try:
        transport, protocol = await serial_asyncio_fast.create_serial_connection(
            loop, protocol_factory, port, baudrate=baud
        )
    except serial.SerialException as err:
        code = getattr(err, "errno", None)
        if code == errno.ENOENT:
            raise DeviceNotFoundError(
                f"serial port {port} does not exist (MCU unplugged? udev rule missing?)"
            ) from err
        if code in (errno.EACCES, errno.EPERM):
            raise DevicePermissionError(
                f"no permission to open {port}: add the service user to group dialout"
            ) from err
        raise LinkError(f"cannot open serial port {port}: {err}") from err
    ser: Any = transport.get_extra_info("serial")
    if ser is not None:
        ser.reset_input_buffer()  # stale bytes from before we opened are not telemetry
    return transport, protocol


class LinkProtocol(asyncio.Protocol):
    def __init__(self, link: _LinkCallbacks) -> None:
        self.link = link
        self.lost = asyncio.Event()

    def data_received(self, data: bytes) -> None:
        self.link._on_data(data)

    def connection_lost(self, exc: Exception | None) -> None:
        self.lost.set()
        self.link._on_lost(exc)
