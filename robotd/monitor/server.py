"""The base-station web server: robots' streams in, one WebSocket per open page out.

Server -> page messages (JSON text frames):

- ``hello``: ``{"type": "hello", "map": {...}, "links": [summary...], "poses": {id: pose},
  "truths": {id: truth}, "events": [...], "trail_s": s}`` once per connection;
- ``poses``: ``{"type": "poses", "poses": {link_id: pose}, "truths": {link_id: truth}}``
  at most ``push_rate_hz`` (``truths``: the robots whose true pose is published, e.g. by
  ``robotd sim``; the page draws it as a ghost);
- ``link``: ``{"type": "link", "link": summary, "events": [new events]}`` on any change;
- ``reply``: ``{"type": "reply", "id", "link", "cmd", "ok", "reply" | "error"}`` to the
  page that sent the command.

Page -> server: ``{"type": "command", "id": n, "link": link_id, "cmd": {"cmd": ...}}``.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import json
import logging
import time
from collections.abc import Awaitable, Callable, Coroutine, Sequence
from pathlib import Path
from typing import Any, Final
from urllib.parse import urlsplit

import zmq.asyncio
from aiohttp import WSMsgType, web

from robotd.client.commands import RobotUnreachableError
from robotd.client.messages import BadMessageError, check_command, decode_json
from robotd.errors import RobotdError
from robotd.monitor.links import STATUS_POLL_PERIOD_S, RobotLink
from robotd.monitor.maps import map_for
from robotd.net.security import ClientCurve

log = logging.getLogger(__name__)

STATIC_DIR: Final = Path(__file__).with_name("static")
# 30 Hz is as fast as anyone reads a map; the stream itself runs at 100 Hz.
PUSH_RATE_HZ: Final = 30.0
TRAIL_S: Final = 15.0
SEND_TIMEOUT_S: Final = 2.0  # a page that cannot take a frame in this long is dropped
RESTART_BACKOFF_MIN_S: Final = 0.1
RESTART_BACKOFF_MAX_S: Final = 5.0
MAX_WS_MESSAGE_BYTES: Final = 64 * 1024
# No scripts or styles from anywhere but this server; nothing inline.
CONTENT_SECURITY_POLICY: Final = (
    "default-src 'self'; img-src 'self' data:; connect-src 'self'; frame-ancestors 'none'"
)


_CONTENT_TYPES: Final = {
    ".html": "text/html",
    ".js": "text/javascript",
    ".css": "text/css",
    ".svg": "image/svg+xml",
}


@functools.cache
def static_files() -> dict[str, tuple[bytes, str]]:
    """The page's files, read once: a few kB, served from memory (no disk I/O on the loop)."""
    return {
        p.name: (p.read_bytes(), _CONTENT_TYPES[p.suffix])
        for p in sorted(STATIC_DIR.iterdir())
        if p.suffix in _CONTENT_TYPES
    }


def _dumps(obj: Any) -> str:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False)


