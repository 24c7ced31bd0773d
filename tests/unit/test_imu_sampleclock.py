"""Batch timestamps converge to the chip's sampling instants and learn its clock error."""

from __future__ import annotations

import numpy as np
import pytest

from robotd.sensors.imu.sampleclock import SampleClockTracker

P_NS = 5_000_000


def simulate(osc_error: float, jitter_ns: float, seconds: float = 10.0, seed: int = 0):
    """A chip sampling every P/(1+osc_error), read by a thread waking every ~P with jitter."""
    rng = np.random.default_rng(seed)
    true_p = P_NS / (1.0 + osc_error)
    phase = rng.uniform(0, true_p)
    tracker = SampleClockTracker(P_NS)
    t, k_read, errors = 0.0, 0, []
    while t < seconds * 1e9:
        t += P_NS + rng.uniform(0, jitter_ns)
        k_now = int((t - phase) // true_p)  # samples 0..k_now exist at time t
        n = k_now - k_read + 1 if k_read <= k_now else 0
        if n > 0:
            stamps = tracker.stamp(n, round(t))
            truth = [phase + (k_read + i) * true_p for i in range(n)]
            errors += [s - x for s, x in zip(stamps, truth, strict=True)]
            k_read = k_now + 1
    return tracker, np.asarray(errors)


@pytest.mark.parametrize("osc_error", [0.0, 0.002, -0.01, 0.03])
def test_timestamps_converge_within_the_read_jitter(osc_error: float) -> None:
    tracker, errors = simulate(osc_error, jitter_ns=1_000_000)
    late = errors[len(errors) // 2 :]
    assert np.abs(late).max() < 1_000_000  # within the 1 ms wake-up jitter
    assert abs(late.mean()) < 300_000
    assert tracker.period_ns == pytest.approx(P_NS / (1 + osc_error), rel=1e-3)


def test_stamps_are_within_the_bounds_a_read_gives() -> None:
    tracker = SampleClockTracker(P_NS)
    stamps = tracker.stamp(3, 100_000_000)
    assert stamps[-1] <= 100_000_000 and stamps[-1] > 100_000_000 - P_NS
    assert np.diff(stamps).tolist() == [P_NS, P_NS]
    later = tracker.stamp(1, 105_000_000, first_after_ns=104_000_000)
    assert 104_000_000 <= later[0] <= 105_000_000


def test_reset_restarts_the_phase_but_keeps_the_period() -> None:
    tracker, _ = simulate(0.01, jitter_ns=500_000)
    learnt = tracker.period_ns
    tracker.reset()
    assert tracker.period_ns == learnt
    (t,) = tracker.stamp(1, 50_000_000_000)
    assert 50_000_000_000 - learnt < t <= 50_000_000_000
