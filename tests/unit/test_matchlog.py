"""robotd.matchlog: MCAP match logs written off the caller's thread, rotated, capped, and
readable after the writer was killed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from robotd.matchlog.reader import LogContents, LogReadError, read_log
from robotd.matchlog.writer import Channel, LogWriter

CHANNELS = [
    Channel("pose", "robotd.pose", "jsonschema", b'{"type": "object"}'),
    Channel("imu", "robotd.imu", "jsonschema", b'{"type": "object"}'),
]


def payload(i: int, pad: int = 0) -> bytes:
    """Message ``i`` with ``pad`` bytes that do not compress (as a JPEG frame would not)."""
    return json.dumps({"i": i, "pad": os.urandom(pad // 2).hex()}).encode()


def logs(folder: Path) -> list[Path]:
    return sorted(folder.glob("robotd-*.mcap"))


def test_what_is_written_reads_back_in_order_with_its_channels(tmp_path: Path) -> None:
    w = LogWriter(tmp_path, CHANNELS)
    for i in range(500):
        assert w.write("pose" if i % 2 else "imu", payload(i), 1000 + i, 900 + i)
    w.close()
    (path,) = logs(tmp_path)
    info = LogContents(path)
    got = list(read_log(path, info))
    assert [json.loads(m.data)["i"] for m in got] == list(range(500))
    assert got[1].topic == "pose" and got[1].schema_name == "robotd.pose"
    assert (got[3].log_time_ns, got[3].publish_time_ns) == (1003, 903)
    assert not info.truncated and info.channels == {"pose": "robotd.pose", "imu": "robotd.imu"}
    assert info.profile == "robotd" and w.stats.written == 500 and w.stats.dropped == 0


def test_files_rotate_by_size_and_age_and_each_opens_alone(tmp_path: Path) -> None:
    now = [0.0]
    w = LogWriter(tmp_path / "size", CHANNELS, rotate_bytes=64 << 10, max_total_bytes=1 << 30,
                  min_free_bytes=0, chunk_bytes=8 << 10)  # fmt: skip
    for i in range(2000):
        w.write("pose", payload(i, 200), i, i)
    w.close()
    files = logs(tmp_path / "size")
    assert len(files) >= 3 and w.stats.files == len(files)
    seen = [json.loads(m.data)["i"] for f in files for m in read_log(f)]
    assert seen == list(range(2000))  # nothing lost between files
    w = LogWriter(tmp_path / "age", CHANNELS, rotate_s=10.0, min_free_bytes=0,
                  monotonic=lambda: now[0])  # fmt: skip
    for i in range(30):
        now[0] = i  # one message a second: a new file every 10 s
        w.write("imu", payload(i), i, i)
        time.sleep(0.002)  # let the thread take each one at its time
    w.close()
    assert len(logs(tmp_path / "age")) == 3


def test_the_folder_cap_drops_the_oldest_files_first(tmp_path: Path) -> None:
    old = tmp_path / "robotd-20000101-000000-000.mcap"
    old.write_bytes(b"\x89MCAP0\r\n" + b"\0" * (200 << 10))  # a previous match's file
    keep = tmp_path / "notes.txt"
    keep.write_text("not a log")
    w = LogWriter(tmp_path, CHANNELS, rotate_bytes=64 << 10, max_total_bytes=256 << 10,
                  min_free_bytes=0, chunk_bytes=8 << 10)  # fmt: skip
    for i in range(4000):
        w.write("pose", payload(i, 200), i, i)
    w.close()
    files = logs(tmp_path)
    assert not old.exists() and keep.exists() and w.stats.deleted >= 1
    assert sum(f.stat().st_size for f in files) <= (256 << 10) + (16 << 10)  # a chunk of slack
    last = [json.loads(m.data)["i"] for m in read_log(files[-1])]
    assert last[-1] == 3999  # the newest is kept


def test_a_full_disk_stops_logging_with_a_reason_and_never_raises(tmp_path: Path) -> None:
    w = LogWriter(tmp_path, CHANNELS, min_free_bytes=1 << 60)  # more than any disk has
    w.write("pose", payload(0), 0, 0)
    deadline = time.monotonic() + 5.0
    while w.stats.error is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert w.stats.error is not None and "disk nearly full" in w.stats.error
    assert not w.write("pose", payload(1), 1, 1) and w.stats.dropped == 1
    w.close()
    assert logs(tmp_path) == []
    with pytest.raises(ValueError, match="not one of"):
        w.write("camera", b"{}", 0, 0)


WRITER = textwrap.dedent(
    """
    import json, sys, time
    from robotd.matchlog.writer import Channel, LogWriter
    w = LogWriter(sys.argv[1], [Channel("pose", "robotd.pose", "jsonschema", b"{}")],
                  chunk_bytes=4096, min_free_bytes=0)
    i = 0
    while True:
        w.write("pose", json.dumps({"i": i, "pad": "x" * 100}).encode(), i, i)
        i += 1
        if i == 2000:
            print("ready", flush=True)
        time.sleep(0.0002)
    """
)


def test_after_kill_9_the_file_reads_up_to_its_last_chunk(tmp_path: Path) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-c", WRITER, str(tmp_path)], stdout=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])},
    )  # fmt: skip
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        time.sleep(0.2)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    (path,) = logs(tmp_path)
    info = LogContents(path)
    got = [json.loads(m.data)["i"] for m in read_log(path, info)]
    assert info.truncated  # no footer: the writer never finished
    assert len(got) >= 1000 and got == list(range(len(got)))  # whole chunks, in order


def test_a_file_that_is_not_a_log_or_is_corrupt_is_named(tmp_path: Path) -> None:
    bad = tmp_path / "robotd-x.mcap"
    bad.write_bytes(b"PK\x03\x04 a zip, not a log")
    with pytest.raises(LogReadError, match=r"robotd-x\.mcap is not an MCAP file"):
        list(read_log(bad))
    with pytest.raises(LogReadError, match="cannot open match log"):
        list(read_log(tmp_path / "missing.mcap"))
    w = LogWriter(tmp_path / "ok", CHANNELS, chunk_bytes=4096, min_free_bytes=0)
    for i in range(3000):
        w.write("pose", payload(i, 50), i, i)
    w.close()
    (good,) = logs(tmp_path / "ok")
    data = bytearray(good.read_bytes())
    mid = len(data) // 3  # inside a chunk: the chunks are most of the file
    data[mid : mid + 64] = b"\xff" * 64
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(bytes(data))
    before = broken.read_bytes()
    with pytest.raises(LogReadError, match=r"broken\.mcap is corrupt at byte"):
        list(read_log(broken))
    assert broken.read_bytes() == before  # reading never writes