class MonitorServer:
    """Serves the map page for ``robots``: a list of ``(pub_endpoint, cmd_endpoint)``.

    The page draws ``map_data`` (robotd.monitor.maps) if given, else
    ``map_for(map_preset, markers)``. ``curves``: per robot, in the same order, the CURVE
    keys for its command socket (None: plain); shorter than ``robots`` = plain for the rest.

    Use as an async context manager (or ``start()`` / ``close()``); ``url`` is the page's
    address once started (``port=0`` picks a free port). Raises RobotdError when the
    address cannot be bound, ConfigError for a bad endpoint and ValueError for an
    unknown map.
    """

    def __init__(
        self,
        robots: Sequence[tuple[str, str]],
        *,
        map_preset: str = "krsbi",
        markers: list[dict[str, Any]] | None = None,
        map_data: dict[str, Any] | None = None,
        host: str = "127.0.0.1",
        port: int = 8080,
        push_rate_hz: float = PUSH_RATE_HZ,
        status_poll_s: float = STATUS_POLL_PERIOD_S,
        command_timeout_s: float | None = None,
        trail_s: float = TRAIL_S,
        clock: Callable[[], float] = time.monotonic,
        curves: Sequence[ClientCurve | None] = (),
    ) -> None:
        if len(curves) > len(robots):
            raise ValueError(f"{len(curves)} CURVE key sets for {len(robots)} robots")
        self.map = map_data if map_data is not None else map_for(map_preset, markers)
        self.host, self.port = host, port
        self.push_period_s = 1.0 / push_rate_hz
        self.status_poll_s = status_poll_s
        self.trail_s = trail_s
        self._ctx = zmq.asyncio.Context()
        extra: dict[str, Any] = {}
        if command_timeout_s is not None:
            extra["command_timeout_s"] = command_timeout_s
        self.links: dict[str, RobotLink] = {}
        for i, (pub, cmd) in enumerate(robots):
            curve = curves[i] if i < len(curves) else None
            link = RobotLink(f"r{i}", pub, cmd, self._ctx, clock=clock, curve=curve, **extra)
            self.links[link.link_id] = link
        self._clients: set[web.WebSocketResponse] = set()
        self._tasks: set[asyncio.Task[None]] = set()
        self._runner: web.AppRunner | None = None
        self.url = ""
        self._files = static_files()
        self.app = self._make_app()

    # --- lifecycle ---------------------------------------------------------------------
    def _make_app(self) -> web.Application:
        app = web.Application(middlewares=[_security_headers])
        app.router.add_get("/", self._index)
        app.router.add_get("/ws", self._websocket)
        app.router.add_get("/api/state", self._state)
        app.router.add_get("/static/{name}", self._static)
        return app

    async def start(self) -> str:
        """Bind, start the robots' streams and the push loop; returns the page's URL."""
        self._runner = web.AppRunner(self.app, access_log=None)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port)
        try:
            await site.start()
        except OSError as err:
            # Cleaned up here and forgotten, so a close() after the error does not clean
            # the runner up a second time (one such test once hung 300 s in its teardown).
            runner, self._runner = self._runner, None
            await runner.cleanup()
            self._ctx.destroy(linger=0)
            raise RobotdError(
                f"cannot serve on {self.host}:{self.port}: {err.strerror or err} "
                f"(another monitor running? pick another with --port)"
            ) from err
        self.port = int(self._runner.addresses[0][1])
        self.url = f"http://{self.host}:{self.port}/"
        for link in self.links.values():
            self._spawn(f"{link.link_id}-stream", link.run_stream)
            poll = functools.partial(link.run_status_poll, self.status_poll_s)
            self._spawn(f"{link.link_id}-status", poll)
        self._spawn("push", self._push_loop)
        return self.url

    async def close(self) -> None:
        """Stop everything; idempotent."""
        tasks, self._tasks = list(self._tasks), set()
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        for ws in list(self._clients):
            await ws.close()
        self._clients.clear()
        if self._runner is not None:
            await self._runner.cleanup()
            self._runner = None
        if not self._ctx.closed:
            self._ctx.destroy(linger=0)

    async def __aenter__(self) -> MonitorServer:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    def _spawn(self, name: str, factory: Callable[[], Coroutine[Any, Any, None]]) -> None:
        task = asyncio.create_task(self._supervise(name, factory), name=f"monitor-{name}")
        self._tasks.add(task)

    async def _supervise(self, name: str, factory: Callable[[], Coroutine[Any, Any, None]]) -> None:
        # A crash in one robot's stream must not take the page down: report it, back off, retry.
        backoff = RESTART_BACKOFF_MIN_S
        while True:
            try:
                await factory()
                return
            except asyncio.CancelledError:
                raise
            except Exception as err:
                log.exception("monitor task %s failed", name)
                for link in self.links.values():
                    if name.startswith(f"{link.link_id}-"):
                        link.event("error", f"{link.label}: internal error in {name}: {err!r}")
                await asyncio.sleep(backoff)
                backoff = min(backoff * 2.0, RESTART_BACKOFF_MAX_S)

    # --- HTTP --------------------------------------------------------------------------
    async def _index(self, request: web.Request) -> web.StreamResponse:
        return self._file("index.html")

    async def _static(self, request: web.Request) -> web.StreamResponse:
        return self._file(request.match_info["name"])

    def _file(self, name: str) -> web.Response:
        try:
            body, content_type = self._files[name]
        except KeyError:
            raise web.HTTPNotFound(text=f"no file {name!r} in the monitor's static files") from None
        return web.Response(body=body, content_type=content_type, charset="utf-8")

    def hello(self) -> dict[str, Any]:
        """The first message a page gets (also served at /api/state)."""
        events = sorted(
            (e for link in self.links.values() for e in link.events), key=lambda e: e["t"]
        )
        return {
            "type": "hello",
            "map": self.map,
            "links": [link.summary() for link in self.links.values()],
            "poses": {k: lk.pose for k, lk in self.links.items() if lk.pose is not None},
            "truths": {k: lk.truth for k, lk in self.links.items() if lk.truth is not None},
            "events": events,
            "trail_s": self.trail_s,
        }

    async def _state(self, request: web.Request) -> web.Response:
        return web.json_response(self.hello(), dumps=_dumps)

    async def _websocket(self, request: web.Request) -> web.StreamResponse:
        origin = request.headers.get("Origin")
        # A page from another site must not drive the robots (cross-site WebSocket hijacking).
        if origin is not None and urlsplit(origin).netloc != request.host:
            raise web.HTTPForbidden(text=f"origin {origin!r} may not use this monitor")
        ws = web.WebSocketResponse(heartbeat=10.0, max_msg_size=MAX_WS_MESSAGE_BYTES)
        await ws.prepare(request)
        await ws.send_str(_dumps(self.hello()))
        self._clients.add(ws)
        try:
            async for msg in ws:
                if msg.type == WSMsgType.TEXT:
                    await self._on_page_message(ws, msg.data)
                elif msg.type == WSMsgType.ERROR:
                    log.warning("page connection error: %s", ws.exception())
        finally:
            self._clients.discard(ws)
        return ws

    async def _on_page_message(self, ws: web.WebSocketResponse, text: str) -> None:
        try:
            msg = decode_json(text, "page message")
            if not isinstance(msg, dict) or msg.get("type") != "command":
                raise BadMessageError(f"expected a 'command' message, got {text[:200]!r}")
            link = self.links.get(str(msg.get("link")))
            if link is None:
                raise BadMessageError(
                    f"unknown robot link {msg.get('link')!r}; known: {list(self.links)}"
                )
            cmd = check_command(msg.get("cmd"))
        except BadMessageError as err:
            await self._send(ws, {"type": "reply", "id": None, "ok": False, "error": str(err)})
            return
        # Commands run beside the receive loop, so a robot that does not answer does not
        # hold up the page's other commands to other robots.
        task = asyncio.create_task(self._run_command(ws, msg.get("id"), link, cmd))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _run_command(
        self, ws: web.WebSocketResponse, req_id: Any, link: RobotLink, cmd: dict[str, Any]
    ) -> None:
        out: dict[str, Any] = {"type": "reply", "id": req_id, "link": link.link_id, "cmd": cmd}
        try:
            reply = await link.command(cmd)
        except RobotUnreachableError as err:
            out.update(ok=False, error=str(err))
            link.event("error", f"{link.label}: {cmd['cmd']}: {err}")
        else:
            out.update(ok=reply["ok"], reply=reply)
            if reply["ok"]:
                link.event("info", f"{link.label}: {cmd['cmd']} ok")
            else:
                out["error"] = reply["error"]
                # the daemon prefixes most reasons with the command's name already
                reason = reply["error"].removeprefix(f"{cmd['cmd']}: ")
                link.event("error", f"{link.label}: {cmd['cmd']} refused: {reason}")
        await self._send(ws, out)

    # --- pushing -----------------------------------------------------------------------
    async def _send(self, ws: web.WebSocketResponse, obj: dict[str, Any]) -> None:
        if ws.closed:
            return
        try:
            async with asyncio.timeout(SEND_TIMEOUT_S):
                await ws.send_str(_dumps(obj))
        except (TimeoutError, ConnectionError, RuntimeError) as err:
            log.info("dropping a page that cannot keep up: %r", err)
            self._clients.discard(ws)
            with contextlib.suppress(Exception):
                await ws.close()

    async def _broadcast(self, obj: dict[str, Any]) -> None:
        await asyncio.gather(*(self._send(ws, obj) for ws in list(self._clients)))

    async def _push_loop(self) -> None:
        seen_pose = {k: 0 for k in self.links}
        seen_version = {k: -1 for k in self.links}
        seen_state = {k: "" for k in self.links}
        seen_events = {k: 0 for k in self.links}
        while True:
            poses, truths = {}, {}
            for k, link in self.links.items():
                state = link.check_state()
                if link.pose_version != seen_pose[k] and link.pose is not None:
                    seen_pose[k] = link.pose_version
                    poses[k] = link.pose
                    if link.truth is not None:
                        truths[k] = link.truth
                if link.version != seen_version[k] or state != seen_state[k]:
                    seen_version[k], seen_state[k] = link.version, state
                    new = link.n_events - seen_events[k]
                    seen_events[k] = link.n_events
                    events = list(link.events)[-new:] if new > 0 else []
                    await self._broadcast(
                        {"type": "link", "link": link.summary(), "events": events}
                    )
            if poses:
                await self._broadcast({"type": "poses", "poses": poses, "truths": truths})
            await asyncio.sleep(self.push_period_s)


@web.middleware
async def _security_headers(
    request: web.Request,
    handler: Callable[[web.Request], Awaitable[web.StreamResponse]],
) -> web.StreamResponse:
    response = await handler(request)
    if not response.prepared:
        response.headers["Content-Security-Policy"] = CONTENT_SECURITY_POLICY
        response.headers["X-Content-Type-Options"] = "nosniff"
        response.headers["Cache-Control"] = "no-cache"
    return response
