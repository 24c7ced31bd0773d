"""Counters and state of an :class:`~firmware_iface.link.McuLink` (what `health` reports)."""

from __future__ import annotations

import enum
import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Any


class LinkState(enum.Enum):
    """Where the link's supervisor is."""

    IDLE = "idle"
    CONNECTING = "connecting"
    HANDSHAKE = "handshake"
    CONNECTED = "connected"
    BACKOFF = "backoff"
    CLOSED = "closed"


@dataclass
class LinkStats:
    """Everything the link counts since it was made. RTTs in milliseconds."""

    state: LinkState = LinkState.IDLE
    connects: int = 0
    disconnects: int = 0
    silences: int = 0  # connections dropped because the MCU went quiet
    handshake_failures: int = 0
    version_mismatches: int = 0
    mcu_resets: int = 0
    rx_bytes: int = 0
    rx_frames: int = 0
    rx_errors: int = 0
    rx_errors_by_kind: Counter[str] = field(default_factory=Counter)
    lost_frames: int = 0  # gaps in the MCU's sequence numbers
    rx_queue_dropped: int = 0
    tx_frames: int = 0
    tx_bytes: int = 0
    tx_dropped: int = 0
    heartbeats_sent: int = 0
    heartbeats_acked: int = 0
    rtt_ms_last: float = math.nan
    rtt_ms_min: float = math.nan
    rtt_ms_max: float = math.nan
    rtt_ms_mean: float = math.nan
    last_error: str = ""

    def add_rtt(self, rtt_ms: float) -> None:
        """Record one heartbeat round trip."""
        n = self.heartbeats_acked
        self.heartbeats_acked = n + 1
        self.rtt_ms_last = rtt_ms
        if n == 0:
            self.rtt_ms_min = self.rtt_ms_max = self.rtt_ms_mean = rtt_ms
            return
        self.rtt_ms_min = min(self.rtt_ms_min, rtt_ms)
        self.rtt_ms_max = max(self.rtt_ms_max, rtt_ms)
        self.rtt_ms_mean += (rtt_ms - self.rtt_ms_mean) / (n + 1)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form (NaN RTTs become None)."""
        out: dict[str, Any] = {}
        for k, v in vars(self).items():
            if isinstance(v, LinkState):
                v = v.value
            elif isinstance(v, Counter):
                v = dict(v)
            elif isinstance(v, float) and math.isnan(v):
                v = None
            out[k] = v
        return out
