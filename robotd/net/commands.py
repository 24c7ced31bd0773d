"""The command socket: one JSON request in, one JSON reply out, never a silent drop.

Clients are REQ sockets (``request`` below, the monitor). The server side is a ROUTER
that keeps each request's envelope and answers exactly that peer, rather than a REP:
libzmq's REP mis-pairs the next reply after a peer that spoke garbage (a ZMTP/1.0
"legacy" frame stream, e.g. random bytes on the port) — that reply goes to the dead peer
and a legitimate client waits forever (tests/reliability/test_fuzz_commands.py). A message
without a REQ envelope (no empty delimiter frame) has no one to answer and is dropped.

Every request gets a reply. A malformed one (see :func:`robotd.net.schema.parse_command`)
gets ``{"v": 1, "ok": false, "error": "..."}`` and never reaches the handler, so it
changes nothing. The handler may also refuse a well-formed command by raising
CommandError (e.g. ``goto`` before ``start``); any other exception from it is a bug, is
logged, and is answered as an internal error rather than killing the socket.
"""

from __future__ import annotations

import asyncio
import json
import logging
import time
from collections.abc import Awaitable, Callable
from typing import Any, Final

import zmq
import zmq.asyncio

from robotd import untrusted_json
from robotd.errors import CommandError, ConfigError
from robotd.net.schema import (
    MAX_COMMAND_BYTES,
    Command,
    CommandLimits,
    encode,
    error_reply,
    ok_reply,
    parse_command,
)
from robotd.net.security import ClientCurve, CommandSecurity
from robotd.resource import ClosingContext

log = logging.getLogger(__name__)

# ZeroMQ itself refuses (and disconnects) a peer that sends more than this in one frame,
# so a runaway client cannot make the daemon buffer megabytes. Between MAX_COMMAND_BYTES
# and this, the request is read and answered with an error.
ZMQ_MAXMSGSIZE_BYTES: Final = 64 * 1024
LINGER_MS: Final = 0

Handler = Callable[[Command], Awaitable[dict[str, Any]]]
BeforeRequest = Callable[[], Awaitable[None]]
BUDGET_WINDOW_S: Final = 0.01  # one control period at 100 Hz
# The most serving in one turn of the event loop before the server yields to the rest of
# the loop (its other tasks, not only the control tick, which before_request protects).
TURN_MAX_S: Final = 0.001


class ServingBudget:
    """At most ``share`` of each BUDGET_WINDOW_S window spent serving requests.

    A flood keeps the event-loop thread busy request after request; even with a tick
    allowed ahead of each request, a thread that never idles keeps handing the GIL to the
    daemon's other threads and the ticks wait for it (benchmarks/RESULTS.md,
    "daemon.command_flood"). Past its share in a window the server sleeps to the window's
    end: a flood is served at a bounded rate (the base station sends a few commands a
    second), and the rest of the loop keeps the remainder.
    """

    def __init__(self, share: float, window_s: float = BUDGET_WINDOW_S) -> None:
        if not 0.0 < share <= 1.0:
            raise ValueError(f"serving share must be in (0, 1], got {share!r}")
        self.share = share
        self.window_s = window_s
        self._window_start = 0.0
        self._spent_s = 0.0
        self.pauses = 0  # times the server slept for the rest of a window

    def spent(self, now_s: float, busy_s: float) -> None:
        """Count ``busy_s`` seconds of serving that ended at ``now_s`` (monotonic s)."""
        if now_s - self._window_start >= self.window_s:
            self._window_start, self._spent_s = now_s, 0.0
        self._spent_s += busy_s

    def pause_s(self, now_s: float) -> float:
        """How long to sleep before the next request (0: go on)."""
        if self.share >= 1.0 or self._spent_s < self.share * self.window_s:
            return 0.0
        return max(0.0, self._window_start + self.window_s - now_s)


