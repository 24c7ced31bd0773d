"""`robotd record`: frames matched to base-station labels by time, the layout, the disk cap."""

from __future__ import annotations

import asyncio
import json
import math
import time

import numpy as np
import pytest
import zmq
import zmq.asyncio

from robotd.angles import wrap_angle
from robotd.commands.record import record
from robotd.errors import ConfigError
from robotd.sensors.camera import EndOfStream, Frame
from robotd.sim.dataset_io import read_labels
from robotd.sim.recording import RECORD_FIELDS, Label, Recorder, parse_label

NS = 1_000_000_000


def truth(t_s: float) -> tuple[float, float, float]:
    """The robot's pose in these tests: a slow circle on the field."""
    return (
        3.0 + 1.5 * math.cos(0.5 * t_s),
        4.5 + 1.5 * math.sin(0.5 * t_s),
        0.5 * t_s + math.pi / 2,
    )


def _image(i: int) -> np.ndarray:
    img = np.zeros((48, 64, 3), np.uint8)
    img[:, :, 1] = i % 256
    return img


def test_frames_get_interpolated_labels(tmp_path):
    with Recorder(tmp_path, fmt="png", wall_to_mono_ns=0) as rec:
        for k in range(0, 60):  # labels at 20 Hz for 3 s
            t = k * 0.05
            rec.add_label(Label(round(t * NS), *truth(t)))
        for i in range(80):  # frames at 30 Hz, the last ones beyond the labels
            rec.add_frame(round((0.01 + i / 30) * NS), _image(i))
        rec.process(now_ns=round(3.0 * NS))
        rec.process(now_ns=round(10.0 * NS), final=True)
        stats = rec.stats
    rows = read_labels(tmp_path)
    assert stats.written == len(rows) > 80 * 0.85
    assert stats.unlabelled == 80 - stats.written
    for r in rows:
        t = float(r["t_unix"])
        x, y, th = truth(t)
        assert float(r["x"]) == pytest.approx(x, abs=0.01)
        assert float(r["y"]) == pytest.approx(y, abs=0.01)
        assert wrap_angle(float(r["theta"]) - th) == pytest.approx(0.0, abs=0.01)
        assert r["file"].startswith(f"{int(r['cell']):03d}/") and (tmp_path / r["file"]).is_file()
        assert float(r["label_gap_s"]) <= 0.025 + 1e-9


def test_gaps_in_the_labels_drop_frames_and_reopen_continues(tmp_path):
    with Recorder(tmp_path, fmt="png", wall_to_mono_ns=0, max_gap_s=0.1) as rec:
        for t in (0.0, 0.05, 0.1, 1.0, 1.05):  # a 0.9 s hole in the labels
            rec.add_label(Label(round(t * NS), 1.0 + t, 1.0, 0.0))
        rec.add_label(Label(round(0.15 * NS), 1.15, 1.0, 0.0))  # late, out of order
        for t in (0.02, 0.12, 0.5, 1.02):
            rec.add_frame(round(t * NS), _image(1))
        rec.process(now_ns=round(2 * NS), final=True)
        assert rec.stats.written == 3 and rec.stats.unlabelled == 1
    with Recorder(tmp_path, fmt="png", wall_to_mono_ns=0) as rec:
        assert rec.stats.first_frame == 3
        rec.add_label(Label(0, 20.0, 1.0, 0.0))  # off the grid
        rec.add_frame(0, _image(2))
        rec.process(now_ns=NS, final=True)
        assert rec.stats.off_grid == 1
    assert [int(r["frame"]) for r in read_labels(tmp_path)] == [0, 1, 2]


