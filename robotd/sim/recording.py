"""Recording a real dataset (the paper's section 4.1 recorder) in the dataset layout.

The robot's omni camera gives frames stamped with ``time.monotonic_ns()``; the base
station's global camera gives the robot's pose on a ZeroMQ topic (JSON, the ``pose``
message shape: ``x``, ``y``, ``theta``, and ``t`` in unix seconds). A frame is labelled by
interpolating the two poses around its time (position linearly, heading along the
shorter arc) when both lie within ``max_gap_s`` of it; frames no label brackets are
dropped and counted. Frames wait in a short queue for the label after them to arrive.

Written like :mod:`robotd.sim.dataset_io` (folders 000-107, names carrying x, y, theta,
``labels.csv``, ``meta.json``), except that ``labels.csv`` grows row by row (a recording
cannot be re-rendered), has empty ``render_seed``/``obstacles``/``ball`` and two more
columns: ``t_unix`` (the frame's wall time) and ``label_gap_s`` (distance to the nearer
label). A new run in the same directory continues the frame numbers. Recording stops
when the written bytes reach ``max_bytes`` or the disk's free space falls below
``min_free_bytes``.
"""

from __future__ import annotations

import bisect
import csv
import json
import os
import shutil
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from robotd import untrusted_json
from robotd.angles import wrap_angle
from robotd.errors import ConfigError
from robotd.field import Grid
from robotd.sim.dataset_io import (
    CSV_FIELDS,
    CSV_NAME,
    META_NAME,
    encode_image,
    iter_labels,
    read_meta,
    write_atomic,
)

RECORD_LAYOUT = "robotd-record/1"
RECORD_FIELDS = (*CSV_FIELDS, "t_unix", "label_gap_s")
LABEL_HISTORY = 2000  # poses kept for matching (~40 s at 50 Hz)
NS = 1_000_000_000
MAX_LABEL_T_UNIX = 1e11  # unix seconds (year ~5100): anything later is not a clock
MAX_FRAME_DIGITS = 12  # a frame number this long is 30 years of frames at 1000 Hz


@dataclass(frozen=True)
class Label:
    """A global-camera pose at monotonic time ``t_ns``."""

    t_ns: int
    x: float
    y: float
    theta: float


def parse_label(
    payload: bytes, *, robot: str, wall_to_mono_ns: int, latency_ns: int, now_ns: int
) -> Label | None:
    """A :class:`Label` from a JSON pose message, or None when it is for another robot.

    ``t`` (unix s) is moved onto the monotonic clock by ``wall_to_mono_ns``; without ``t``
    the receipt time ``now_ns`` less ``latency_ns`` is used.

    Raises ValueError naming what is wrong for a malformed message.
    """
    msg = untrusted_json.loads(payload, what="label")  # UntrustedJsonError is a ValueError
    if not isinstance(msg, dict):
        raise ValueError(f"label must be a JSON object, got {type(msg).__name__}")
    if msg.get("v", 1) != 1:
        raise ValueError(f"label has schema version {msg.get('v')!r}, this recorder reads 1")
    if "robot" in msg and msg["robot"] != robot:
        return None
    x, y, theta = (_label_number(msg, key) for key in ("x", "y", "theta"))
    if msg.get("t") is not None:
        t_unix = _label_number(msg, "t")
        if not 0.0 <= t_unix < MAX_LABEL_T_UNIX:
            raise ValueError(f"label t = {t_unix:g} s is not a unix time")
        t_ns = round(t_unix * NS) - wall_to_mono_ns
    else:
        t_ns = now_ns - latency_ns
    return Label(t_ns, x, y, wrap_angle(theta))


def _label_number(msg: dict[str, Any], key: str) -> float:
    """``msg[key]`` as a finite float; ValueError naming the key otherwise."""
    if key not in msg:
        raise ValueError(f"label needs numbers x, y, theta; {key} is missing")
    try:
        return untrusted_json.finite_number(msg[key])
    except untrusted_json.UntrustedJsonError as err:
        raise ValueError(f"label {key} {err}") from None


