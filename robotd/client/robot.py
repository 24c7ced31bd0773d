"""One robot from base-station code: its streams as typed messages, its command socket.

    import asyncio
    from robotd.client import Pose, RobotClient

    async def main() -> None:
        async with RobotClient("tcp://robot1.local:5556") as robot:
            print(await robot.command({"cmd": "status"}, timeout_s=1.0))
            async for msg in robot.messages("pose", "truth"):
                if isinstance(msg, Pose):
                    print(f"{msg.x:.2f} {msg.y:.2f} m, source {msg.source}")

    asyncio.run(main())

The stream is a ZeroMQ SUB socket (it re-dials a robot that went away; ZMTP heartbeats
notice one that vanished without closing its connection). A message that breaks the
contract (robotd/net/messages.schema.json) is counted in :attr:`RobotClient.bad` and
skipped, never half-read. Commands go through
:class:`~robotd.client.commands.CommandClient`: one at a time, each with its deadline;
``curve`` holds this machine's keys for a robot whose command socket needs them.
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from dataclasses import dataclass
from types import TracebackType
from typing import Any, Final

import zmq
import zmq.asyncio

from robotd.client.commands import COMMAND_TIMEOUT_S, CommandClient
from robotd.client.messages import (
    BadMessageError,
    check_connect_endpoint,
    check_health,
    check_pose,
    check_truth,
    decode_json,
    derive_command_endpoint,
)
from robotd.net.security import ClientCurve

MAX_MESSAGE_BYTES: Final = 1 << 20  # a pose is ~300 B, a health message a few kB
# ZMTP heartbeats, so that a robot that drops off the Wi-Fi (no FIN) is re-dialled.
HEARTBEAT_IVL_MS: Final = 1000
HEARTBEAT_TIMEOUT_MS: Final = 3000
RECONNECT_IVL_MS: Final = 100
RECONNECT_IVL_MAX_MS: Final = 1000
TOPICS: Final = ("pose", "health", "truth")


def stream_socket(ctx: zmq.asyncio.Context, topics: tuple[str, ...]) -> zmq.asyncio.Socket:
    """A SUB socket for a robot's ``topics`` (not yet connected): no linger, ZMTP
    heartbeats, quick re-dials, and a peer that sends a frame over MAX_MESSAGE_BYTES
    dropped instead of buffered."""
    sock = ctx.socket(zmq.SUB)
    sock.setsockopt(zmq.LINGER, 0)
    sock.setsockopt(zmq.RECONNECT_IVL, RECONNECT_IVL_MS)
    sock.setsockopt(zmq.RECONNECT_IVL_MAX, RECONNECT_IVL_MAX_MS)
    sock.setsockopt(zmq.HEARTBEAT_IVL, HEARTBEAT_IVL_MS)
    sock.setsockopt(zmq.HEARTBEAT_TIMEOUT, HEARTBEAT_TIMEOUT_MS)
    sock.setsockopt(zmq.MAXMSGSIZE, MAX_MESSAGE_BYTES)
    for t in topics:
        sock.setsockopt(zmq.SUBSCRIBE, t.encode())
    return sock


@dataclass(frozen=True)
class Pose:
    """The fused estimate: x, y in m and vx, vy in m/s (field frame F), theta in rad (CCW
    from +x_f), omega in rad/s; ``cov`` the 3x3 covariance of (x, y, theta) row-major;
    ``t`` wall-clock unix s; ``source`` what last moved it; ``cell``/``cell_p`` the CNN's."""

    robot: str
    seq: int
    t: float
    x: float
    y: float
    theta: float
    vx: float
    vy: float
    omega: float
    cov: tuple[float, ...]
    source: str
    cell: int | None
    cell_p: float | None

    @classmethod
    def from_message(cls, msg: dict[str, Any]) -> Pose:
        """From a checked ``pose`` message (:func:`robotd.client.messages.check_pose`)."""
        return cls(
            msg["robot"], msg["seq"], float(msg["t"]), float(msg["x"]), float(msg["y"]),
            float(msg["theta"]), float(msg["vx"]), float(msg["vy"]), float(msg["omega"]),
            tuple(float(c) for c in msg["cov"]), msg["source"], msg.get("cell"),
            None if msg.get("cell_p") is None else float(msg["cell_p"]),
        )  # fmt: skip


