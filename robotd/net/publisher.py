"""The ZeroMQ PUB socket: ``[topic, payload]`` messages that never block the loop.

A PUB socket drops messages for a subscriber whose queue is at the high-water mark
and never blocks, which is what a pose stream wants: a slow base station loses old
poses, the robot never waits. ``CONFLATE`` is not used: it keeps one *part* of a
multipart message and would separate topics from payloads.
"""

from __future__ import annotations

import time
from typing import Any, Final

import zmq
import zmq.asyncio

from robotd.errors import ConfigError
from robotd.net.schema import encode
from robotd.resource import ClosingContext

# About 10 s of poses at 100 Hz queued per subscriber before PUB starts dropping.
PUB_SNDHWM: Final = 1000
# Unsent messages are dropped at close: a stopping daemon must not hang on a dead peer.
LINGER_MS: Final = 0


class Publisher(ClosingContext):
    """Publishes JSON payloads on one bound PUB socket.

    ``endpoint`` is a ZeroMQ endpoint to bind (``tcp://*:5556``; ``tcp://127.0.0.1:0``
    picks a free port, see :attr:`endpoint`). Raises ConfigError when the endpoint is
    malformed or already in use. Use as a context manager or call :meth:`close`.
    """

    def __init__(self, endpoint: str, *, context: zmq.asyncio.Context | None = None) -> None:
        self._ctx = context or zmq.asyncio.Context.instance()
        self._sock = self._ctx.socket(zmq.PUB)
        self._sock.setsockopt(zmq.SNDHWM, PUB_SNDHWM)
        self._sock.setsockopt(zmq.LINGER, LINGER_MS)
        # PUB never waits, so sends go through a plain shadow of the same socket: the
        # zmq.asyncio send path builds a Future per call, which at 100+ Hz is pure cost.
        self._send = zmq.Socket.shadow(self._sock.underlying).send_multipart
        try:
            self._sock.bind(endpoint)
        except zmq.ZMQError as err:
            self._sock.close()
            raise ConfigError(
                f"[net] pub_endpoint = {endpoint!r}: cannot bind ({err}); "
                "is another robotd running, or is the address malformed?"
            ) from err
        self.endpoint: str = self._sock.getsockopt_string(zmq.LAST_ENDPOINT)
        self.sent: dict[str, int] = {}
        self.dropped = 0
        self.last_send_ns: dict[str, int] = {}
        self._closed = False

    def publish(self, topic: bytes, payload: dict[str, Any]) -> None:
        """Queue one message; never waits. Counts drops instead of raising on a full queue."""
        self.publish_encoded(topic, encode(payload))

    def publish_encoded(self, topic: bytes, data: bytes) -> None:
        """:meth:`publish` for a payload already encoded (:func:`robotd.net.schema.encode`)."""
        if self._closed:
            return
        try:
            self._send([topic, data], flags=zmq.NOBLOCK)
        except zmq.Again:  # only if the HWM policy ever changes; PUB normally drops silently
            self.dropped += 1
            return
        name = topic.decode("ascii", "replace")
        self.sent[name] = self.sent.get(name, 0) + 1
        self.last_send_ns[name] = time.monotonic_ns()

    def close(self) -> None:
        """Close the socket (idempotent)."""
        if not self._closed:
            self._closed = True
            self._sock.close(linger=LINGER_MS)
