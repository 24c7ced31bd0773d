"""systemd's notify protocol: READY=1, WATCHDOG=1, STATUS=..., STOPPING=1.

This is systemd's own small reference implementation (sd_notify(3), "Notes"), written
out here instead of a dependency: it is one datagram on an AF_UNIX socket, the PyPI
packages for it are unmaintained or pull in libsystemd bindings that need a C build,
and we want the send to be non-blocking and to never raise into the daemon. Outside
systemd ($NOTIFY_SOCKET unset) every call is a no-op that returns False.

The watchdog interval comes from $WATCHDOG_USEC (and applies only to our pid when
$WATCHDOG_PID is set); the daemon pings at half of it, as sd_watchdog_enabled(3) advises.
"""

from __future__ import annotations

import logging
import os
import socket
from collections.abc import Mapping

from robotd.resource import ClosingContext

log = logging.getLogger(__name__)


class SdNotifier(ClosingContext):
    """Sends notify messages to ``$NOTIFY_SOCKET`` (a path, or ``@name`` = abstract)."""

    def __init__(self, env: Mapping[str, str] | None = None) -> None:
        env = os.environ if env is None else env
        self.address: str | bytes | None = None
        path = env.get("NOTIFY_SOCKET", "")
        if path.startswith("@"):
            # Linux abstract namespace: the name starts with a NUL byte, not with '@'.
            self.address = b"\0" + path[1:].encode()
        elif path.startswith("/"):
            self.address = path
        elif path:
            log.warning("NOTIFY_SOCKET=%r is neither a path nor @abstract; not notifying", path)
        self.watchdog_usec = _watchdog_usec(env)
        self._sock: socket.socket | None = None
        self.sent: list[str] = []  # what was sent, for tests and the health report
        self.errors = 0

    @property
    def enabled(self) -> bool:
        """Whether there is a notify socket to talk to."""
        return self.address is not None

    @property
    def watchdog_interval_s(self) -> float | None:
        """How often to send WATCHDOG=1 (half of WATCHDOG_USEC), or None without a watchdog."""
        return None if self.watchdog_usec is None else self.watchdog_usec / 2e6

    def notify(self, *lines: str) -> bool:
        """Send ``KEY=VALUE`` lines as one datagram; False if not sent (never raises)."""
        if self.address is None:
            return False
        message = "\n".join(lines)
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                # A full receiver queue must cost us a lost ping, never a stalled loop.
                self._sock.setblocking(False)
            self._sock.sendto(message.encode("utf-8"), self.address)
        except OSError as err:
            self.errors += 1
            if self.errors <= 3:
                log.warning("sd_notify to %r failed: %s", self.address, err)
            return False
        self.sent.append(message)
        del self.sent[:-100]  # keep the last 100
        return True

    def ready(self, status: str | None = None) -> bool:
        """READY=1 (and STATUS=), once the daemon serves."""
        return self.notify("READY=1", *([f"STATUS={status}"] if status else []))

    def watchdog(self) -> bool:
        """WATCHDOG=1: only call this when the loop and the pipeline are known alive."""
        return self.notify("WATCHDOG=1")

    def status(self, text: str) -> bool:
        """STATUS=<one line> (shown by systemctl status)."""
        return self.notify(f"STATUS={text.splitlines()[0] if text else ''}")

    def stopping(self) -> bool:
        """STOPPING=1 at the start of shutdown."""
        return self.notify("STOPPING=1")

    def close(self) -> None:
        """Close the socket (idempotent)."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None


def _watchdog_usec(env: Mapping[str, str]) -> int | None:
    text = env.get("WATCHDOG_USEC")
    if not text:
        return None
    pid = env.get("WATCHDOG_PID")
    if pid and pid.strip() != str(os.getpid()):
        return None  # the watchdog is meant for another process (e.g. our parent)
    try:
        usec = int(text)
    except ValueError:
        log.warning("WATCHDOG_USEC=%r is not an integer; watchdog pings off", text)
        return None
    return usec if usec > 0 else None
