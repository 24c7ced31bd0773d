"""One robot as the base station sees it: its pose/health stream and its command socket.

Reconnection is ZeroMQ's job on the stream (a SUB socket re-dials a PUB that went away,
and ZMTP heartbeats notice a peer that vanished without closing its TCP connection); the
link only watches how old the last message is. On the command side a REQ socket that
sent a request and never got the reply is stuck for good, so every request uses a fresh
REQ socket with a timeout, and a robot that comes back answers the very next request.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Final

import zmq
import zmq.asyncio

from robotd.client.commands import COMMAND_TIMEOUT_S, CommandClient, RobotUnreachableError
from robotd.client.messages import (
    HEALTH_TOPIC,
    POSE_TOPIC,
    TRUTH_TOPIC,
    BadMessageError,
    check_connect_endpoint,
    check_health,
    check_pose,
    check_truth,
    decode_json,
)
from robotd.client.robot import stream_socket
from robotd.net.security import ClientCurve

log = logging.getLogger(__name__)

# Pose comes at 100 Hz and health at >= 1 Hz (const.POSE_RATE_HZ, HEALTH_RATE_HZ): one
# second without either is a robot in trouble; three is a robot gone.
LINK_STALE_S: Final = 1.0
LINK_OFFLINE_S: Final = 3.0
# A daemon answers a command within its control period (10 ms); 1.5 s covers Wi-Fi.
STATUS_POLL_PERIOD_S: Final = 2.0
MAX_EVENTS: Final = 50


@dataclass
class LinkStats:
    """Counters of one link, for the page and for tests."""

    n_pose: int = 0
    n_health: int = 0
    n_truth: int = 0
    n_bad: int = 0
    n_other: int = 0
    n_restarts: int = 0


@dataclass
class RobotLink:
    """One robot: ``pub_endpoint`` (its PUB, pose + health) and ``cmd_endpoint`` (its command socket).

    ``version`` grows on every change the page should see; ``events`` keeps the latest
    operator-facing messages (``{"level", "text", "t"}``, t in unix s).
    ``clock`` is monotonic seconds (injectable for tests).
    """

    link_id: str
    pub_endpoint: str
    cmd_endpoint: str
    ctx: zmq.asyncio.Context
    clock: Callable[[], float] = time.monotonic
    command_timeout_s: float = COMMAND_TIMEOUT_S
    curve: ClientCurve | None = None
    name: str | None = None
    pose: dict[str, Any] | None = None
    pose_rx_s: float | None = None
    health: dict[str, Any] | None = None
    health_rx_s: float | None = None
    truth: dict[str, Any] | None = None  # the robot's true pose, where something publishes it
    status: dict[str, Any] | None = None
    status_error: str | None = None
    pose_version: int = 0
    version: int = 0
    stats: LinkStats = field(default_factory=LinkStats)
    events: deque[dict[str, Any]] = field(default_factory=lambda: deque(maxlen=MAX_EVENTS))
    n_events: int = 0

    def __post_init__(self) -> None:
        check_connect_endpoint(self.pub_endpoint)
        self.commands = CommandClient(
            self.cmd_endpoint, ctx=self.ctx, timeout_s=self.command_timeout_s, curve=self.curve
        )
        self._last_state = "waiting"

    # --- state -----------------------------------------------------------------------
    def last_rx_s(self) -> float | None:
        """Monotonic time (s) of the newest valid message, or None before the first."""
        times = [t for t in (self.pose_rx_s, self.health_rx_s) if t is not None]
        return max(times) if times else None

    def state(self) -> str:
        """``waiting`` (nothing yet), ``online``, ``stale`` (> 1 s quiet) or ``offline`` (> 3 s)."""
        last = self.last_rx_s()
        if last is None:
            return "waiting"
        age = self.clock() - last
        if age > LINK_OFFLINE_S:
            return "offline"
        if age > LINK_STALE_S:
            return "stale"
        return "online"

    def check_state(self) -> str:
        """The state, logging an event when it changed since the last call."""
        now_state = self.state()
        if now_state != self._last_state:
            level = "info" if now_state == "online" else "error"
            self.event(level, f"{self.label}: {self._last_state} -> {now_state}")
            self._last_state = now_state
        return now_state

    @property
    def label(self) -> str:
        """The robot's name once known, else its endpoint."""
        return self.name or self.pub_endpoint

    def event(self, level: str, text: str) -> None:
        """Record an operator-facing message (``level`` is info or error) and log it."""
        self.events.append({"level": level, "text": text, "t": time.time()})
        self.n_events += 1
        self.version += 1
        (log.info if level == "info" else log.warning)("%s", text)

    def summary(self) -> dict[str, Any]:
        """What the page needs about this link (JSON-able)."""
        last = self.last_rx_s()
        return {
            "id": self.link_id,
            "pub": self.pub_endpoint,
            "cmd": self.cmd_endpoint,
            "curve": self.curve is not None,
            "name": self.name,
            "state": self.state(),
            "age_s": None if last is None else round(self.clock() - last, 3),
            "health": self.health,
            "status": self.status,
            "status_error": self.status_error,
            "stats": vars(self.stats).copy(),
        }

    # --- the stream ------------------------------------------------------------------
    def handle(self, topic: bytes, payload: bytes) -> None:
        """Take one ``[topic, payload]`` message: check it, keep it, or record why not."""
        try:
            if topic == POSE_TOPIC:
                pose = check_pose(decode_json(payload, "pose payload"))
                if self.pose is not None and pose["seq"] < self.pose["seq"]:
                    self.stats.n_restarts += 1
                    self.event(
                        "info",
                        f"{pose['robot']}: restarted (seq {self.pose['seq']} -> {pose['seq']})",
                    )
                self.pose, self.pose_rx_s = pose, self.clock()
                self.name = pose["robot"]
                self.stats.n_pose += 1
                self.pose_version += 1
            elif topic == TRUTH_TOPIC:
                self.truth = check_truth(decode_json(payload, "truth payload"))
                self.stats.n_truth += 1  # it goes to the page with the next pose
            elif topic == HEALTH_TOPIC:
                self.health = check_health(decode_json(payload, "health payload"))
                self.health_rx_s = self.clock()
                self.name = self.health["robot"]
                self.stats.n_health += 1
                self.version += 1
            else:  # a prefix match of the subscription, e.g. "pose_debug": not ours
                self.stats.n_other += 1
        except BadMessageError as err:
            self.stats.n_bad += 1
            # One bad publisher can send 100 of these a second: tell the operator about
            # the first and then every 100th, counting all of them.
            if self.stats.n_bad == 1 or self.stats.n_bad % 100 == 0:
                self.event(
                    "error",
                    f"{self.label}: bad {topic.decode(errors='replace')} message "
                    f"(#{self.stats.n_bad}): {err}",
                )

    async def run_stream(self) -> None:
        """Subscribe to pose, health and truth until cancelled; ZeroMQ re-dials a lost robot."""
        sock = stream_socket(self.ctx, ("pose", "health", "truth"))
        try:
            sock.connect(self.pub_endpoint)
            while True:
                parts = await sock.recv_multipart()
                if len(parts) != 2:
                    self.stats.n_bad += 1
                    self.event(
                        "error",
                        f"{self.label}: message with {len(parts)} parts (want [topic, payload])",
                    )
                    continue
                self.handle(parts[0], parts[1])
        finally:
            sock.close()

    async def run_status_poll(self, period_s: float = STATUS_POLL_PERIOD_S) -> None:
        """Ask ``status`` every ``period_s`` seconds, so the page shows if commands get through."""
        while True:
            await self.poll_status()
            await asyncio.sleep(period_s)

    async def poll_status(self) -> None:
        """One ``status`` request; keeps the reply or the reason there was none."""
        reply: dict[str, Any] | None
        try:
            reply = await self.commands.request({"cmd": "status"})
        except RobotUnreachableError as err:
            error: str | None = str(err)
            reply = None
        else:
            error = None if reply["ok"] else f"status refused: {reply['error']}"
            # pose and health come on the stream anyway: keep the page's link messages small
            reply = {k: v for k, v in reply.items() if k not in ("pose", "health")}
        if error != self.status_error:
            if error is not None:
                self.event("error", f"{self.label}: {error}")
            elif self.status_error is not None:
                self.event("info", f"{self.label}: command socket reachable again")
        self.status, self.status_error = reply, error
        self.version += 1

    async def command(self, cmd: dict[str, Any]) -> dict[str, Any]:
        """Send one operator command; reply dict, or RobotUnreachableError (see CommandClient)."""
        return await self.commands.request(cmd)
