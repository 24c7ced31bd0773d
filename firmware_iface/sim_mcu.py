"""A simulated microcontroller that speaks the real protocol on a pty, in its own thread.

:class:`SimulatedMcu` owns a pseudo-terminal pair (``os.openpty``) and a background thread
that reads host frames from the master side, runs :class:`~firmware_iface.mcu_model.McuModel`
on the wall clock (or an injected ``clock``) and writes telemetry back. The host opens
``port_path`` like a real serial port (optionally a symlink, as udev would make it).

Running it inside the daemon (``robotd sim``)::

    with SimulatedMcu(link_path=run_dir / "robotd-mcu", imu=fake_mpu) as mcu:
        # mcu.port_path is what McuLink opens; the thread never touches the event loop.
        world.step(dt, mcu.wheel_speeds_rad_s)   # actual motor speeds for the World

``start()`` and ``close()`` are idempotent and quick (no blocking I/O beyond a thread
join of at most one loop period), so both may be called from a coroutine. Every input
and fault hook is thread-safe. What the pty does NOT model: baud-rate timing (bytes move
as fast as the kernel copies them) and modem lines (no DTR auto-reset).
"""

from __future__ import annotations

import contextlib
import math
import os
import random
import select
import threading
import time
import tty
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cobs import cobs

from firmware_iface import codec
from firmware_iface import messages as m
from firmware_iface.mcu_model import ImuSource, McuModel

MAX_SLEEP_S = 0.02  # the thread wakes at least this often even with nothing due
READ_CHUNK_BYTES = 4096
RECEIVED_KEPT = 4096  # host messages kept for assertions


@dataclass
class FaultInjection:
    """Faults the simulated MCU applies; change them at any time (plain attribute writes).

    ``tx_*`` act on MCU -> host bytes, ``rx_*`` on host -> MCU bytes. Probabilities are
    per byte (drops) or per frame (corruption), drawn from the simulator's seeded RNG.
    """

    tx_drop_byte_prob: float = 0.0
    tx_corrupt_crc_prob: float = 0.0
    rx_drop_byte_prob: float = 0.0
    silent_until_s: float = 0.0  # clock time until which the MCU sends nothing


@dataclass
class SimStats:
    """Counters of the simulator's side of the link."""

    frames_rx: int = 0
    frames_tx: int = 0
    bytes_rx: int = 0
    bytes_tx: int = 0
    bytes_dropped: int = 0
    frames_corrupted: int = 0
    tx_overruns: int = 0  # the pty buffer was full (nobody reading): frame dropped
    resets: int = 0
    vanishes: int = 0


