"""The asyncio link to the MCU: open by path, handshake, heartbeat, reconnect, statistics.

:class:`McuLink` runs one supervisor task on the caller's event loop. It opens the serial
port (a udev name such as ``/dev/robotd-mcu``) through pyserial-asyncio-fast, whose
transport reads and writes the non-blocking fd from the loop itself (add_reader) and
does only open/close in an executor, so the loop is never blocked. At every connect it
sends a 0x00 (ending any half frame in the MCU's decoder), asks IDENTITY, checks the
protocol version, pushes SET_CONFIG and waits for CONFIG_ACK. While connected it sends
HEARTBEAT every ``heartbeat_period_s`` (RTT and clock sync from the answers) and drops
the connection when the MCU has been silent for ``rx_timeout_s``. A vanished port, a
silent MCU or a failed handshake all end in the same place: back off (doubling, capped)
and try again. An MCU reset (unsolicited IDENTITY) is counted and its config re-sent.

Usage::

    async with McuLink("/dev/robotd-mcu", config=SetConfig(watchdog_timeout_ms=200)) as link:
        await link.wait_connected(timeout_s=2.0)
        await link.send(WheelSpeeds(wheel_rad_s=(1.0, 1.0, 1.0, 1.0)))
        async for msg in link:           # every decoded MCU message, in order
            ...
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import random
import time
from collections.abc import AsyncIterator

from firmware_iface import codec
from firmware_iface import messages as m
from firmware_iface.clock_sync import McuClock
from firmware_iface.errors import (
    HandshakeError,
    LinkDownError,
    LinkError,
    ProtocolError,
    VersionError,
    VersionMismatchError,
)
from firmware_iface.link_rx import ReplyWaiters, RxQueue
from firmware_iface.link_stats import LinkState, LinkStats
from firmware_iface.transport import LinkProtocol, TransportFactory, open_serial
from robotd.errors import HardwareError

log = logging.getLogger(__name__)

HEARTBEAT_PERIOD_S = 0.050  # robotd.const.MCU_HEARTBEAT_PERIOD_S
RX_TIMEOUT_S = 0.5  # telemetry runs at >= 10 Hz: 0.5 s of nothing is a dead MCU or wire
HANDSHAKE_TIMEOUT_S = 0.3  # per try; an answering MCU replies within a few ms
HANDSHAKE_TRIES = 3
BACKOFF_MIN_S = 0.05
BACKOFF_MAX_S = 5.0  # robotd.const.MCU_RECONNECT_BACKOFF_MAX_S
RX_QUEUE_LEN = 1024  # ~2 s of all telemetry; a stalled consumer loses the oldest
TX_BUFFER_MAX_BYTES = 2048  # ~0.18 s at 115200 baud: beyond that, commands are stale
CLOSE_WAIT_S = 1.0
CANCEL_RETRY_S = 0.1  # close(): re-cancel the supervisor this often until it has ended


class McuLink:
    """Async context manager for the MCU link. All times in seconds; see the module doc.

    ``config``: the SET_CONFIG pushed after every handshake (None: MCU defaults).
    ``transport_factory``: how to open ``port`` (default :func:`open_serial`).
    Raises from :meth:`send` (LinkDownError) and :meth:`wait_connected`
    (LinkDownError, carrying the last connect error); never from the background task.
    """

    def __init__(
        self,
        port: str,
        *,
        baud: int = 115200,
        config: m.SetConfig | None = None,
        heartbeat_period_s: float = HEARTBEAT_PERIOD_S,
        rx_timeout_s: float = RX_TIMEOUT_S,
        handshake_timeout_s: float = HANDSHAKE_TIMEOUT_S,
        backoff_min_s: float = BACKOFF_MIN_S,
        backoff_max_s: float = BACKOFF_MAX_S,
        rx_queue_len: int = RX_QUEUE_LEN,
        transport_factory: TransportFactory = open_serial,
        version: int = m.PROTOCOL_VERSION,
    ) -> None:
        self.port = port
        self.baud = baud
        self.config = config
        self.heartbeat_period_s = heartbeat_period_s
        self.rx_timeout_s = rx_timeout_s
        self.handshake_timeout_s = handshake_timeout_s
        self.backoff_min_s = backoff_min_s
        self.backoff_max_s = backoff_max_s
        self._factory = transport_factory
        self.stats = LinkStats()
        self.clock = McuClock()
        self.identity: m.Identity | None = None
        self.applied_config: m.ConfigAck | None = None
        self._version = version
        self._decoder = codec.FrameDecoder(version=version, on_error=self._on_error)
        self._encoder = codec.FrameEncoder(version=version)
        self._rx = RxQueue(rx_queue_len)
        self._transport: asyncio.Transport | None = None
        self._proto: LinkProtocol | None = None
        self._task: asyncio.Task[None] | None = None
        self._connected = asyncio.Event()
        self._closed = False
        self._replies = ReplyWaiters()
        self._ping_sent: dict[int, int] = {}
        self._last_rx_ns = 0
        self._rebooted = False
        self._rng = random.Random()

    # --- lifecycle --------------------------------------------------------------------

    async def __aenter__(self) -> McuLink:
        self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    def start(self) -> None:
        """Start the supervisor task (idempotent); it connects in the background."""
        if self._closed:
            raise LinkDownError("McuLink was closed; make a new one")
        if self._task is None:
            self._task = asyncio.get_running_loop().create_task(self._supervise(), name="mcu-link")

    async def close(self) -> None:
        """Stop the task, close the port, end iterators (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self.stats.state = LinkState.CLOSED
        self._connected.clear()
        if self._task is not None:
            # Python 3.11's asyncio.wait_for can swallow a cancellation that races with
            # its inner future finishing, and the supervisor would then carry on (a hang
            # seen about once in six runs of the MCU-reset test): cancel until it ends.
            while not self._task.done():
                self._task.cancel()
                await asyncio.wait({self._task}, timeout=CANCEL_RETRY_S)
            with contextlib.suppress(asyncio.CancelledError, Exception):
                self._task.result()
        await self._drop_transport()
        self._rx.close()  # wakes a consumer blocked in recv()

    @property
    def connected(self) -> bool:
        """True between a successful handshake and the next loss of the port or MCU."""
        return self._connected.is_set()

    async def wait_connected(self, timeout_s: float) -> m.Identity:
        """Wait for the handshake; returns the MCU's IDENTITY or raises LinkDownError."""
        try:
            async with asyncio.timeout(timeout_s):
                await self._connected.wait()
        except TimeoutError as err:
            raise LinkDownError(
                f"MCU on {self.port} not connected within {timeout_s:.2f} s "
                f"(last error: {self.stats.last_error or 'none'})"
            ) from err
        assert self.identity is not None
        return self.identity

    # --- sending and receiving --------------------------------------------------------

    async def send(self, msg: m.Message) -> None:
        """Queue ``msg`` for the wire (never waits for the UART); see :meth:`send_nowait`."""
        self.send_nowait(msg)

    def send_nowait(self, msg: m.Message) -> None:
        """Encode and write ``msg``. Raises LinkDownError when not connected, FieldError
        for unencodable values. A frame that finds the TX buffer over TX_BUFFER_MAX_BYTES
        is dropped and counted (a stale wheel command is worse than none)."""
        if not self.connected:
            raise LinkDownError(f"MCU link on {self.port} is {self.stats.state.value}")
        self._write(msg)

    def _write(self, msg: m.Message) -> None:
        t = self._transport
        if t is None or t.is_closing():
            raise LinkDownError(f"MCU link on {self.port} has no open port")
        frame = self._encoder.encode(msg)
        if t.get_write_buffer_size() > TX_BUFFER_MAX_BYTES:
            self.stats.tx_dropped += 1
            return
        t.write(frame)
        self.stats.tx_frames += 1
        self.stats.tx_bytes += len(frame)

    async def recv(self, timeout_s: float | None = None) -> m.Message:
        """The next MCU message. Raises TimeoutError, or LinkDownError once closed."""
        return await self._rx.get(timeout_s)

    def recv_nowait(self) -> m.Message | None:
        """The next queued MCU message, or None when none is waiting (never blocks)."""
        return self._rx.get_nowait()

    def drain(self) -> list[m.Message]:
        """Every queued MCU message, oldest first (for a consumer that polls per tick)."""
        return self._rx.drain()

    def __aiter__(self) -> AsyncIterator[m.Message]:
        return self._rx.iterate()

    async def ping(self, timeout_s: float = HANDSHAKE_TIMEOUT_S) -> float:
        """One HEARTBEAT round trip now; returns the RTT in seconds.

        Raises LinkDownError when not connected, TimeoutError without an answer.
        """
        if not self.connected:
            raise LinkDownError(f"MCU link on {self.port} is {self.stats.state.value}")
        token = self._rng.randrange(0, 0xFFFF_FFFF)
        t0 = time.monotonic_ns()
        self._ping_sent[token] = t0
        self.stats.heartbeats_sent += 1
        await self._request(m.Heartbeat(token=token), m.HeartbeatAck, token, timeout_s)
        return (time.monotonic_ns() - t0) / 1e9

    def mcu_time_to_ns(self, mcu_time_us: int) -> int | None:
        """Host ``time.monotonic_ns()`` of an MCU timestamp (None until clock-synced)."""
        return self.clock.to_host_ns(mcu_time_us)

    # --- the supervisor --------------------------------------------------------------

    async def _supervise(self) -> None:
        backoff = self.backoff_min_s
        while not self._closed:
            try:
                await self._connect_once()
                backoff = self.backoff_min_s  # it worked for a while: start over quickly
            except (HardwareError, OSError) as err:
                self.stats.last_error = str(err)
                if isinstance(err, VersionMismatchError):
                    self.stats.version_mismatches += 1
                    backoff = self.backoff_max_s  # retrying fast will not change firmware
                log.warning("MCU link %s: %s; retrying in %.2f s", self.port, err, backoff)
            finally:
                self._connected.clear()
                if not self._closed:
                    # Down from here on, before the port's close is awaited: a send meanwhile
                    # must not be told the link "is connected" (a loaded test run saw that).
                    self.stats.state = LinkState.BACKOFF
                await self._drop_transport()
            if self._closed:
                return
            self.stats.state = LinkState.BACKOFF
            # Jitter keeps a fleet of links (or a link and udev) from retrying in lock step.
            await asyncio.sleep(backoff * (0.8 + 0.4 * self._rng.random()))
            backoff = min(backoff * 2, self.backoff_max_s)

    async def _connect_once(self) -> None:
        self.stats.state = LinkState.CONNECTING
        loop = asyncio.get_running_loop()
        proto = LinkProtocol(self)
        self._decoder.reset()
        self._transport, _ = await self._factory(loop, lambda: proto, self.port, self.baud)
        self._proto = proto
        self._last_rx_ns = time.monotonic_ns()
        self.stats.state = LinkState.HANDSHAKE
        await self._handshake()
        self.stats.connects += 1
        self.stats.state = LinkState.CONNECTED
        self._connected.set()
        log.info("MCU link %s up: %s", self.port, self.identity)
        try:
            await self._connected_loop(proto)
        finally:
            # However the session ended: the port lost, the MCU silent, a write that
            # failed first (an unplug under load can fail the heartbeat before the
            # transport reports the loss) or a re-handshake after a reboot that failed.
            self.stats.disconnects += 1

    async def _handshake(self) -> None:
        assert self._transport is not None
        self._transport.write(b"\x00")  # end whatever half frame the MCU holds
        for attempt in range(HANDSHAKE_TRIES):
            nonce = self._rng.randrange(1, 0xFFFF_FFFF)
            try:
                ident = await self._request(m.IdentityRequest(nonce=nonce), m.Identity, nonce)
            except TimeoutError:
                self.stats.handshake_failures += 1
                if self._version_seen is not None:
                    raise VersionMismatchError(
                        f"MCU on {self.port} speaks protocol v{self._version_seen}, this host "
                        f"v{self._version}: flash firmware built for protocol v{self._version}"
                    ) from None
                log.debug("IDENTITY try %d on %s unanswered", attempt + 1, self.port)
                continue
            assert isinstance(ident, m.Identity)
            self.identity = ident
            await self._push_config()
            with contextlib.suppress(LinkError):
                self._send_heartbeat()  # prime the clock sync
            return
        raise HandshakeError(
            f"no IDENTITY from {self.port} after {HANDSHAKE_TRIES} tries of "
            f"{self.handshake_timeout_s:.2f} s (wrong port or baud, MCU not running?)"
        )

    async def _push_config(self) -> None:
        if self.config is None:
            return
        try:
            ack = await self._request(self.config, m.ConfigAck, None)
        except TimeoutError as err:
            raise HandshakeError(f"MCU on {self.port} did not acknowledge SET_CONFIG") from err
        assert isinstance(ack, m.ConfigAck)
        self.applied_config = ack
        if ack.watchdog_timeout_ms != self.config.watchdog_timeout_ms:
            log.warning("MCU clamped watchdog timeout to %d ms", ack.watchdog_timeout_ms)

    async def _request(
        self,
        msg: m.Message,
        reply: type[m.Message],
        key: int | None,
        timeout_s: float | None = None,
    ) -> m.Message:
        with self._replies.expect(reply, key) as fut:
            self._write(msg)
            async with asyncio.timeout(timeout_s or self.handshake_timeout_s):
                return await fut

    async def _connected_loop(self, proto: LinkProtocol) -> None:
        while not proto.lost.is_set():
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(self.heartbeat_period_s):
                    await proto.lost.wait()
            if proto.lost.is_set():
                break
            silent_s = (time.monotonic_ns() - self._last_rx_ns) / 1e9
            if silent_s > self.rx_timeout_s:
                self.stats.silences += 1
                raise LinkError(f"MCU on {self.port} silent for {silent_s:.2f} s")
            self._send_heartbeat()
            if self._rebooted:
                # The MCU rebooted (unsolicited IDENTITY): its config is back to defaults.
                self._rebooted = False
                await self._handshake()
        raise LinkError(f"serial port {self.port} closed: {self.stats.last_error}")

    def _send_heartbeat(self) -> None:
        token = self._rng.randrange(0, 0xFFFF_FFFF)
        now = time.monotonic_ns()
        self._ping_sent = {k: v for k, v in self._ping_sent.items() if now - v < 5e9}
        self._ping_sent[token] = now
        self._write(m.Heartbeat(token=token))
        self.stats.heartbeats_sent += 1

    async def _drop_transport(self) -> None:
        t, proto = self._transport, self._proto
        self._transport = self._proto = None
        self._replies.cancel_all()
        if t is None:
            return
        t.close()
        if proto is not None:
            # The transport closes the port in an executor: wait so no task outlives us.
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(CLOSE_WAIT_S):
                    await proto.lost.wait()

    # --- callbacks from the transport (on the loop, must not block) -------------------

    @property
    def _version_seen(self) -> int | None:
        for err in reversed(self._decoder.recent_errors):
            if isinstance(err, VersionError):
                return err.version
        return None

    def _on_error(self, err: ProtocolError) -> None:
        self.stats.rx_errors += 1
        self.stats.rx_errors_by_kind[type(err).__name__] += 1

    def _on_lost(self, exc: Exception | None) -> None:
        if exc is not None:
            self.stats.last_error = str(exc)

    def _on_data(self, data: bytes) -> None:
        now = time.monotonic_ns()
        self.stats.rx_bytes += len(data)
        lost_before = self._decoder.lost_frames
        for pkt in self._decoder.feed_packets(data):
            self._last_rx_ns = now
            self.stats.rx_frames += 1
            self._dispatch(pkt.msg, now)
        self.stats.lost_frames += self._decoder.lost_frames - lost_before

    def _dispatch(self, msg: m.Message, now_ns: int) -> None:
        key: int | None = None
        if isinstance(msg, m.Identity):
            key = msg.nonce
            if msg.nonce == 0 and self.connected:
                self.stats.mcu_resets += 1
                self.clock.reset()
                self.identity = msg
                self._rebooted = True  # _connected_loop re-handshakes and re-pushes config
        elif isinstance(msg, m.HeartbeatAck):
            key = msg.token
            sent = self._ping_sent.pop(msg.token, None)
            if sent is not None:
                sample = self.clock.add_round_trip(sent, now_ns, msg.mcu_time_us)
                self.stats.add_rtt(sample.rtt_ns / 1e6)
        self._replies.resolve(msg, key)
        if self._rx.put(msg):
            self.stats.rx_queue_dropped += 1
