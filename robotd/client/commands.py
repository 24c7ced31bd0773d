"""Commands to a robot's command socket from base-station code: one at a time, a fresh REQ
socket per request, a deadline on each.

A REQ socket that sent a request and never got the reply is stuck for good, so every
request uses a fresh one with a timeout, and a robot that comes back answers the very next
request. With CURVE keys (robotd.net.security.ClientCurve) for a robot whose command
socket requires them (docs/SECURITY.md).
"""

from __future__ import annotations

import asyncio
import json
from typing import Any, Final

import zmq
import zmq.asyncio

from robotd.client.messages import (
    BadMessageError,
    check_connect_endpoint,
    check_reply,
    decode_json,
)
from robotd.errors import RobotdError
from robotd.net.commands import send_when_ready
from robotd.net.security import ClientCurve

COMMAND_TIMEOUT_S: Final = 1.5  # seconds a robot has to answer one command


class RobotUnreachableError(RobotdError):
    """A robot's command socket gave no (valid) reply in time."""


class CommandClient:
    """Sends one command at a time to a daemon's command socket; a fresh REQ per request.

    ``request`` returns the daemon's reply (``{"ok": true, ...}`` or ``{"ok": false,
    "error": ...}``) and raises RobotUnreachableError when there is no valid reply within
    ``timeout_s`` seconds. Requests are serialised so that start-then-stop arrive in order.
    ``curve``: this monitor's keys for a robot whose command socket uses CURVE
    (docs/SECURITY.md); such a robot never answers a request without them.
    """

    def __init__(
        self,
        endpoint: str,
        *,
        ctx: zmq.asyncio.Context,
        timeout_s: float = COMMAND_TIMEOUT_S,
        curve: ClientCurve | None = None,
    ) -> None:
        check_connect_endpoint(endpoint)
        self.endpoint = endpoint
        self.timeout_s = timeout_s
        self.curve = curve
        self._ctx = ctx
        self._lock = asyncio.Lock()
        self.n_sent = 0
        self.n_failed = 0

    async def request(self, cmd: dict[str, Any], timeout_s: float | None = None) -> dict[str, Any]:
        """Send ``cmd`` and return the checked reply; see the class docstring for errors.
        ``timeout_s``: this request's deadline (default the client's ``timeout_s``)."""
        timeout = self.timeout_s if timeout_s is None else timeout_s
        async with self._lock:
            self.n_sent += 1
            sock = self._ctx.socket(zmq.REQ)
            sock.setsockopt(zmq.LINGER, 0)  # an unanswered request must not hold up exit
            try:
                if self.curve is not None:
                    self.curve.apply(sock)
                sock.connect(self.endpoint)
                try:
                    async with asyncio.timeout(timeout):  # the send may wait too
                        await send_when_ready(sock, json.dumps(cmd).encode("utf-8"))
                        raw = await sock.recv()
                except TimeoutError:
                    raise RobotUnreachableError(
                        f"no reply from {self.endpoint} within {timeout:g} s to "
                        f"{cmd.get('cmd')!r} (is robotd running there, and does its "
                        f"net.cmd_endpoint listen on an address this machine can reach? "
                        f"{self._curve_hint()})"
                    ) from None
                try:
                    return check_reply(decode_json(raw, "reply"))
                except BadMessageError as err:
                    raise RobotUnreachableError(f"{self.endpoint} answered badly: {err}") from err
            except RobotUnreachableError:
                self.n_failed += 1
                raise
            except zmq.ZMQError as err:
                self.n_failed += 1
                raise RobotUnreachableError(f"cannot talk to {self.endpoint}: {err}") from err
            finally:
                sock.close()

    def _curve_hint(self) -> str:
        # A CURVE handshake that fails looks exactly like silence to a REQ socket.
        if self.curve is None:
            return "a robot with CURVE keys answers only --curve-client-key/--curve-server-key"
        return (
            "with CURVE: is this monitor's public key in the robot's cmd_curve_clients, "
            "and is --curve-server-key that robot's server.key?"
        )
