"""Structured logs to stdout (the journal under systemd), repeats rate-limited.

Each record is one line: ``level=warning logger=robotd.daemon msg="..." key=value``
(logfmt). Extra fields come from ``log.info("...", extra={"fields": {...}})``. When
stdout is the journal ($JOURNAL_STREAM set), each line starts with the ``<N>`` priority
prefix of sd-daemon(3) so journalctl shows the right level; the timestamp is then left to
the journal.

A fault that repeats (a gyro read failing at 200 Hz) must not flood the journal: the
:class:`RepeatFilter` lets the first ``burst`` records of one message template through in
each ``window_s`` and then counts; the next record that passes says how many were held
back.
"""

from __future__ import annotations

import logging
import os
import sys
import time
from collections.abc import Callable
from typing import Any, Final, TextIO

LOG_REPEAT_WINDOW_S: Final = 10.0
LOG_REPEAT_BURST: Final = 5

# sd-daemon(3) priorities: <3> err, <4> warning, <6> info, <7> debug.
_SD_PRIORITY: Final = {
    logging.CRITICAL: 2,
    logging.ERROR: 3,
    logging.WARNING: 4,
    logging.INFO: 6,
    logging.DEBUG: 7,
}


def _quote(value: Any) -> str:
    text = str(value)
    if text and all(c.isalnum() or c in "._-:/+@" for c in text):
        return text
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'


class LogfmtFormatter(logging.Formatter):
    """One ``key=value`` line per record; ``journal=True`` adds the ``<N>`` prefix."""

    def __init__(self, *, journal: bool = False) -> None:
        super().__init__()
        self.journal = journal

    def format(self, record: logging.LogRecord) -> str:
        parts = []
        if not self.journal:
            stamp = time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime(record.created))
            parts.append(f"ts={stamp}.{int(record.msecs):03d}")
        parts += [
            f"level={record.levelname.lower()}",
            f"logger={record.name}",
            f"msg={_quote(record.getMessage())}",
        ]
        fields = getattr(record, "fields", None)
        if isinstance(fields, dict):
            parts += [f"{k}={_quote(v)}" for k, v in fields.items()]
        suppressed = getattr(record, "suppressed", 0)
        if suppressed:
            parts.append(f"repeats_suppressed={suppressed}")
        if record.exc_info:
            parts.append(f"exc={_quote(self.formatException(record.exc_info))}")
        line = " ".join(parts)
        if self.journal:
            line = f"<{_SD_PRIORITY.get(record.levelno, 6)}>{line}"
        return line


class RepeatFilter(logging.Filter):
    """Passes at most ``burst`` records per message template per ``window_s``."""

    def __init__(
        self,
        *,
        window_s: float = LOG_REPEAT_WINDOW_S,
        burst: int = LOG_REPEAT_BURST,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__()
        self.window_s = window_s
        self.burst = burst
        self._clock = clock
        # (logger, level, template) -> [window start, passed in window, held back]
        self._seen: dict[tuple[str, int, str], list[float]] = {}

    def filter(self, record: logging.LogRecord) -> bool:
        key = (record.name, record.levelno, str(record.msg))
        now = self._clock()
        entry = self._seen.get(key)
        if entry is None or now - entry[0] >= self.window_s:
            held = int(entry[2]) if entry else 0
            self._seen[key] = [now, 1.0, 0.0]
            if held:
                record.suppressed = held
            if len(self._seen) > 1000:  # forget templates not seen for a while
                self._prune(now)
            return True
        if entry[1] < self.burst:
            entry[1] += 1
            return True
        entry[2] += 1
        return False

    def _prune(self, now: float) -> None:
        for k in [k for k, e in self._seen.items() if now - e[0] >= self.window_s]:
            del self._seen[k]


def setup_logging(level: str = "INFO", *, stream: TextIO | None = None) -> logging.Handler:
    """Route the ``robotd`` and ``firmware_iface`` loggers to ``stream`` (stdout).

    Returns the handler so a caller (a test, or a second daemon in one process) can
    remove it again. Idempotent in effect: an earlier handler from here is replaced.
    """
    handler = logging.StreamHandler(stream or sys.stdout)
    handler.setFormatter(LogfmtFormatter(journal=bool(os.environ.get("JOURNAL_STREAM"))))
    handler.addFilter(RepeatFilter())
    handler.set_name("robotd-logfmt")
    for name in ("robotd", "firmware_iface"):
        logger = logging.getLogger(name)
        for old in [h for h in logger.handlers if h.get_name() == "robotd-logfmt"]:
            logger.removeHandler(old)
        logger.addHandler(handler)
        logger.setLevel(level)
        logger.propagate = False
    return handler


def remove_logging(handler: logging.Handler) -> None:
    """Undo :func:`setup_logging`."""
    for name in ("robotd", "firmware_iface"):
        logger = logging.getLogger(name)
        logger.removeHandler(handler)
        logger.propagate = True
