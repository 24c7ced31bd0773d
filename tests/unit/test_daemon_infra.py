"""The daemon's plumbing: sd_notify datagrams, health, supervision with backoff, logs."""

from __future__ import annotations

import asyncio
import io
import itertools
import logging
import os
import socket
import uuid

import pytest

from robotd.daemon.health import Health, LatencyStats, RateMeter
from robotd.daemon.logs import LogfmtFormatter, RepeatFilter, remove_logging, setup_logging
from robotd.daemon.sdnotify import SdNotifier
from robotd.daemon.supervisor import Supervisor
from robotd.errors import HardwareError

# --- sd_notify ------------------------------------------------------------------------


def _receiver(abstract: bool, tmp_path) -> tuple[socket.socket, str]:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    if abstract:
        name = f"robotd-test-{uuid.uuid4().hex}"
        sock.bind(b"\0" + name.encode())
        return sock, "@" + name
    path = str(tmp_path / "notify.sock")
    sock.bind(path)
    return sock, path


@pytest.mark.parametrize("abstract", [False, True])
def test_sd_notify_sends_datagrams(abstract: bool, tmp_path) -> None:
    recv, address = _receiver(abstract, tmp_path)
    recv.settimeout(1.0)
    try:
        with SdNotifier({"NOTIFY_SOCKET": address}) as notifier:
            assert notifier.enabled
            assert notifier.ready("serving")
            assert recv.recv(4096) == b"READY=1\nSTATUS=serving"
            assert notifier.watchdog()
            assert recv.recv(4096) == b"WATCHDOG=1"
            assert notifier.status("two\nlines")
            assert recv.recv(4096) == b"STATUS=two"
            assert notifier.stopping()
            assert recv.recv(4096) == b"STOPPING=1"
            assert notifier.sent[-1] == "STOPPING=1"
    finally:
        recv.close()


def test_sd_notify_is_a_no_op_outside_systemd() -> None:
    notifier = SdNotifier({})
    assert not notifier.enabled
    assert not notifier.ready()
    assert notifier.watchdog_interval_s is None


def test_sd_notify_survives_a_missing_socket(tmp_path) -> None:
    notifier = SdNotifier({"NOTIFY_SOCKET": str(tmp_path / "gone.sock")})
    assert notifier.watchdog() is False
    assert notifier.errors == 1
    notifier.close()


def test_watchdog_interval_is_half_and_pid_checked() -> None:
    assert SdNotifier({"WATCHDOG_USEC": "4000000"}).watchdog_interval_s == 2.0
    mine = {"WATCHDOG_USEC": "4000000", "WATCHDOG_PID": str(os.getpid())}
    assert SdNotifier(mine).watchdog_interval_s == 2.0
    other = {"WATCHDOG_USEC": "4000000", "WATCHDOG_PID": str(os.getpid() + 1)}
    assert SdNotifier(other).watchdog_interval_s is None
    assert SdNotifier({"WATCHDOG_USEC": "soon"}).watchdog_interval_s is None


# --- health ---------------------------------------------------------------------------


class FakeClock:
    def __init__(self) -> None:
        self.ns = 0

    def __call__(self) -> int:
        return self.ns


def test_rate_meter_counts_over_its_window() -> None:
    clock = FakeClock()
    meter = RateMeter(clock, window_s=2.0)
    for _ in range(400):  # 200 Hz for 2 s
        clock.ns += 5_000_000
        meter.tick()
    assert meter.rate_hz() == pytest.approx(200.0, rel=0.01)
    clock.ns += 3_000_000_000  # then silence
    assert meter.rate_hz() == 0.0
    assert meter.total == 400


def test_latency_percentiles() -> None:
    stats = LatencyStats(size=100)
    for ms in range(1, 101):
        stats.add_ms(float(ms))
    s = stats.summary()
    assert s["n"] == 100 and s["p50"] == 50.0 and s["p99"] == 100.0
    assert LatencyStats().summary() == {"p50": 0.0, "p99": 0.0, "n": 0}


def test_health_state_is_the_worst_component() -> None:
    health = Health(FakeClock())
    health.component("imu").ok()
    health.component("camera").ok()
    assert health.state() == "ok" and health.status_line() == "ok"
    health.component("vision").failed("model missing: models/x.onnx")
    health.component("camera").degraded("frames late")
    assert health.state() == "failed"
    assert health.status_line() == (
        "failed - camera degraded: frames late; vision failed: model missing: models/x.onnx"
    )
    health.component("imu").fault("i2c_errno_121", 3)
    snap = health.snapshot()
    assert snap["imu"]["faults"] == {"i2c_errno_121": 3}
    assert snap["vision"]["reason"].startswith("model missing")
    with pytest.raises(ValueError, match="state must be one of"):
        health.component("imu").set("bad")


