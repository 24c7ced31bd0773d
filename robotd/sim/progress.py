"""A small progress bar on stderr (no dependency): a redrawn line on a terminal,
a line every 10 % otherwise (logs, CI)."""

from __future__ import annotations

import sys
import time
from typing import TextIO

BAR_WIDTH = 30
MIN_REDRAW_S = 0.1  # a terminal redraw at most this often


class ProgressBar:
    """Call with (done, total); ``close()`` ends the line. Shows rate and time left."""

    def __init__(self, label: str, *, stream: TextIO | None = None) -> None:
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._t0 = time.monotonic()
        self._first_done: int | None = None
        self._last_draw = 0.0
        self._last_decile = -1
        self._drawn = False

    def __call__(self, done: int, total: int) -> None:
        now = time.monotonic()
        if self._first_done is None:
            self._first_done, self._t0 = done, now  # resumed frames do not count for the rate
        frac = done / total if total else 1.0
        rate = (done - self._first_done) / (now - self._t0) if now > self._t0 else 0.0
        left = (total - done) / rate if rate > 0 else float("nan")
        eta = f"{left:5.0f} s left" if left == left else "   ? s left"
        if self.tty:
            if now - self._last_draw < MIN_REDRAW_S and done < total:
                return
            filled = int(BAR_WIDTH * frac)
            bar = "#" * filled + "-" * (BAR_WIDTH - filled)
            self.stream.write(f"\r{self.label} [{bar}] {done}/{total} {rate:6.1f}/s {eta}")
            self._drawn = True
        else:
            decile = int(frac * 10)
            if decile == self._last_decile:
                return
            self._last_decile = decile
            self.stream.write(f"{self.label}: {done}/{total} ({frac:4.0%}) {rate:.1f}/s {eta}\n")
        self._last_draw = now
        self.stream.flush()

    def close(self) -> None:
        """Finish the terminal line."""
        if self.tty and self._drawn:
            self.stream.write("\n")
            self.stream.flush()