class CommandServer(ClosingContext):
    """Serves commands on a bound ROUTER socket until :meth:`close`.

    ``handler(command)`` returns the reply's extra fields (``ok`` is added); it raises
    CommandError to refuse. ``limits`` bounds the arguments (config-dependent).
    ``before_request()`` is awaited before each request is handled: the daemon lets a
    control tick that is about due run first (a request holds the loop for up to ~0.6 ms,
    a ``status`` the longest), so a flood of requests cannot push the ticks late.
    ``serving_share``: the most of the loop's time requests may take (ServingBudget).
    ``on_exchange(request_frames, reply)`` is called after each reply (the match log); what
    it raises is logged, never passed on.
    Raises ConfigError when the endpoint cannot be bound.
    """

    def __init__(
        self,
        endpoint: str,
        handler: Handler,
        *,
        limits: CommandLimits | None = None,
        context: zmq.asyncio.Context | None = None,
        security: CommandSecurity | None = None,
        before_request: BeforeRequest | None = None,
        serving_share: float = 1.0,
        on_exchange: Callable[[list[bytes], bytes], None] | None = None,
    ) -> None:
        self._handler = handler
        self._on_exchange = on_exchange
        self._before_request = before_request
        self.budget = ServingBudget(serving_share)
        self._limits = limits or CommandLimits()
        self._ctx = context or zmq.asyncio.Context.instance()
        # Who may command the robot (security.py): by default loopback only; a network
        # endpoint needs CURVE keys, else ConfigError before anything is bound.
        self.security = security or CommandSecurity()
        self._sock = self._ctx.socket(zmq.ROUTER)  # REQ-compatible; see the module docstring
        self._sock.setsockopt(zmq.LINGER, LINGER_MS)
        self._sock.setsockopt(zmq.MAXMSGSIZE, ZMQ_MAXMSGSIZE_BYTES)
        try:
            self.security.prepare(self._sock, endpoint)
            self._sock.bind(endpoint)
            self.endpoint: str = self._sock.getsockopt_string(zmq.LAST_ENDPOINT)
            self.security.check_bound(self.endpoint)
        except zmq.ZMQError as err:
            self._close_all()
            raise ConfigError(
                f"[net] cmd_endpoint = {endpoint!r}: cannot bind ({err}); "
                "is another robotd running, or is the address malformed?"
            ) from err
        except BaseException:
            self._close_all()
            raise
        self.served = 0
        self.refused = 0
        self.spurious_wakeups = 0
        self.bad_envelopes = 0
        self.internal_errors = 0  # requests answered "internal error" (a bug: see _reply_to)
        self.send_failures = 0
        self._closed = False

    async def serve(self) -> None:
        """Answer requests forever (cancel the task to stop).

        Requests already queued are served in one turn of the event loop, up to
        TURN_MAX_S of serving; then the server yields, and once the serving budget is
        spent it sleeps out the rest of the window. zmq.asyncio hands out queued messages
        without suspending, so a client that pipelines thousands of requests would
        otherwise hold the loop (and the 100 Hz control loop) for the whole backlog; and
        a server that yielded after every request would answer a backlog at one request
        per turn of a busy loop (tens a second on a loaded host), however cheap each is.
        ``before_request`` still runs before each one, so a control tick that is about
        due runs first.
        A spurious EAGAIN on receive (the socket's fd woke for a peer that then failed
        its handshake, e.g. raw TCP garbage) is not a failure: nothing was received.
        """
        turn_start = time.monotonic()
        while True:
            try:
                frames = await self._sock.recv_multipart()
            except zmq.Again:
                self.spurious_wakeups += 1
                await asyncio.sleep(0)
                continue
            envelope, parts = _split_envelope(frames)
            if envelope is None:
                self.bad_envelopes += 1  # not a REQ peer: nobody to answer
                await asyncio.sleep(0)
                continue
            if self._before_request is not None:
                await self._before_request()
            t0 = time.monotonic()
            reply = await self._reply_to(parts)
            if self._on_exchange is not None:
                try:
                    self._on_exchange(parts, reply)
                except Exception:
                    log.exception("the command exchange hook failed")
            try:
                # ROUTER never blocks: a reply to a peer that is gone (or not reading) is
                # dropped by libzmq, not raised.
                await self._sock.send_multipart([*envelope, reply])
            except zmq.ZMQError as err:  # e.g. a routing id that libzmq no longer knows
                self.send_failures += 1
                log.warning("reply to a command peer not sent: %s", err)
            now = time.monotonic()
            self.budget.spent(now, now - t0)
            pause_s = self.budget.pause_s(now)
            if pause_s > 0.0:
                self.budget.pauses += 1
            elif now - turn_start < TURN_MAX_S and self._queued():
                continue  # the next request is here already: serve it in this turn
            await asyncio.sleep(pause_s)
            turn_start = time.monotonic()

    def _queued(self) -> bool:
        """Whether a request is waiting on the socket (a receive would not suspend)."""
        events = self._sock.getsockopt(zmq.EVENTS)  # an int for this option
        return isinstance(events, int) and bool(events & zmq.POLLIN)

    async def _reply_to(self, parts: list[bytes]) -> bytes:
        """The encoded reply to one request, whatever it was: nothing a peer sends may end
        :meth:`serve` (its task restarting would hold the motors and leave the socket
        unanswered). :meth:`handle_request` already catches what parsing, validation and
        the handler raise; this is the net under it, counted so that a test sees it."""
        try:
            return await self.handle_request(parts)
        except asyncio.CancelledError:
            raise
        except Exception as err:
            self.internal_errors += 1
            log.exception("command request could not be handled")
            return encode(error_reply(f"internal error: {type(err).__name__}"))

    async def handle_request(self, parts: list[bytes]) -> bytes:
        """The encoded reply to one request (its frames as received); never raises but on
        cancel. Each reply is encoded once (a ``status`` reply is ~2 kB of JSON)."""
        if len(parts) != 1:
            total = sum(len(p) for p in parts)
            self.refused += 1
            if total > MAX_COMMAND_BYTES:
                return encode(
                    error_reply(f"command is {total} bytes; the limit is {MAX_COMMAND_BYTES}")
                )
            return encode(
                error_reply(f"command must be one frame of JSON, got {len(parts)} frames")
            )
        try:
            command = parse_command(parts[0], self._limits)
        except CommandError as err:
            self.refused += 1
            return encode(error_reply(str(err)))
        try:
            fields = await self._handler(command)
        except CommandError as err:
            self.refused += 1
            return encode(error_reply(f"{command.name}: {err}"))
        except asyncio.CancelledError:
            raise
        except Exception as err:  # a bug in a handler must not take the socket down
            log.exception("command %s failed inside the daemon", command.name)
            self.refused += 1
            self.internal_errors += 1
            return encode(error_reply(f"{command.name}: internal error: {err!r}"))
        self.served += 1
        try:
            return encode(ok_reply(**fields))
        except (TypeError, ValueError) as err:
            log.error("reply to %s is not JSON-serialisable: %s", command.name, err)
            self.internal_errors += 1
            return encode(error_reply(f"{command.name}: internal error: reply not serialisable"))

    def close(self) -> None:
        """Close the socket and stop its authenticator (idempotent)."""
        if not self._closed:
            self._closed = True
            self._close_all()

    def _close_all(self) -> None:
        self._sock.close(linger=LINGER_MS)
        self.security.close()


