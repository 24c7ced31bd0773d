"""MeasurementFeed: samples reach the filter in time order, late ones are dropped."""

from __future__ import annotations

from robotd.daemon.feed import MeasurementFeed


class Clock:
    def __init__(self) -> None:
        self.ns = 1_000_000_000

    def __call__(self) -> int:
        return self.ns


def test_samples_are_applied_in_time_order_after_the_delay() -> None:
    clock = Clock()
    feed = MeasurementFeed(delay_s=0.02, clock_ns=clock)
    got: list[tuple[int, str]] = []

    def apply(t_ns: int, what: str) -> None:
        got.append((t_ns, what))

    t0 = clock.ns
    feed.push(t0 - 1_000_000, apply, "odo")  # fresh
    feed.push(t0 - 8_000_000, apply, "gyro")  # older, arrives later (a FIFO batch)
    assert feed.flush() == 0  # both are younger than the 20 ms wait
    clock.ns += 30_000_000
    assert feed.flush() == 2
    assert got == [(t0 - 8_000_000, "gyro"), (t0 - 1_000_000, "odo")]


def test_a_sample_older_than_what_was_applied_is_dropped_not_replayed() -> None:
    clock = Clock()
    feed = MeasurementFeed(delay_s=0.02, clock_ns=clock)
    got: list[int] = []
    feed.push(clock.ns, lambda t: got.append(t))
    clock.ns += 100_000_000
    feed.flush()
    assert not feed.push(clock.ns - 150_000_000, lambda t: got.append(t))
    assert feed.dropped == 1 and len(got) == 1


def test_the_wait_grows_with_lateness_and_shrinks_again() -> None:
    clock = Clock()
    feed = MeasurementFeed(delay_s=0.02, clock_ns=clock)
    feed.push(clock.ns - 60_000_000, lambda t: None)  # 60 ms late
    assert feed.delay_ns == 90_000_000  # 1.5 x
    for _ in range(500):  # then punctual samples for longer than the window
        clock.ns += 2_000_000
        feed.push(clock.ns - 1_000_000, lambda t: None)
        feed.flush()
    assert feed.delay_ns == 20_000_000


def test_flush_until_and_flush_all() -> None:
    clock = Clock()
    feed = MeasurementFeed(clock_ns=clock)
    got: list[int] = []
    for dt in (5, 1, 3):
        feed.push(clock.ns - dt * 1_000_000, lambda t: got.append(t))
    assert feed.flush(until_ns=clock.ns - 2_000_000) == 2  # a vision fix captured then
    assert feed.flush_all() == 1 and len(feed) == 0
    assert got == sorted(got)
