"""Map the MCU's wrapping microsecond clock onto the host's ``time.monotonic_ns()``.

Every HEARTBEAT/HEARTBEAT_ACK pair gives one sample: the MCU read its clock somewhere
between the host's send and receive times. Like NTP's clock filter, the sample with the
smallest round trip among the recent ones is trusted most (its midpoint is the tightest
bound); the offset is taken from it. The MCU's crystal drifts (±50 ppm for an ATmega
resonator board is common), so the window is short and old samples age out.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

WRAP_US = 1 << 32  # MCU timestamps are u32 microseconds: they wrap every 71.6 minutes
SYNC_WINDOW = 32  # at the 20 Hz heartbeat: the best sample of the last 1.6 s


@dataclass(frozen=True)
class SyncSample:
    """One round trip: host send / receive times (ns) and the MCU time (unwrapped µs)."""

    t_send_ns: int
    t_recv_ns: int
    mcu_us: int

    @property
    def rtt_ns(self) -> int:
        """Round-trip time, ns."""
        return self.t_recv_ns - self.t_send_ns

    @property
    def offset_ns(self) -> int:
        """host_ns - mcu_ns at the midpoint of the round trip."""
        return (self.t_send_ns + self.t_recv_ns) // 2 - self.mcu_us * 1000


class McuClock:
    """Unwraps MCU timestamps and converts them to host monotonic ns."""

    def __init__(self, window: int = SYNC_WINDOW) -> None:
        self._samples: deque[SyncSample] = deque(maxlen=window)
        self._latest_us: int | None = None

    def reset(self) -> None:
        """Forget everything (the MCU rebooted: its clock restarted from zero)."""
        self._samples.clear()
        self._latest_us = None

    @property
    def synced(self) -> bool:
        """True once at least one round trip was observed."""
        return bool(self._samples)

    def unwrap(self, mcu_time_us: int) -> int:
        """The 64-bit µs count for a u32 timestamp, nearest to the latest one seen."""
        if self._latest_us is None:
            self._latest_us = mcu_time_us
            return mcu_time_us
        base = self._latest_us - (self._latest_us % WRAP_US)
        best = base + mcu_time_us
        for cand in (best - WRAP_US, best + WRAP_US):
            if abs(cand - self._latest_us) < abs(best - self._latest_us):
                best = cand
        self._latest_us = max(self._latest_us, best)
        return best

    def add_round_trip(self, t_send_ns: int, t_recv_ns: int, mcu_time_us: int) -> SyncSample:
        """Record one HEARTBEAT round trip; returns the sample (its rtt_ns is the RTT)."""
        s = SyncSample(t_send_ns, t_recv_ns, self.unwrap(mcu_time_us))
        self._samples.append(s)
        return s

    def offset_ns(self) -> int | None:
        """host_ns - mcu_ns from the best recent sample, None before the first one."""
        if not self._samples:
            return None
        return min(self._samples, key=lambda s: s.rtt_ns).offset_ns

    def to_host_ns(self, mcu_time_us: int) -> int | None:
        """Host monotonic ns of an MCU timestamp; None until the first round trip."""
        off = self.offset_ns()
        if off is None:
            return None
        return self.unwrap(mcu_time_us) * 1000 + off
