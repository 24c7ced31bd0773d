"""File and simulated frame sources behind the one FrameSource interface."""

from __future__ import annotations

import asyncio
import itertools
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from robotd.config.schema import CameraSection
from robotd.errors import ConfigError, HardwareError, SensorTimeoutError
from robotd.sensors import open_camera
from robotd.sensors.camera import EndOfStream, FileFrameSource, FrameSource, SimFrameSource
from robotd.sensors.clock import ManualClock

W, H, N, FPS = 64, 48, 12, 50.0


def level(image: np.ndarray) -> int:
    """The frame number painted into a test frame (grey level / 20)."""
    return round(float(image.mean()) / 20.0)


@pytest.fixture
def video(tmp_path: Path) -> Path:
    """A small MJPG video written here with cv2.VideoWriter: frame i is grey level 20 i."""
    path = tmp_path / "rec.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), FPS, (W, H))
    assert writer.isOpened(), "OpenCV cannot write MJPG/AVI here"
    for i in range(N):
        writer.write(np.full((H, W, 3), 20 * i, np.uint8))
    writer.release()
    return path


async def wait_until(cond, timeout_s: float = 3.0) -> None:
    for _ in range(int(timeout_s / 0.002)):
        if cond():
            return
        await asyncio.sleep(0.002)
    raise AssertionError("condition not reached")


async def collect(src: FrameSource, n: int, timeout_s: float = 2.0):
    return [await src.next_frame(timeout_s) for _ in range(n)]


async def test_file_replays_every_frame_as_fast_as_read_then_ends(video: Path) -> None:
    async with FileFrameSource(video, speed=0) as src:
        frames = await collect(src, N)
        with pytest.raises(EndOfStream):
            await src.next_frame(1.0)
    assert [level(f.image) for f in frames] == list(range(N))
    assert [f.seq for f in frames] == list(range(N))
    assert [f.source_t_s for f in frames] == pytest.approx([i / FPS for i in range(N)])
    assert frames[0].image.shape == (H, W, 3)
    assert src.state == "closed" and src.overwritten == 0


@pytest.mark.parametrize("speed", [1.0, 2.0])
async def test_file_replays_at_the_recorded_rate_times_speed(video: Path, speed: float) -> None:
    clock = ManualClock()
    async with FileFrameSource(video, speed=speed, lossless=True, clock=clock) as src:
        frames = await collect(src, N)
    t0 = frames[0].t_ns
    presented = [(f.t_ns - t0) / 1e9 for f in frames]
    assert presented == pytest.approx([i / FPS / speed for i in range(N)], abs=1e-6)


async def test_file_loops(video: Path) -> None:
    async with FileFrameSource(video, speed=0, loop=True) as src:
        frames = await collect(src, N + 3)
    assert [level(f.image) for f in frames[N:]] == [0, 1, 2]
    src_t = [f.source_t_s for f in frames]
    assert all(b > a for a, b in itertools.pairwise(src_t))


async def test_file_from_a_folder_of_images(tmp_path: Path) -> None:
    for i in range(5):
        cv2.imwrite(str(tmp_path / f"{i:04d}.png"), np.full((H, W, 3), 20 * i, np.uint8))
    async with FileFrameSource(tmp_path, speed=0, fps=10.0) as src:
        frames = await collect(src, 5)
    assert [level(f.image) for f in frames] == [0, 1, 2, 3, 4]
    assert frames[-1].source_t_s == pytest.approx(0.4)


def test_file_missing_path_is_a_config_error(tmp_path: Path) -> None:
    src = FileFrameSource(tmp_path / "nope.avi")
    with pytest.raises(ConfigError, match="does not exist"):
        src.start()
    src.close()


async def test_file_that_is_not_a_video_fails_clearly(tmp_path: Path) -> None:
    bad = tmp_path / "notes.avi"
    bad.write_text("not a video")
    async with FileFrameSource(bad, speed=0) as src:
        with pytest.raises(HardwareError, match="cannot decode"):
            await src.next_frame(2.0)
    assert src.stats["last_error"]


async def test_sim_frames_carry_the_render_time() -> None:
    seen: list[int] = []

    def render(t_ns: int) -> np.ndarray:
        seen.append(t_ns)
        return np.full((H, W, 3), len(seen) % 250, np.uint8)

    async with SimFrameSource(render, fps=200.0) as src:
        frames = await collect(src, 5)
    assert all(f.t_ns in seen for f in frames)
    assert [f.seq for f in frames] == sorted(f.seq for f in frames)
    assert src.stats["frames"] >= 5