def _split_envelope(frames: list[bytes]) -> tuple[list[bytes] | None, list[bytes]]:
    """(the routing envelope up to and including the empty delimiter, the request frames).

    ``(None, frames)`` when there is no delimiter after the ROUTER's routing id.
    """
    for i in range(1, len(frames)):
        if frames[i] == b"":
            return frames[: i + 1], frames[i + 1 :]
    return None, frames


SEND_RETRY_S: Final = 0.005


async def send_when_ready(sock: zmq.asyncio.Socket, data: bytes) -> None:
    """Send ``data`` as soon as the socket takes it, trying again every SEND_RETRY_S.

    A fresh REQ socket can refuse a send (EAGAIN) until its connection is set up; pyzmq
    then waits for the socket's edge-triggered file descriptor to say "writable", and a
    test once waited on that for 16 minutes (CURVE client, loaded machine: the edge is
    likely to have come before the wait was registered; not proven). Polling cannot miss it.
    """
    while True:
        try:
            await sock.send(data, flags=zmq.DONTWAIT)
            return
        except zmq.Again:
            await asyncio.sleep(SEND_RETRY_S)


async def request(
    endpoint: str,
    command: dict[str, Any] | bytes,
    *,
    timeout_s: float = 2.0,
    context: zmq.asyncio.Context | None = None,
    curve: ClientCurve | None = None,
) -> dict[str, Any]:
    """Client side: send one command to ``endpoint`` and return the decoded reply.

    Raises TimeoutError when the exchange, send and reply, takes longer than ``timeout_s``
    (also what a robot that refuses our CURVE key looks like), and UntrustedJsonError
    (a ValueError) when the reply is not a JSON object. A fresh REQ socket per call
    keeps a lost reply from wedging the REQ state machine. ``curve``: this client's keys
    for a CURVE robot.
    """
    ctx = context or zmq.asyncio.Context.instance()
    sock = ctx.socket(zmq.REQ)
    sock.setsockopt(zmq.LINGER, LINGER_MS)
    try:
        if curve is not None:
            curve.apply(sock)
        sock.connect(endpoint)
        data = command if isinstance(command, bytes) else json.dumps(command).encode("utf-8")
        async with asyncio.timeout(timeout_s):  # the send too: it may wait for a peer
            await send_when_ready(sock, data)
            raw = await sock.recv()
    finally:
        sock.close(linger=LINGER_MS)
    reply = untrusted_json.loads(raw, what=f"reply from {endpoint}")
    if not isinstance(reply, dict):
        raise untrusted_json.UntrustedJsonError(
            f"reply from {endpoint} is not a JSON object: {type(reply).__name__}"
        )
    return reply