@dataclass(frozen=True)
class Truth:
    """Where the robot really is (the simulator's world, ``source`` "sim", or a global
    camera, "global_camera"): x, y in m, theta in rad, ``t`` wall-clock unix s."""

    robot: str
    seq: int
    t: float
    x: float
    y: float
    theta: float
    source: str

    @classmethod
    def from_message(cls, msg: dict[str, Any]) -> Truth:
        """From a checked ``truth`` message (:func:`robotd.client.messages.check_truth`)."""
        return cls(
            msg["robot"], msg["seq"], float(msg["t"]), float(msg["x"]), float(msg["y"]),
            float(msg["theta"]), msg["source"],
        )  # fmt: skip


@dataclass(frozen=True)
class Health:
    """The robot's health: overall ``state`` (ok, degraded, failed), the ``status`` line,
    and each component's state, rates, latencies and faults as the daemon sent them."""

    robot: str
    seq: int
    t: float
    state: str
    status: str
    components: dict[str, Any]
    message: dict[str, Any]  # the whole checked message (motion, uptime, ...)

    @classmethod
    def from_message(cls, msg: dict[str, Any]) -> Health:
        """From a checked ``health`` message (:func:`robotd.client.messages.check_health`)."""
        comps = msg.get("components")
        return cls(
            msg["robot"], int(msg.get("seq", 0)), float(msg.get("t") or 0.0),
            str(msg.get("state", "")), str(msg.get("status", "")),
            comps if isinstance(comps, dict) else {}, msg,
        )  # fmt: skip


Message = Pose | Health | Truth


def parse_message(topic: bytes | str, payload: bytes) -> Message:
    """One ``[topic, payload]`` of a robot's stream as a typed message.

    Raises BadMessageError naming what is wrong (also for a topic this client does not
    read: cnn, markers).
    """
    name = topic.decode("utf-8", "replace") if isinstance(topic, bytes) else topic
    value = decode_json(payload, f"{name} payload")
    if name == "pose":
        return Pose.from_message(check_pose(value))
    if name == "truth":
        return Truth.from_message(check_truth(value))
    if name == "health":
        return Health.from_message(check_health(value))
    raise BadMessageError(f"topic {name!r:.40} is not one this client reads ({', '.join(TOPICS)})")


class RobotClient:
    """One robot: ``pub_endpoint`` its PUB (``tcp://HOST:5556``), ``cmd_endpoint`` its
    command socket (default: the same host, the next port). An async context manager."""

    def __init__(
        self,
        pub_endpoint: str,
        cmd_endpoint: str | None = None,
        *,
        curve: ClientCurve | None = None,
        command_timeout_s: float = COMMAND_TIMEOUT_S,
        context: zmq.asyncio.Context | None = None,
    ) -> None:
        check_connect_endpoint(pub_endpoint)
        self.pub_endpoint = pub_endpoint
        self.cmd_endpoint = cmd_endpoint or derive_command_endpoint(pub_endpoint)
        self._ctx = context or zmq.asyncio.Context()
        self._own_ctx = context is None
        self.commands = CommandClient(
            self.cmd_endpoint, ctx=self._ctx, timeout_s=command_timeout_s, curve=curve
        )
        self.bad = 0  # stream messages refused (BadMessageError), skipped
        self.last_error: str | None = None

    async def __aenter__(self) -> RobotClient:
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Close the sockets (and the context, if this client made it)."""
        if self._own_ctx:
            self._ctx.destroy(linger=0)

    async def command(
        self, cmd: dict[str, Any], *, timeout_s: float | None = None
    ) -> dict[str, Any]:
        """Send ``cmd`` (``{"cmd": name, ...}``) and return the robot's reply
        (``{"ok": true, ...}`` or ``{"ok": false, "error": ...}``).

        Raises RobotUnreachableError when no valid reply came within ``timeout_s`` (default
        the client's ``command_timeout_s``).
        """
        return await self.commands.request(cmd, timeout_s)

    async def messages(self, *topics: str) -> AsyncIterator[Message]:
        """The robot's ``topics`` (default pose and health) as typed messages, until the
        caller stops iterating; bad ones are counted in :attr:`bad` and skipped."""
        wanted = topics or ("pose", "health")
        for t in wanted:
            if t not in TOPICS:
                raise ValueError(f"topic {t!r} is not one of {', '.join(TOPICS)}")
        sock = stream_socket(self._ctx, wanted)
        try:
            sock.connect(self.pub_endpoint)
            while True:
                parts = await sock.recv_multipart()
                if len(parts) != 2 or parts[0].decode("utf-8", "replace") not in wanted:
                    continue  # a prefix match ("pose_debug") or not [topic, payload]
                try:
                    yield parse_message(parts[0], parts[1])
                except BadMessageError as err:
                    self.bad += 1
                    self.last_error = str(err)
        finally:
            sock.close()