async def test_sim_non_realtime_is_lossless_on_a_sim_clock() -> None:
    clock = ManualClock()
    calls: list[int] = []

    def render(t_ns: int) -> np.ndarray:
        calls.append(t_ns)
        clock.advance(1 / 30)  # the simulator moves time on between frames
        return np.zeros((H, W, 3), np.uint8)

    async with SimFrameSource(render, fps=30.0, realtime=False, clock=clock) as src:
        frames = await collect(src, 10)
    assert [f.t_ns for f in frames] == calls[:10]
    assert [f.seq for f in frames] == list(range(10))


async def test_sim_render_returning_garbage_fails_the_source() -> None:
    async with SimFrameSource(lambda t: "not an image", fps=50.0) as src:  # type: ignore[arg-type, return-value]
        with pytest.raises(HardwareError, match="HxWx3 uint8"):
            await src.next_frame(2.0)
    assert src.stats["last_error"]


async def test_slow_consumer_gets_the_newest_frame_only() -> None:
    count = 0

    def render(t_ns: int) -> np.ndarray:
        nonlocal count
        count += 1
        return np.zeros((H, W, 3), np.uint8)

    async with SimFrameSource(render, fps=500.0) as src:
        first = await src.next_frame(2.0)
        await wait_until(lambda: src.stats["frames"] >= first.seq + 20)
        newest = await src.next_frame(1.0)
    assert newest.seq > first.seq + 10  # older frames were overwritten, not queued
    assert src.overwritten > 0


async def test_frame_age_and_stale_state() -> None:
    clock = ManualClock()
    release = threading.Event()
    calls = 0

    def render(t_ns: int) -> np.ndarray:
        nonlocal calls
        calls += 1
        if calls > 1:
            release.wait(5.0)  # a camera that stops delivering after one frame
        return np.zeros((H, W, 3), np.uint8)

    src = SimFrameSource(render, fps=10.0, clock=clock, max_frame_age_s=0.5)
    try:
        src.start()
        await src.next_frame(2.0)
        await wait_until(lambda: calls >= 2)
        assert src.state == "ok"
        clock.advance(0.6)
        assert src.state == "stale" and src.age_s() == pytest.approx(0.6, abs=0.11)
        with pytest.raises(SensorTimeoutError, match="state stale"):
            await src.next_frame(0.05)
    finally:
        release.set()
        src.close()


async def test_next_frame_before_start_times_out_with_a_reason() -> None:
    src = SimFrameSource(lambda t: np.zeros((H, W, 3), np.uint8), fps=1.0)
    with pytest.raises(SensorTimeoutError, match=r"no frame from camera sim.*state idle"):
        await src.next_frame(0.05)
    src.close()


async def test_open_camera_from_config(video: Path) -> None:
    cfg = CameraSection(backend="file", path=str(video), file_speed=0.0)
    async with open_camera(cfg) as src:
        assert isinstance(src, FileFrameSource)
        assert level((await src.next_frame(2.0)).image) == 0
    with pytest.raises(ConfigError, match="render callable"):
        open_camera(CameraSection(backend="sim"))
    with pytest.raises(ConfigError, match=r"camera\.path"):
        open_camera(CameraSection(backend="file"))


async def test_sim_render_ahead_draws_before_capture_and_hands_over_after_delivery() -> None:
    """A render-ahead camera asks for the frame at its capture time t before t, and the
    frame reaches the reader no earlier than t + delivery_s (a camera's transfer time)."""
    delivery_s, render_s = 0.004, 0.003
    started: dict[int, int] = {}

    def render(t_ns: int) -> np.ndarray:
        started[t_ns] = time.monotonic_ns()
        time.sleep(render_s)  # the renderer's work
        return np.full((H, W, 3), len(started) % 250, np.uint8)

    got: list[tuple[int, int]] = []
    async with SimFrameSource(render, fps=40.0, render_ahead=True, delivery_s=delivery_s) as src:
        for _ in range(12):
            frame = await src.next_frame(2.0)
            got.append((frame.t_ns, time.monotonic_ns()))
    assert all(t in started for t, _ in got)  # each frame depicts the time asked for
    assert all(seen - t >= delivery_s * 1e9 for t, seen in got)  # never before delivery
    steady = got[4:]  # once the render time is learnt, rendering starts ahead of capture
    ahead = sum(started[t] < t for t, _ in steady)
    assert ahead >= len(steady) // 2, f"only {ahead} of {len(steady)} rendered ahead"
    grid = np.diff([t for t, _ in got])
    assert np.all(grid % src.period_ns == 0)  # capture times stay on the camera's grid


def test_sim_render_ahead_refuses_a_delivery_longer_than_a_frame() -> None:
    with pytest.raises(ValueError, match="delivery_s"):
        SimFrameSource(lambda t: np.zeros((H, W, 3), np.uint8), fps=30.0, delivery_s=0.05)