def test_disk_cap_stops_the_recording(tmp_path):
    with Recorder(tmp_path, fmt="png", wall_to_mono_ns=0, max_bytes=20000) as rec:
        for k in range(120):
            rec.add_label(Label(k * NS // 20, 1.0, 1.0, 0.0))
        noisy = np.random.default_rng(0).integers(0, 255, (48, 64, 3), dtype=np.uint8)
        for i in range(10):
            rec.add_frame((i + 1) * NS // 2, noisy)
        rec.process(now_ns=20 * NS, final=True)
        assert rec.stats.stopped.startswith("disk cap")
        assert 0 < rec.stats.bytes_written <= 20000
        assert rec.stats.written < 10


def test_parse_label_checks_and_filters():
    now = 5 * NS
    lb = parse_label(
        b'{"v":1,"x":1,"y":2,"theta":4,"t":10.0}',
        robot="r1",
        wall_to_mono_ns=NS,
        latency_ns=0,
        now_ns=now,
    )
    assert lb == Label(9 * NS, 1.0, 2.0, 4.0 - 2 * math.pi)
    assert (
        parse_label(
            b'{"robot":"r2","x":1,"y":2,"theta":0}',
            robot="r1",
            wall_to_mono_ns=0,
            latency_ns=0,
            now_ns=now,
        )
        is None
    )
    no_t = parse_label(
        b'{"x":1,"y":2,"theta":0}', robot="r1", wall_to_mono_ns=0, latency_ns=NS, now_ns=now
    )
    assert no_t is not None and no_t.t_ns == 4 * NS
    for bad in (
        b"nope",
        b"[1]",
        b'{"x":1,"y":2}',
        b'{"v":2,"x":1,"y":2,"theta":0}',
        b'{"x":"a","y":2,"theta":0}',
    ):
        with pytest.raises(ValueError):
            parse_label(bad, robot="r1", wall_to_mono_ns=0, latency_ns=0, now_ns=now)


def test_recording_into_a_rendered_dataset_is_refused(tmp_path):
    (tmp_path / "meta.json").write_text(json.dumps({"layout": "robotd-dataset/1"}))
    with pytest.raises(ConfigError, match="not a recording"):
        Recorder(tmp_path)


class ScriptedCamera:
    """A frame source that delivers ``n`` frames at ``fps``, stamped when made, then ends."""

    def __init__(self, n: int, fps: float) -> None:
        self.n, self.period = n, 1.0 / fps
        self.seq = 0
        self.started = self.closed = False

    def start(self) -> None:
        self.started = True

    def close(self) -> None:
        self.closed = True

    async def next_frame(self, timeout_s: float = 1.0) -> Frame:
        if self.seq >= self.n:
            raise EndOfStream("scripted camera: done")
        await asyncio.sleep(self.period)
        self.seq += 1
        return Frame(_image(self.seq), time.monotonic_ns(), self.seq)


async def test_record_loop_with_a_base_station_on_loopback(tmp_path):
    ctx = zmq.asyncio.Context.instance()
    pub = ctx.socket(zmq.PUB)
    pub.setsockopt(zmq.LINGER, 0)
    port = pub.bind_to_random_port("tcp://127.0.0.1")
    t0 = time.time()
    running = True

    async def base_station() -> None:
        seq = 0
        while running:
            t = time.time()
            x, y, th = truth(t - t0)
            msg = {"v": 1, "robot": "robot1", "seq": seq, "t": t, "x": x, "y": y, "theta": th}
            await pub.send_multipart([b"gpose", json.dumps(msg).encode()])
            await pub.send_multipart([b"gpose", b"garbage"])
            seq += 1
            await asyncio.sleep(0.02)

    station = asyncio.create_task(base_station())
    camera = ScriptedCamera(n=25, fps=25.0)
    await asyncio.sleep(0.2)  # let the first labels flow before the camera starts
    with Recorder(tmp_path, fmt="png") as rec:
        await record(camera, rec, endpoint=f"tcp://127.0.0.1:{port}", topic="gpose", robot="robot1")
        stats = rec.stats
    running = False
    await station
    pub.close(0)
    assert camera.started and camera.closed
    assert stats.frames == 25 and stats.written >= 20
    assert stats.bad_labels > 0 and stats.labels > 20
    for r in read_labels(tmp_path):
        x, y, _ = truth(float(r["t_unix"]) - t0)
        assert float(r["x"]) == pytest.approx(x, abs=0.02)
        assert float(r["y"]) == pytest.approx(y, abs=0.02)


# Inputs of the fuzz target "dataset" (tests/fuzz) that escaped from Recorder() as another
# exception type before: a recording to continue is read as untrusted.
_RECORD_META = json.dumps({"layout": "robotd-record/1", "image_format": "png"}).encode()
_RECORD_HEADER = ",".join(RECORD_FIELDS).encode()


@pytest.mark.parametrize(
    ("meta", "labels", "match"),
    [
        pytest.param(b"[]", b"", "not an object", id="AttributeError-meta"),
        pytest.param(b"{\xff}", b"", "not UTF-8", id="UnicodeDecodeError-meta"),
        pytest.param(b"{", b"", "not UTF-8 JSON", id="JSONDecodeError-meta"),
        pytest.param(
            _RECORD_META,
            _RECORD_HEADER + "\n\u00b2".encode() + b",1" * 11,
            "not a frame number",
            id="ValueError-superscript-two",
        ),
        pytest.param(
            _RECORD_META,
            _RECORD_HEADER + b"\n" + b"9" * 4400 + b",1" * 11,
            "not a frame number",
            id="ValueError-digits",
        ),
        pytest.param(_RECORD_META, b"a,frame\nx\n", "expected exactly", id="AttributeError-None"),
        pytest.param(_RECORD_META, _RECORD_HEADER + b"\n5,1\n", "2 fields", id="short-row"),
        pytest.param(_RECORD_META, b"frame\n\xff\n", "not UTF-8", id="UnicodeDecodeError-csv"),
    ],
)
def test_a_damaged_recording_is_refused_by_name(tmp_path, meta, labels, match):
    (tmp_path / "meta.json").write_bytes(meta)
    (tmp_path / "labels.csv").write_bytes(labels)
    with pytest.raises(ConfigError, match=match) as info:
        Recorder(tmp_path)
    assert str(tmp_path) in str(info.value)


def test_continuing_a_labels_file_whose_last_line_end_was_lost(tmp_path):
    with Recorder(tmp_path, fmt="png", wall_to_mono_ns=0) as rec:
        rec.add_label(Label(0, 3.0, 4.0, 0.0))
        rec.add_frame(0, _image(0))
        assert rec.process(0, final=True) == 1
    csv_path = tmp_path / "labels.csv"
    csv_path.write_bytes(csv_path.read_bytes().rstrip(b"\r\n"))
    with Recorder(tmp_path, fmt="png", wall_to_mono_ns=0) as rec:
        assert rec.stats.first_frame == 1
        rec.add_label(Label(NS, 3.0, 4.0, 0.0))
        rec.add_frame(NS, _image(1))
        assert rec.process(NS, final=True) == 1
    assert [r["frame"] for r in read_labels(tmp_path)] == ["0", "1"]
