"""robotd.sensors.clock.rate_hz: the rate the camera and IMU sources report on health."""

from __future__ import annotations

import collections

from robotd.sensors.clock import rate_hz


def test_rate_is_intervals_over_span() -> None:
    assert rate_hz([]) == 0.0 and rate_hz([5]) == 0.0
    assert rate_hz([0, 10_000_000, 20_000_000, 30_000_000]) == 100.0  # 3 gaps in 30 ms
    recent = collections.deque([1_000_000_000 + k * 33_333_333 for k in range(30)], maxlen=30)
    assert abs(rate_hz(recent) - 30.0) < 1e-6
    assert rate_hz([7, 7, 7]) == 0.0  # identical stamps: no span, no rate (not a division error)