def last_frame(labels_csv: bytes, source: str = CSV_NAME) -> int:
    """The highest frame number in a recording's labels.csv (its bytes), -1 when it has none.

    Raises ConfigError naming ``source`` and the line when the file is not one a recorder
    wrote: not UTF-8 CSV with exactly RECORD_FIELDS as header, rows of that many fields,
    each frame a decimal number.
    """
    if not labels_csv:
        return -1
    last = -1
    rows = iter_labels(labels_csv, source, columns=RECORD_FIELDS, exact=True)
    for n, row in enumerate(rows, start=1):
        frame = row["frame"]
        if not (frame.isascii() and frame.isdecimal() and len(frame) <= MAX_FRAME_DIGITS):
            raise ConfigError(
                f"{source} row {n} after the header: frame {frame!r:.40} is not a frame number; "
                "the file was damaged or not written by the recorder: choose another --out"
            )
        last = max(last, int(frame))
    return last


@dataclass
class RecordStats:
    """Counters of one recording."""

    frames: int = 0
    written: int = 0
    unlabelled: int = 0
    off_grid: int = 0
    labels: int = 0
    bad_labels: int = 0
    bytes_written: int = 0
    stopped: str = ""
    first_frame: int = 0
    reasons: dict[str, int] = field(default_factory=dict)


