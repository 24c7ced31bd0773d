"""Timestamps for samples that a chip takes on its own clock and we read in batches.

What a read tells us: every sample read at ``t_read`` existed by then (t ≤ t_read), and the
one after the newest did not exist yet (t_newest + P > t_read); a sample first seen now was
not there at the previous read. :class:`SampleClockTracker` predicts the newest sample from
the previous one plus n periods and clamps the prediction into those bounds. The period
itself is learnt from the long-run count (the chip's oscillator is off by up to a few per
cent), so timestamps are evenly spaced like the chip's samples, free of the reading thread's
jitter, and converge to within that jitter of the true sampling instants.
"""

from __future__ import annotations

LEARN_AFTER_S = 2.0  # before this much data the nominal period is used


class SampleClockTracker:
    """Sensing times (ns) of batches of samples read at known host times."""

    def __init__(self, nominal_period_ns: float) -> None:
        self.nominal_period_ns = float(nominal_period_ns)
        self.period_ns = float(nominal_period_ns)
        self._newest: float | None = None
        self._prev_read: int | None = None
        self._anchor: tuple[int, int] | None = None  # (t_read, samples counted since)
        self._count = 0

    def reset(self) -> None:
        """Samples were lost (FIFO reset, chip reconfigured): restart the phase (keep the period)."""
        self._newest = None
        self._prev_read = None
        self._anchor = None
        self._count = 0

    def stamp(self, n: int, t_read: int, *, first_after_ns: int | None = None) -> list[int]:
        """Times of the ``n`` (>= 1) newest samples, oldest first, read at ``t_read``.

        ``first_after_ns``: a time the first of them is known to be later than (e.g. a poll
        that saw no data); the previous read is used when not given.
        """
        p = self.period_ns
        lower = float(t_read - p)  # the next sample was not there yet
        after = first_after_ns if first_after_ns is not None else self._prev_read
        if after is not None:
            lower = max(lower, after + (n - 1) * p)
        upper = float(t_read)
        if self._newest is None or abs(self._newest + n * p - t_read) > 3 * p:
            newest = max(lower, min(upper, t_read - p / 2))
            self._anchor, self._count = (t_read, 0), 0
        else:
            newest = min(upper, max(lower, self._newest + n * p))
            self._count += n
            self._learn(t_read)
        self._newest = newest
        self._prev_read = t_read
        return [round(newest - (n - 1 - i) * p) for i in range(n)]

    def _learn(self, t_read: int) -> None:
        if self._anchor is None:
            return
        t0, _ = self._anchor
        span_s = (t_read - t0) / 1e9
        if span_s >= LEARN_AFTER_S and self._count > 0:
            estimate = (t_read - t0) / self._count
            # Trust it only within the datasheet's ±5 %; beyond that something else is wrong.
            if abs(estimate / self.nominal_period_ns - 1.0) < 0.06:
                self.period_ns = estimate
