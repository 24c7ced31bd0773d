"""Per-component health: state (ok / degraded / failed), reason, rates, latencies, faults.

Components report as they run (``health.component("imu").tick("samples")``); the daemon
publishes :meth:`Health.snapshot` on the ``health`` topic and uses :meth:`Health.status_line`
for systemd's STATUS=. Times come from ``time.monotonic_ns`` unless a clock is injected.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from typing import Any, Final

STATE_ORDER: Final = {"ok": 0, "degraded": 1, "failed": 2}
RATE_WINDOW_S: Final = 2.0  # rates are averaged over this much recent history
LATENCY_SAMPLES: Final = 512  # the percentile window


class RateMeter:
    """Events per second over the last ``window_s`` seconds."""

    def __init__(self, clock_ns: Callable[[], int], window_s: float = RATE_WINDOW_S) -> None:
        self._clock_ns = clock_ns
        self._window_ns = int(window_s * 1e9)
        self._stamps: deque[int] = deque()
        self._start_ns = clock_ns()
        self.total = 0

    def tick(self, n: int = 1) -> None:
        """Count ``n`` events now."""
        now = self._clock_ns()
        self._stamps.extend([now] * n)
        self.total += n
        self._trim(now)

    def _trim(self, now: int) -> None:
        limit = now - self._window_ns
        while self._stamps and self._stamps[0] < limit:
            self._stamps.popleft()

    def rate_hz(self) -> float:
        """The recent rate; over a shorter span while the meter is younger than its window."""
        now = self._clock_ns()
        self._trim(now)
        span_ns = min(self._window_ns, max(now - self._start_ns, 1))
        return len(self._stamps) * 1e9 / span_ns


class LatencyStats:
    """The last LATENCY_SAMPLES durations in milliseconds and their percentiles."""

    def __init__(self, size: int = LATENCY_SAMPLES) -> None:
        self._samples: deque[float] = deque(maxlen=size)

    def add_ms(self, ms: float) -> None:
        """Record one duration in ms."""
        self._samples.append(ms)

    def summary(self) -> dict[str, float | int]:
        """``{"p50", "p99", "n"}`` in ms (zeros when empty)."""
        if not self._samples:
            return {"p50": 0.0, "p99": 0.0, "n": 0}
        ordered = sorted(self._samples)
        n = len(ordered)
        return {
            "p50": ordered[(n - 1) // 2],
            "p99": ordered[min(n - 1, int(0.99 * n))],
            "n": n,
        }


class Component:
    """One part of the pipeline as health sees it."""

    def __init__(self, name: str, clock_ns: Callable[[], int]) -> None:
        self.name = name
        self._clock_ns = clock_ns
        self.state = "degraded"
        self.reason: str | None = "starting"
        self.restarts = 0
        self.faults: dict[str, int] = {}
        self.rates: dict[str, RateMeter] = {}
        self.latencies: dict[str, LatencyStats] = {}
        self.changed_ns = clock_ns()
        self.ok_ns = -1

    def set(self, state: str, reason: str | None = None) -> None:
        """Set the state; ``reason`` says why it is not ok and what to do."""
        if state not in STATE_ORDER:
            raise ValueError(f"state must be one of {list(STATE_ORDER)}, got {state!r}")
        now = self._clock_ns()
        if (state, reason) != (self.state, self.reason):
            self.changed_ns = now
        if state == "ok":
            self.ok_ns = now  # the last time the part said it works (each frame, each batch)
        self.state = state
        self.reason = None if state == "ok" else reason

    def ok(self) -> None:
        """Working as designed."""
        self.set("ok")

    def degraded(self, reason: str) -> None:
        """Working, but worse (a fallback, errors that were retried)."""
        self.set("degraded", reason)

    def failed(self, reason: str) -> None:
        """Not working at all."""
        self.set("failed", reason)

    def tick(self, what: str, n: int = 1) -> None:
        """Count ``n`` events of ``what`` (rates in Hz on the health topic)."""
        meter = self.rates.get(what)
        if meter is None:
            meter = self.rates[what] = RateMeter(self._clock_ns)
        meter.tick(n)

    def rate_hz(self, what: str) -> float:
        """The current rate of ``what`` (0 if never counted)."""
        meter = self.rates.get(what)
        return meter.rate_hz() if meter else 0.0

    def latency_ms(self, what: str, ms: float) -> None:
        """Record one latency of ``what`` in milliseconds."""
        stats = self.latencies.get(what)
        if stats is None:
            stats = self.latencies[what] = LatencyStats()
        stats.add_ms(ms)

    def fault(self, what: str, n: int = 1) -> None:
        """Count a fault (an I2C error, a CRC error, a restart cause)."""
        self.faults[what] = self.faults.get(what, 0) + n

    def snapshot(self) -> dict[str, Any]:
        """The JSON form (messages.schema.json ``component``)."""
        return {
            "state": self.state,
            "reason": self.reason,
            "restarts": self.restarts,
            "rates_hz": {k: round(m.rate_hz(), 3) for k, m in self.rates.items()},
            "latency_ms": {k: s.summary() for k, s in self.latencies.items()},
            "faults": dict(self.faults),
        }


class Health:
    """All components; the worst state is the daemon's state."""

    def __init__(self, clock_ns: Callable[[], int] = time.monotonic_ns) -> None:
        self._clock_ns = clock_ns
        self.components: dict[str, Component] = {}

    def component(self, name: str) -> Component:
        """The component called ``name`` (created, 'starting', on first use)."""
        comp = self.components.get(name)
        if comp is None:
            comp = self.components[name] = Component(name, self._clock_ns)
        return comp

    def state(self) -> str:
        """The worst component state ('ok' with no components)."""
        worst = "ok"
        for comp in self.components.values():
            if STATE_ORDER[comp.state] > STATE_ORDER[worst]:
                worst = comp.state
        return worst

    def status_line(self) -> str:
        """One line for systemd STATUS= and the health message: state and what is wrong."""
        bad = [
            f"{c.name} {c.state}: {c.reason}" if c.reason else f"{c.name} {c.state}"
            for c in self.components.values()
            if c.state != "ok"
        ]
        return f"{self.state()}" + (" - " + "; ".join(bad) if bad else "")

    def snapshot(self) -> dict[str, dict[str, Any]]:
        """Every component's JSON form."""
        return {name: comp.snapshot() for name, comp in self.components.items()}
