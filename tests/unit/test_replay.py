"""Match-log replay: a recorded pipeline's calls made again give the same estimates, twice
identically, and a changed setting changes them; bad logs get one-line errors."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from robotd.config import load_config
from robotd.daemon.call_log import decode_batch, decode_call, encode_call, pipeline_channels
from robotd.daemon.recording import RecordingPipeline
from robotd.evaluation.replay import read_match, replay
from robotd.field import Grid
from robotd.matchlog.channels import daemon_channels
from robotd.matchlog.reader import LogReadError
from robotd.matchlog.writer import LogWriter
from robotd.net.schema import load_schema, truth_message
from robotd.sensors.clock import ManualClock
from robotd.sensors.imu.accel import PlanarAccel
from robotd.sensors.imu.source import GyroSample
from robotd.vision.cnn import CnnResult
from robotd.vision.compass import CompassReading
from robotd.vision.linefit import LineFix

STEP_NS = 5_000_000  # the gyro's 200 Hz


def _cnn(cell: int) -> CnnResult:
    n = Grid().n_cells
    probs = np.full(n, 0.2 / (n - 1), dtype=np.float32)
    probs[cell] = 0.8
    return CnnResult(probs, cell, 0.8, np.array([1.0, 2.0]), np.eye(2) * 0.01, 0.9, True, 0.004)


def _record(tmp_path: Path, seconds: float = 3.0) -> Path:
    """A short run of a recording pipeline (turning in place, with fixes), logged."""
    cfg = load_config(env={}, overrides=["vision.method=none"])
    clock = ManualClock(start_ns=10**9)
    log_dir = tmp_path / "log"
    log = LogWriter(log_dir, [*daemon_channels(load_schema()), *pipeline_channels()])
    pipe = RecordingPipeline(cfg, clock)
    pipe.attach(log)
    ticks = [0, 0, 0, 0]
    rng = np.random.default_rng(3)
    n = int(seconds * 1e9 / STEP_NS)
    for k in range(n):
        clock.advance(STEP_NS / 1e9)
        now = clock.now_ns()
        rate = 0.5 + float(rng.normal(0, 0.01))
        pipe.gyro(GyroSample(now - 2_000_000, rate, None, 30.0, PlanarAccel(0.01, -0.02)))
        pipe.gyro_seen(now)
        if k % 2 == 0:
            ticks = [t + 7 for t in ticks]
            pipe.odometry_message(k * 5000, tuple(ticks), t_end_ns=now - 1_000_000, received_ns=now)
            pipe.mcu_seen(now)
        if k % 20 == 10:
            reading = CompassReading(0.1, 0.02, 0.8, 120)
            pipe.plan_frame(now - 60_000_000)
            pipe.vision_result(now - 60_000_000, _cnn(40), reading)
            pipe.line_fix(now - 60_000_000, LineFix((3.3, 4.4), np.eye(2) * 0.004, 40, 0.7))
        est = pipe.estimate_at(now)
        if k % 2 == 1:
            msg = truth_message(robot="r", seq=k, t=now / 1e9, x=3.375, y=4.5,
                                theta=est.theta + 0.01, source="sim")  # fmt: skip
            pipe.flush_log()  # as the daemon does before each message it publishes
            log.write("truth", json.dumps(msg).encode(), now, now)
    pipe.flush_log()
    log.close()
    return log_dir


def _files(log_dir: Path) -> list[Path]:
    return sorted(log_dir.glob("*.mcap"))


def test_a_replay_repeats_the_live_estimates_exactly_and_twice_the_same(tmp_path) -> None:
    files = _files(_record(tmp_path))
    match = read_match(files)
    first, second = replay(match), replay(match)
    assert first.poses == len([c for c in match.calls if c.call == "estimate_at"]) > 500
    assert first.replayed_vs_logged_max_m == 0.0 and first.replayed_vs_logged_max_deg == 0.0
    assert first.replayed == second.replayed
    assert first.truth_samples > 250
    assert first.truth_rmse_m == pytest.approx(first.live_truth_rmse_m, abs=1e-12)
    assert first.truth_heading_rmse_deg == pytest.approx(math.degrees(0.01), rel=1e-3)


def test_a_changed_setting_changes_the_replay(tmp_path) -> None:
    match = read_match(_files(_record(tmp_path)))
    what_if = replay(match, overrides=["fusion.gyro_sigma_rad_s=0.2"])
    assert what_if.replayed_vs_logged_max_m > 0.0 or what_if.replayed_vs_logged_max_deg > 0.0


def test_each_argument_type_round_trips_exactly() -> None:
    result = _cnn(7)
    rec = decode_call(encode_call(5, "vision_result", (9, result, None)), "here")
    got = rec.args[1]
    assert isinstance(got, CnnResult) and got.probs.dtype == np.float32
    assert np.array_equal(got.probs, result.probs) and got.cell == 7
    gyro = GyroSample(1, 0.1234567891234, -2.5, None, PlanarAccel(1e-9, 3.0, True))
    assert decode_call(encode_call(2, "gyro", (gyro,)), "here").args == (gyro,)


@pytest.mark.parametrize(
    ("data", "said"),
    [
        (b"{", "not JSON"),
        (b'{"t_ns": 1, "call": "explode", "args": {}}', "unknown pipeline call 'explode'"),
        (b'{"t_ns": 1, "call": "gyro_seen", "args": {}}', "needs t_ns and the arguments"),
        (b'{"t_ns": 1, "call": "gyro", "args": {"sample": {"type": "Bomb"}}}', "unknown value type"),
        (b'{"t_ns": 1, "call": "gyro", "args": {"sample": {"type": "GyroSample", "t_ns": 1}}}',
         "GyroSample has fields"),
        (b'{"t_ns": 1, "call": "line_fix", "args": {"t_ns": 1, "fix": {"type": "LineFix", '
         b'"xy": [1, 2], "cov": {"b64": "AAA", "dtype": "<f8", "shape": [2, 2]}, '
         b'"inliers": 1, "share": 0.5}}}', "malformed array"),
    ],
)  # fmt: skip
def test_a_bad_record_is_named(data: bytes, said: str) -> None:
    with pytest.raises(LogReadError, match=said):
        decode_call(data, "log.mcap (message 3)")


def test_a_batch_without_its_calls_is_named() -> None:
    with pytest.raises(LogReadError, match="without its list of calls"):
        decode_batch(b'{"calls": 3}', "log.mcap (message 9)")


def test_a_log_without_pipeline_calls_or_config_is_refused(tmp_path) -> None:
    log = LogWriter(tmp_path / "empty", [*daemon_channels(load_schema()), *pipeline_channels()])
    log.write("truth", b"{}", 1, 1)
    log.close()
    with pytest.raises(LogReadError, match="no config record"):
        read_match(_files(tmp_path / "empty"))
    log = LogWriter(tmp_path / "bad", [*daemon_channels(load_schema()), *pipeline_channels()])
    log.write("config", b'{"version": "0"}', 1, 1)
    log.close()
    with pytest.raises(LogReadError, match="config record without its TOML"):
        read_match(_files(tmp_path / "bad"))
    not_mcap = tmp_path / "x.mcap"
    not_mcap.write_bytes(b"hello")
    with pytest.raises(LogReadError, match="not an MCAP file"):
        read_match([not_mcap])
    with pytest.raises(LogReadError, match="no match log given"):
        read_match([])
