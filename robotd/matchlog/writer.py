"""Match logs: MCAP files in a folder, written by one background thread, never filling the disk.

MCAP is the robotics log container that Foxglove and the ``mcap`` tools read; the ``mcap``
package writes it (docs/LIBRARIES.md says why). A :class:`LogWriter` owns a folder:

- **off the caller's thread.** :meth:`LogWriter.write` only queues (a bounded queue: when
  the disk is slower than the robot, messages are dropped and counted, the caller never
  waits); the thread ``robotd-log`` writes them;
- **chunked.** Messages go to disk in zstd chunks of ``chunk_bytes``, each flushed to the
  file as it is written, so a process killed at any moment leaves its file readable up to
  its last written chunk (:func:`robotd.matchlog.reader.read_log`);
- **rotated** by size (``rotate_bytes``) and age (``rotate_s``): files are named
  ``robotd-YYYYmmdd-HHMMSS-NNN.mcap`` (UTC, a sequence number for equal seconds), and
  every file carries every channel's schema, so each opens on its own;
- **capped.** Before each file is opened the oldest ``robotd-*.mcap`` files of the folder
  are deleted until the folder holds at most ``max_total_bytes`` (the file being written
  is never deleted); while the file system has less than ``min_free_bytes`` free the
  writer stops writing, closes its file and says so in :attr:`LogStats.error`, and it
  never raises into the caller.

Times: ``log_time_ns`` and ``publish_time_ns`` of each message are what the caller gives
(robotd: the arrival time on the monotonic clock and the capture time); file names use
the wall clock.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import shutil
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Final

from mcap.writer import CompressionType, Writer

log = logging.getLogger(__name__)

FILE_PREFIX: Final = "robotd-"
FILE_SUFFIX: Final = ".mcap"
THREAD_NAME: Final = "robotd-log"
PROFILE: Final = "robotd"  # the MCAP header's profile: robotd's own channels and schemas


@dataclass(frozen=True)
class Channel:
    """One log channel: ``topic``, its schema (``schema_name``, ``schema_encoding`` such as
    ``jsonschema``, the schema's bytes) and how its messages are encoded (``json``)."""

    topic: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    message_encoding: str = "json"


@dataclass
class LogStats:
    """What the writer did: messages written and dropped, files opened and deleted, and
    the error that stopped it (None while it writes)."""

    written: int = 0
    dropped: int = 0
    files: int = 0
    deleted: int = 0
    bytes_written: int = 0
    error: str | None = None


@dataclass(frozen=True)
class _Item:
    topic: str
    payload: bytes
    log_time_ns: int
    publish_time_ns: int


_STOP: Final = object()


class LogWriter:
    """See the module docstring. ``channels``: every topic the log may carry (a message on
    another topic is refused with ValueError). ``wall_ns``: the clock for file names."""

    def __init__(
        self,
        directory: str | Path,
        channels: list[Channel],
        *,
        rotate_bytes: int = 256 << 20,
        rotate_s: float = 600.0,
        max_total_bytes: int = 4 << 30,
        min_free_bytes: int = 512 << 20,
        chunk_bytes: int = 256 << 10,
        queue_max: int = 20_000,
        wall_ns: Callable[[], int] = time.time_ns,
        monotonic: Callable[[], float] = time.monotonic,
    ) -> None:
        if not rotate_bytes > 0 or not rotate_s > 0 or not max_total_bytes >= rotate_bytes:
            raise ValueError(
                "need rotate_bytes > 0, rotate_s > 0 and max_total_bytes >= rotate_bytes; got "
                f"{rotate_bytes}, {rotate_s}, {max_total_bytes}"
            )
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.channels = {c.topic: c for c in channels}
        self.rotate_bytes = rotate_bytes
        self.rotate_s = rotate_s
        self.max_total_bytes = max_total_bytes
        self.min_free_bytes = min_free_bytes
        self.chunk_bytes = chunk_bytes
        self.stats = LogStats()
        self.current: Path | None = None
        self._wall_ns = wall_ns
        self._monotonic = monotonic
        self._queue: queue.Queue[_Item | object] = queue.Queue(maxsize=queue_max)
        self._file: IO[bytes] | None = None
        self._mcap: Writer | None = None
        self._ids: dict[str, int] = {}
        self._opened_at = 0.0
        self._seq = 0
        self._thread = threading.Thread(target=self._run, name=THREAD_NAME, daemon=True)
        self._thread.start()

    # --- the caller's side ----------------------------------------------------------------

    def write(self, topic: str, payload: bytes, log_time_ns: int, publish_time_ns: int) -> bool:
        """Queue one message; False when it was dropped (queue full, or the writer stopped).

        Raises ValueError for a topic that is not one of the log's channels.
        """
        if topic not in self.channels:
            raise ValueError(f"log channel {topic!r} is not one of {sorted(self.channels)}")
        if self.stats.error is not None:
            self.stats.dropped += 1
            return False
        try:
            self._queue.put_nowait(_Item(topic, payload, log_time_ns, publish_time_ns))
        except queue.Full:
            self.stats.dropped += 1
            return False
        return True

    def close(self, timeout_s: float = 10.0) -> None:
        """Write what is queued, finish the file (its summary and footer) and stop."""
        if self._thread.is_alive():
            self._queue.put(_STOP)
            self._thread.join(timeout_s)

    # --- the thread -------------------------------------------------------------------------

    def _run(self) -> None:
        try:
            while True:
                item = self._queue.get()
                if item is _STOP:
                    break
                if self.stats.error is None and isinstance(item, _Item):
                    self._write_one(item)
        finally:
            self._finish()

    def _write_one(self, item: _Item) -> None:
        try:
            if self._mcap is None or self._due_for_rotation():
                self._finish()
                if not self._open():
                    return
            assert self._mcap is not None and self._file is not None
            before = self._file.tell()
            self._mcap.add_message(
                self._ids[item.topic], item.log_time_ns, item.payload, item.publish_time_ns
            )
            if self._file.tell() != before:  # a chunk went out: onto the disk with it
                self._file.flush()
            self.stats.written += 1
        except OSError as err:
            self._stop(f"writing {self.current}: {err}")

    def _due_for_rotation(self) -> bool:
        assert self._file is not None
        too_big = self._file.tell() >= self.rotate_bytes
        return too_big or self._monotonic() - self._opened_at >= self.rotate_s

    def _open(self) -> bool:
        """Make room, check the free space, open the next file; False when stopped."""
        self._make_room()
        free = shutil.disk_usage(self.directory).free
        if free < self.min_free_bytes:
            self._stop(
                f"disk nearly full: {free >> 20} MiB free in {self.directory}, logging needs "
                f"{self.min_free_bytes >> 20} MiB (free some space or lower the minimum)"
            )
            return False
        path = self._next_path()
        self._file = path.open("xb")
        self.current = path
        w = Writer(self._file, chunk_size=self.chunk_bytes, compression=CompressionType.ZSTD)
        w.start(profile=PROFILE, library="robotd")
        self._ids = {}
        for c in self.channels.values():
            sid = w.register_schema(c.schema_name, c.schema_encoding, c.schema_data)
            self._ids[c.topic] = w.register_channel(c.topic, c.message_encoding, sid)
        self._file.flush()
        self._mcap = w
        self._opened_at = self._monotonic()
        self.stats.files += 1
        return True

    def _next_path(self) -> Path:
        stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime(self._wall_ns() / 1e9))
        while True:
            path = self.directory / f"{FILE_PREFIX}{stamp}-{self._seq:03d}{FILE_SUFFIX}"
            self._seq += 1
            if not path.exists():
                return path

    def _make_room(self) -> None:
        """Delete the oldest log files until the folder (with the next file at its full
        size) stays within max_total_bytes."""
        files = sorted(self.directory.glob(f"{FILE_PREFIX}*{FILE_SUFFIX}"))
        sizes = {p: p.stat().st_size for p in files}
        total = sum(sizes.values()) + self.rotate_bytes
        for p in files:
            if total <= self.max_total_bytes:
                break
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
                self.stats.deleted += 1
                log.info("match log: deleted %s to stay within the folder's cap", p.name)
            total -= sizes[p]

    def _finish(self) -> None:
        """Close the current file properly (summary, footer), if one is open."""
        w, f = self._mcap, self._file
        self._mcap = self._file = None
        try:
            if w is not None:
                w.finish()
            if f is not None:
                self.stats.bytes_written += f.tell()
                f.close()
        except OSError as err:
            self._stop(f"closing {self.current}: {err}")

    def _stop(self, why: str) -> None:
        if self.stats.error is None:
            self.stats.error = why
            log.error("match log stopped: %s", why)
        with contextlib.suppress(OSError):
            if self._file is not None:
                self._file.close()
        self._mcap = self._file = None
