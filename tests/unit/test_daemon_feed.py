"""MeasurementFeed: samples reach the filter in time order, late ones are dropped."""

from __future__ import annotations

from robotd.daemon.feed import MeasurementFeed

MS = 1_000_000


class Clock:
    def __init__(self) -> None:
        self.ns = 1_000_000_000

    def __call__(self) -> int:
        return self.ns


def test_samples_wait_for_the_slowest_stream_and_go_in_in_time_order() -> None:
    clock = Clock()
    feed = MeasurementFeed(clock_ns=clock)
    got: list[tuple[int, str]] = []

    def apply(t_ns: int, what: str) -> None:
        got.append((t_ns, what))

    t0 = clock.ns
    feed.push(t0 - 12 * MS, apply, "gyro", stream="imu")
    feed.push(t0 - 1 * MS, apply, "odo", stream="odometry")  # fresh
    assert feed.flush() == 1  # only what the IMU has passed
    assert feed.wait_ns == 12 * MS
    feed.push(t0 - 8 * MS, apply, "gyro", stream="imu")  # the rest of its FIFO batch
    feed.push(t0 - 3 * MS, apply, "gyro", stream="imu")
    assert feed.flush() == 2 and len(feed) == 1  # the odometry at -1 ms still waits
    feed.push(t0 + 1 * MS, apply, "gyro", stream="imu")
    assert feed.flush() == 1
    assert got == [
        (t0 - 12 * MS, "gyro"), (t0 - 8 * MS, "gyro"), (t0 - 3 * MS, "gyro"), (t0 - 1 * MS, "odo")
    ]  # fmt: skip


def test_after_a_stall_the_backlog_goes_in_at_once() -> None:
    clock = Clock()
    feed = MeasurementFeed(clock_ns=clock)
    clock.ns += 300 * MS  # the loop stalled; both streams' samples arrive together
    for k in range(30):
        t = clock.ns - 300 * MS + k * 10 * MS
        feed.push(t, lambda t: None, stream="odometry")
        feed.push(t + 2 * MS, lambda t: None, stream="imu")
    # no fixed wait: all but the IMU's newest, which is newer than any odometry yet
    assert feed.flush() == 59 and len(feed) == 1
    assert feed.wait_ns == 10 * MS


def test_a_stream_that_stops_is_not_waited_for_beyond_the_cap() -> None:
    clock = Clock()
    feed = MeasurementFeed(max_delay_s=0.15, clock_ns=clock)
    got: list[int] = []
    feed.push(clock.ns, lambda t: got.append(t), stream="imu")  # then the IMU goes quiet
    for _ in range(40):
        clock.ns += 10 * MS
        feed.push(clock.ns, lambda t: got.append(t), stream="odometry")
        feed.flush()
    # odometry 150+ ms ahead of the IMU's last sample: applied up to the newest
    assert got[-1] == clock.ns and feed.wait_ns == 0
    assert got == sorted(got)


def test_a_sample_older_than_what_was_applied_is_dropped_not_replayed() -> None:
    clock = Clock()
    feed = MeasurementFeed(clock_ns=clock)
    got: list[int] = []
    feed.push(clock.ns, lambda t: got.append(t), stream="odometry")
    clock.ns += 100 * MS
    feed.flush()
    assert not feed.push(clock.ns - 150 * MS, lambda t: got.append(t), stream="imu")
    assert feed.dropped == 1 and len(got) == 1


def test_flush_until_and_flush_all() -> None:
    clock = Clock()
    feed = MeasurementFeed(clock_ns=clock)
    got: list[int] = []
    for dt in (5, 1, 3):
        feed.push(clock.ns - dt * MS, lambda t: got.append(t))
    assert feed.flush(until_ns=clock.ns - 2 * MS) == 2  # a vision fix captured then
    assert feed.flush_all() == 1 and len(feed) == 0
    assert got == sorted(got)