class Recorder:
    """Matches frames to labels and writes them; not thread-safe, no I/O but the writes.

    Args:
        out_dir: the dataset directory (created; an earlier recording there is continued).
        fmt, quality: image format ("jpg" or "png") and JPEG quality.
        max_gap_s: a frame needs a label this close on each side (or one this close exactly).
        max_wait_s: a frame waits this long for the label after it, then is dropped.
        max_bytes, min_free_bytes: the disk cap (see the module docstring).
        wall_to_mono_ns: unix time minus monotonic time, ns (the label clock's offset).
    """

    def __init__(
        self,
        out_dir: str | os.PathLike[str],
        *,
        fmt: str = "jpg",
        quality: int = 90,
        max_gap_s: float = 0.1,
        max_wait_s: float = 0.5,
        max_bytes: int = 2_000_000_000,
        min_free_bytes: int = 200_000_000,
        wall_to_mono_ns: int | None = None,
        grid: Grid | None = None,
    ) -> None:
        if fmt not in ("jpg", "png"):
            raise ConfigError(f"image format {fmt!r}: use 'jpg' or 'png'")
        self.out = Path(out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        self.fmt, self.quality = fmt, quality
        self.max_gap_ns = round(max_gap_s * NS)
        self.max_wait_ns = round(max_wait_s * NS)
        self.max_bytes, self.min_free_bytes = max_bytes, min_free_bytes
        self.wall_to_mono_ns = (
            time.time_ns() - time.monotonic_ns() if wall_to_mono_ns is None else wall_to_mono_ns
        )
        self.grid = grid or Grid()
        self.stats = RecordStats()
        self._labels: deque[Label] = deque(maxlen=LABEL_HISTORY)
        self._pending: deque[tuple[int, np.ndarray]] = deque()
        self._next_frame = self._open()
        self.stats.first_frame = self._next_frame

    def _open(self) -> int:
        meta_path = self.out / META_NAME
        if meta_path.exists():
            meta = read_meta(meta_path)
            if meta.get("layout") != RECORD_LAYOUT:
                raise ConfigError(
                    f"{self.out} holds a {meta.get('layout')!r:.60} set, not a recording; "
                    "choose another --out"
                )
        else:
            meta = {"layout": RECORD_LAYOUT, "image_format": self.fmt, "created_unix": time.time()}
            write_atomic(meta_path, (json.dumps(meta, indent=2) + "\n").encode())
        csv_path = self.out / CSV_NAME
        data = csv_path.read_bytes() if csv_path.exists() else b""
        last = last_frame(data, str(csv_path))
        self._csv = open(csv_path, "a", newline="", encoding="utf-8")  # noqa: SIM115 - closed in close()
        self._writer = csv.writer(self._csv)
        if not data:
            self._writer.writerow(RECORD_FIELDS)
        elif not data.endswith(b"\n"):  # the last row's line end was lost (power cut)
            self._csv.write("\r\n")
        self._csv.flush()
        return last + 1

    def close(self) -> None:
        """Flush the CSV and close it (idempotent)."""
        if not self._csv.closed:
            self._csv.close()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # --- input ------------------------------------------------------------------------------

    def add_label(self, label: Label) -> None:
        """A pose from the base station (any order; kept sorted by time)."""
        self.stats.labels += 1
        if self._labels and label.t_ns < self._labels[-1].t_ns:
            items = list(self._labels)
            bisect.insort(items, label, key=lambda lb: lb.t_ns)
            self._labels = deque(items, maxlen=LABEL_HISTORY)
        else:
            self._labels.append(label)

    def add_frame(self, t_ns: int, image: np.ndarray) -> None:
        """A camera frame captured at monotonic ``t_ns``; labelled and written by :meth:`process`."""
        self.stats.frames += 1
        self._pending.append((t_ns, image))

    def label_at(self, t_ns: int) -> tuple[Label, float] | None:
        """The interpolated label at ``t_ns`` and the gap (s) to the nearer real label, or None."""
        times = [lb.t_ns for lb in self._labels]
        i = bisect.bisect_left(times, t_ns)
        after = self._labels[i] if i < len(times) else None
        before = self._labels[i - 1] if i > 0 else None
        if after is not None and after.t_ns == t_ns:
            return after, 0.0
        if before is None or after is None:
            return None
        if t_ns - before.t_ns > self.max_gap_ns or after.t_ns - t_ns > self.max_gap_ns:
            return None
        f = (t_ns - before.t_ns) / (after.t_ns - before.t_ns)
        theta = before.theta + f * wrap_angle(after.theta - before.theta)
        lb = Label(
            t_ns,
            before.x + f * (after.x - before.x),
            before.y + f * (after.y - before.y),
            wrap_angle(theta),
        )
        return lb, min(t_ns - before.t_ns, after.t_ns - t_ns) / NS

    # --- output -----------------------------------------------------------------------------

    def process(self, now_ns: int, *, final: bool = False) -> int:
        """Label and write every queued frame whose label is known; returns frames written.

        A frame still without labels after ``max_wait_s`` (or at ``final``) is dropped.
        """
        wrote = 0
        while self._pending and not self.stats.stopped:
            t_ns, image = self._pending[0]
            newest = self._labels[-1].t_ns if self._labels else None
            waiting = newest is None or newest < t_ns
            if waiting and not final and now_ns - t_ns < self.max_wait_ns:
                break
            self._pending.popleft()
            match = self.label_at(t_ns)
            if match is None:
                self._drop("no label within max_gap_s" if not waiting else "no label after it")
                continue
            wrote += self._write(t_ns, image, *match)
        if final:
            self._pending.clear()
        return wrote

    def _drop(self, reason: str) -> None:
        self.stats.unlabelled += 1
        self.stats.reasons[reason] = self.stats.reasons.get(reason, 0) + 1

    def _write(self, t_ns: int, image: np.ndarray, label: Label, gap_s: float) -> int:
        x, y, theta = round(label.x, 3), round(label.y, 3), round(label.theta, 3)
        try:
            cell = self.grid.cell_of(x, y)
        except ValueError:
            self.stats.off_grid += 1
            return 0
        data = encode_image(image, self.fmt, self.quality)
        if self.stats.bytes_written + len(data) > self.max_bytes:
            self.stats.stopped = f"disk cap of {self.max_bytes / 1e6:.0f} MB reached"
            return 0
        if shutil.disk_usage(self.out).free - len(data) < self.min_free_bytes:
            self.stats.stopped = f"less than {self.min_free_bytes / 1e6:.0f} MB free on the disk"
            return 0
        frame = self._next_frame
        self._next_frame += 1
        name = f"f{frame:06d}_x{x:.3f}_y{y:.3f}_t{theta:.3f}.{self.fmt}"
        rel = f"{cell:03d}/{name}"
        (self.out / f"{cell:03d}").mkdir(exist_ok=True)
        write_atomic(self.out / rel, data)
        t_unix = (t_ns + self.wall_to_mono_ns) / NS
        self._writer.writerow(
            [frame, cell, f"{x:.3f}", f"{y:.3f}", f"{theta:.3f}", "", "record", "", "", rel,
             f"{t_unix:.6f}", f"{gap_s:.4f}"]
        )  # fmt: skip
        self._csv.flush()
        self.stats.written += 1
        self.stats.bytes_written += len(data)
        return 1