class SimulatedMcu:
    """The MCU behind a pty. See the module docstring for use; all times are seconds.

    ``link_path``: where to put a symlink to the pty slave (a fake udev name); if None,
    ``port_path`` is the slave's /dev/pts name. ``clock``: seconds, monotonic (default
    ``time.monotonic``). Other keywords go to :class:`McuModel`.
    """

    def __init__(
        self,
        *,
        link_path: str | os.PathLike[str] | None = None,
        ticks_per_rev: int = 2048,
        motor_tau_s: float = 0.05,
        max_wheel_speed_rad_s: float = 60.0,
        imu: ImuSource | None = None,
        battery_v: float = 16.0,
        clock: Callable[[], float] = time.monotonic,
        seed: int = 0,
        name: str = "sim-mcu",
        protocol_version: int = m.PROTOCOL_VERSION,
    ) -> None:
        self._clock = clock
        self._rng = random.Random(seed)
        self._name = name
        self._link_path = Path(link_path) if link_path is not None else None
        self.model = McuModel(
            ticks_per_rev=ticks_per_rev,
            motor_tau_s=motor_tau_s,
            max_wheel_speed_rad_s=max_wheel_speed_rad_s,
            imu=imu,
            battery_v=battery_v,
            t_s=clock(),
        )
        self.faults = FaultInjection()
        self.stats = SimStats()
        self.received: deque[tuple[float, m.Message]] = deque(maxlen=RECEIVED_KEPT)
        self._lock = threading.RLock()
        self.protocol_version = protocol_version
        self._decoder = codec.FrameDecoder(
            version=protocol_version,
            on_error=lambda _e: self.model.note_rx_error(),
            any_version=frozenset({m.MsgType.IDENTITY_REQUEST}),
        )
        self._encoder = codec.FrameEncoder(version=protocol_version)
        self._master: int | None = None
        self._slave: int | None = None
        self._slave_name = ""
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._wake_r, self._wake_w = -1, -1
        self._closed = False
        self._pending: list[m.Message] = []
        self._turned_before_boot = [0.0] * 4  # encoder counts (ticks) before the last reboot

    # --- lifecycle ------------------------------------------------------------------

    def start(self) -> SimulatedMcu:
        """Open the pty and start the thread (idempotent). Returns self."""
        with self._lock:
            if self._closed:
                raise RuntimeError("SimulatedMcu was closed; make a new one")
            if self._thread is not None:
                return self
            self._wake_r, self._wake_w = os.pipe()
            os.set_blocking(self._wake_w, False)
            self._open_pty()
            self._pending = self.model.boot(self._clock(), m.ResetCause.POWER_ON)
            self._thread = threading.Thread(target=self._run, name=self._name, daemon=True)
            self._thread.start()
        return self

    def close(self) -> None:
        """Stop the thread, close the pty, remove the symlink (idempotent)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._stop.set()
            self._wake()
            thread = self._thread
        if thread is not None:
            thread.join(timeout=2.0)
        with self._lock:
            self._close_pty()
            for fd in (self._wake_r, self._wake_w):
                if fd >= 0:
                    os.close(fd)
            self._wake_r = self._wake_w = -1

    def __enter__(self) -> SimulatedMcu:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def port_path(self) -> str:
        """The path a host opens: the symlink if ``link_path`` was given, else the pty."""
        return str(self._link_path) if self._link_path is not None else self._slave_name

    @property
    def running(self) -> bool:
        """True while the thread runs and the port exists."""
        return self._thread is not None and not self._closed and self._master is not None

    # --- what the world and the tests read ----------------------------------------------

    @property
    def wheel_speeds_rad_s(self) -> tuple[float, ...]:
        """Actual motor speeds now (rad/s, wheels 0-3)."""
        with self._lock:
            self._advance_to_now()
            return tuple(self.model.omega)

    @property
    def wheel_angles_rad(self) -> tuple[float, ...]:
        """How far each wheel has turned since start now (rad, wheels 0-3, not wrapped): the
        encoders' count before quantisation, so a world stepped by its differences moves
        the wheels exactly as far as ODOMETRY says they went. A reboot restarts the count
        but not the wheels: what they turned before it is kept."""
        with self._lock:
            self._advance_to_now()
            k = self.model.ticks_per_rev / (2 * math.pi)
            return tuple(
                (a + p) / k
                for a, p in zip(self._turned_before_boot, self.model.pos_ticks, strict=True)
            )

    def _advance_to_now(self) -> None:
        """Run the model to now for a reader between the thread's wakes; the telemetry that
        fell due is queued for the thread to send (dropping it lost ~6% of ODOMETRY frames
        to a 500 Hz physics reader)."""
        due = self.model.advance(self._clock())
        if due:
            self._pending += due
            self._wake()

    @property
    def ticks(self) -> tuple[int, int, int, int]:
        """Cumulative encoder ticks now."""
        with self._lock:
            return self.model.ticks

    def received_messages(self) -> list[tuple[float, m.Message]]:
        """A copy of the host messages the MCU has decoded so far, as (clock s, message).

        Taken under the lock: the MCU thread appends while the test thread reads, and a
        deque iterated during an append raises.
        """
        with self._lock:
            return list(self.received)

    def call(self, fn: Callable[[McuModel], Any]) -> Any:
        """Run ``fn(model)`` under the simulator's lock (for reads/changes not wrapped here)."""
        with self._lock:
            return fn(self.model)

    # --- inputs ----------------------------------------------------------------------

    def press_heading_button(self, pressed: bool = True) -> None:
        """Press (or release) the heading-offset button; telemetry follows at once."""
        with self._lock:
            self.model.press_heading_button(pressed)
        self._wake()

    def set_ball(self, present: bool, raw: int | None = None) -> None:
        """Ball in / out of the catcher (``raw``: ADC 0-1023 to send instead of the default)."""
        with self._lock:
            self.model.set_ball(present, raw)
        self._wake()

    def set_battery_v(self, volts: float) -> None:
        """Battery voltage the MCU measures."""
        with self._lock:
            self.model.battery_v = volts

    # --- faults ---------------------------------------------------------------------

    def stall(self, wheel: int, stalled: bool = True) -> None:
        """Block (or free) one wheel: it stops turning; the MCU reports MOTORn_STALL."""
        with self._lock:
            self.model.stalled[wheel] = stalled

    def silence(self, duration_s: float) -> None:
        """Send nothing for ``duration_s`` (a hung or brown-out MCU, a broken TX wire)."""
        self.faults.silent_until_s = self._clock() + duration_s

    def reset(self) -> None:
        """Reboot the MCU: counters, ticks and clock restart; an unsolicited IDENTITY follows."""
        with self._lock:
            self.stats.resets += 1
            self._encoder = codec.FrameEncoder(version=self.protocol_version)
            self._decoder.reset()
            self.model.advance(self._clock())  # what turned up to the reboot is kept below
            self._turned_before_boot = [
                a + p for a, p in zip(self._turned_before_boot, self.model.pos_ticks, strict=True)
            ]
            self._pending += self.model.boot(self._clock(), m.ResetCause.EXTERNAL)
        self._wake()

    def send_garbage(self, data: bytes) -> None:
        """Write raw bytes to the host (line noise, a bootloader banner, a wrong baud rate)."""
        with self._lock:
            self._write(data)

    def vanish(self) -> None:
        """Unplug: close the pty and remove the symlink. The MCU keeps running (on battery)."""
        with self._lock:
            self.stats.vanishes += 1
            self._close_pty()

    def reappear(self) -> None:
        """Plug back in: a new pty (new /dev/pts name), the symlink points at it."""
        with self._lock:
            if self._master is None and not self._closed:
                self._open_pty()
        self._wake()

    # --- internals -------------------------------------------------------------------

    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)  # no echo, no line editing: bytes pass as they are
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        self._slave_name = os.ttyname(slave)
        self._decoder.reset()
        if self._link_path is not None:
            tmp = self._link_path.with_name(self._link_path.name + ".tmp")
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            tmp.symlink_to(self._slave_name)
            tmp.replace(self._link_path)  # atomic, as udev does it

    def _close_pty(self) -> None:
        if self._link_path is not None:
            with contextlib.suppress(FileNotFoundError):
                self._link_path.unlink()
        for fd in (self._master, self._slave):
            if fd is not None:
                os.close(fd)
        self._master = self._slave = None

    def _wake(self) -> None:
        if self._wake_w >= 0:
            with contextlib.suppress(BlockingIOError, OSError):
                os.write(self._wake_w, b"\x01")

    def _run(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                master = self._master
                timeout = min(MAX_SLEEP_S, max(0.0, self.model.next_due_s() - self._clock()))
            fds = [self._wake_r] if master is None else [self._wake_r, master]
            try:
                readable, _, _ = select.select(fds, [], [], timeout)
            except (OSError, ValueError):  # an fd closed under us by vanish()/close()
                continue
            if self._wake_r in readable:
                with contextlib.suppress(BlockingIOError, OSError):
                    os.read(self._wake_r, 64)
            data = b""
            if master is not None and master in readable:
                try:
                    data = os.read(master, READ_CHUNK_BYTES)
                except (BlockingIOError, OSError):
                    data = b""
            self._step(data)

    def _step(self, data: bytes) -> None:
        with self._lock:
            now = self._clock()
            out, self._pending = self._pending, []
            if data:
                self.stats.bytes_rx += len(data)
                p = self.faults.rx_drop_byte_prob
                if p > 0:
                    data = bytes(b for b in data if self._rng.random() >= p)
                for msg in self._decoder.feed(data):
                    self.stats.frames_rx += 1
                    self.received.append((now, msg))
                    out += self.model.handle(msg, now)
            out += self.model.advance(now)
            if now < self.faults.silent_until_s or self._master is None:
                return  # the model ran; nothing reaches the host
            for msg in out:
                self._write(self._frame(msg))

    def _frame(self, msg: m.Message) -> bytes:
        frame = self._encoder.encode(msg)
        if (
            self.faults.tx_corrupt_crc_prob > 0
            and self._rng.random() < self.faults.tx_corrupt_crc_prob
        ):
            raw = bytearray(cobs.decode(frame[:-1]))
            raw[-1] ^= 0x5A
            frame = cobs.encode(bytes(raw)) + b"\x00"
            self.stats.frames_corrupted += 1
        self.stats.frames_tx += 1
        return frame

    def _write(self, data: bytes) -> None:
        if self._master is None:
            return
        p = self.faults.tx_drop_byte_prob
        if p > 0:
            kept = bytes(b for b in data if self._rng.random() >= p)
            self.stats.bytes_dropped += len(data) - len(kept)
            data = kept
        try:
            n = os.write(self._master, data)
        except (BlockingIOError, OSError):
            self.stats.tx_overruns += 1
            return
        self.stats.bytes_tx += n
        if n < len(data):
            self.stats.tx_overruns += 1