# --- supervisor -----------------------------------------------------------------------


async def test_supervisor_restarts_with_growing_backoff_and_calls_on_failure() -> None:
    health = Health()
    failures: list[str] = []
    sup = Supervisor(
        health, on_failure=lambda name, err: failures.append(f"{name}: {err}"),
        backoff_min_s=0.01, backoff_max_s=0.04,
    )  # fmt: skip
    starts: list[float] = []

    async def flaky() -> None:
        starts.append(asyncio.get_running_loop().time())
        if len(starts) < 5:
            raise HardwareError(f"gone {len(starts)}")
        health.component("imu").ok()
        await asyncio.sleep(3600)

    sup.start("imu", flaky)
    for _ in range(200):
        if len(starts) >= 5:
            break
        await asyncio.sleep(0.01)
    assert len(starts) == 5
    gaps = [b - a for a, b in itertools.pairwise(starts)]
    assert gaps[0] >= 0.009 and gaps[2] >= 0.039 and gaps[3] >= 0.039  # 0.01, 0.02, 0.04, 0.04
    assert failures == [f"imu: gone {i}" for i in range(1, 5)]
    comp = health.component("imu")
    assert comp.restarts == 4 and comp.faults["task_crash"] == 4 and comp.state == "ok"
    assert sup.alive("imu")
    await sup.stop()
    assert not sup.alive("imu")
    assert sup.tasks["imu"].history[:2] == ["start", "fail: HardwareError: gone 1"]


async def test_supervised_task_that_returns_is_finished() -> None:
    sup = Supervisor(Health())

    async def once() -> None:
        return None

    sup.start("once", once)
    await asyncio.sleep(0.01)
    assert sup.tasks["once"].finished and not sup.alive("once")
    sup.start("once", once)  # a finished task may be started again
    with pytest.raises(ValueError, match="already supervised"):
        sup.start("once", once)
    await sup.stop()


async def test_on_failure_that_raises_does_not_kill_supervision(caplog) -> None:
    def bad(_name: str, _err: BaseException) -> None:
        raise RuntimeError("handler bug")

    sup = Supervisor(Health(), on_failure=bad, backoff_min_s=0.01)
    runs = 0

    async def crash() -> None:
        nonlocal runs
        runs += 1
        raise ValueError("boom")

    sup.start("crash", crash)
    await asyncio.sleep(0.1)
    await sup.stop()
    assert runs >= 2
    assert "on_failure handler raised" in caplog.text


# --- logs -----------------------------------------------------------------------------


def test_logfmt_lines_and_journal_prefix() -> None:
    record = logging.LogRecord(
        "robotd.x", logging.WARNING, __file__, 1, 'gyro "bad" %d', (3,), None
    )
    record.fields = {"bus": 1, "err": "errno 121"}
    plain = LogfmtFormatter().format(record)
    assert 'level=warning logger=robotd.x msg="gyro \\"bad\\" 3" bus=1 err="errno 121"' in plain
    assert plain.startswith("ts=")
    journal = LogfmtFormatter(journal=True).format(record)
    assert journal.startswith("<4>level=warning")


def test_repeat_filter_holds_back_floods_and_reports_the_count() -> None:
    now = [0.0]
    filt = RepeatFilter(window_s=10.0, burst=3, clock=lambda: now[0])

    def rec(msg: str) -> logging.LogRecord:
        return logging.LogRecord("robotd.imu", logging.WARNING, __file__, 1, msg, (), None)

    passed = [filt.filter(rec("read failed: %s")) for _ in range(100)]
    assert passed.count(True) == 3
    assert filt.filter(rec("another message"))
    now[0] = 10.5
    r = rec("read failed: %s")
    assert filt.filter(r) and r.suppressed == 97


def test_setup_logging_writes_logfmt_to_the_stream() -> None:
    out = io.StringIO()
    handler = setup_logging("INFO", stream=out)
    try:
        logging.getLogger("robotd.test").info("hello", extra={"fields": {"k": "v"}})
        logging.getLogger("robotd.test").debug("hidden")
    finally:
        remove_logging(handler)
    text = out.getvalue()
    assert "msg=hello k=v" in text and "hidden" not in text
