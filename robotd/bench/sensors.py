"""Benchmark stages: the IMU driver's cost per sample and frames from source to event loop.

IMU (the cost per sample, the driver against the fake), in simulated time so only
CPU is measured, one 200 Hz sample per call:

- ``sensors.imu_fifo_sample``: driver poll in FIFO mode (INT_STATUS, FIFO_COUNT, 14-byte
  FIFO read, decode, timestamps), fake chip included;
- ``sensors.imu_fake_only``: the same bus transactions straight on the fake: the driver's
  own cost is the difference (ratio ``imu_driver_share``);
- ``sensors.imu_data_ready_sample``: poll in DATA_RDY mode (INT_STATUS + 14-byte burst);
- ``sensors.imu_source_sample``: the whole source step (driver + eq. 7 heading + queue);
- ``sensors.imu_thread_to_loop``: real time, the IMU thread at 200 Hz, one sample awaited
  per call on an event loop (``per_s`` is the delivered rate); extra ``age_*_ms`` is how old
  a sample is when the coroutine gets it (now − t_ns: DLPF delay + FIFO wait + hand-off).

Camera (frame latency from source to event loop, for the file and the simulated
sources): each call releases the grab thread for one frame (decode from a 640x360 MJPG
video, or a render callable copying a 640x360 image) and awaits it on an event loop, so the
call time is grab + hand-off + loop wake-up; extra ``handoff_*_ms`` is from the frame's
capture stamp to the coroutine.
"""

from __future__ import annotations

import asyncio
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from robotd.bench.core import Stage
from robotd.sensors.camera.base import FrameSource
from robotd.sensors.clock import ManualClock

RATE_HZ = 200.0
PERIOD_S = 1.0 / RATE_HZ
FRAME_W, FRAME_H = 640, 360


def _chip(clock: ManualClock) -> Any:
    from robotd.sim.fake_mpu6050 import FakeMPU6050

    return FakeMPU6050(seed=0, clock=clock.now_ns)


def _driver(use_fifo: bool) -> tuple[ManualClock, Any]:
    from robotd.sensors.imu.mpu6050 import Mpu6050

    clock = ManualClock()
    driver = Mpu6050(_chip(clock), clock=clock, rate_hz=RATE_HZ, use_fifo=use_fifo)
    driver.configure()
    return clock, driver


def _imu_poll(use_fifo: bool) -> Callable[[], Any]:
    clock, driver = _driver(use_fifo)
    step = PERIOD_S if use_fifo else PERIOD_S / 2

    def call() -> Any:
        clock.advance(step)
        if not use_fifo:
            driver.poll()  # data-ready polls twice a period; one of the two finds a sample
            clock.advance(step)
        return driver.poll()

    return call


def _fake_only() -> Callable[[], Any]:
    clock, driver = _driver(True)
    chip = driver.bus

    def call() -> Any:
        clock.advance(PERIOD_S)
        chip.read_byte_data(0x68, 0x3A)
        hi, lo = chip.read_i2c_block_data(0x68, 0x72, 2)
        n = (hi << 8 | lo) // 14
        return chip.read_i2c_block_data(0x68, 0x74, 14 * n) if n else None

    return call


def _source_step() -> Callable[[], Any]:
    from robotd.sensors.imu.mpu6050 import Mpu6050
    from robotd.sensors.imu.mpu6050_source import Mpu6050Source

    clock = ManualClock()
    source = Mpu6050Source(Mpu6050(_chip(clock), clock=clock), bias_calibration_s=0.0)
    source.step()  # configure

    def call() -> Any:
        clock.advance(PERIOD_S)
        n = source.step()
        source.drain()
        return n

    return call


class _LoopStage:
    """An event loop in the bench thread, a source, and per-call latencies for ``extra``."""

    def __init__(self) -> None:
        self.loop = asyncio.new_event_loop()
        self.latency_ms: list[float] = []
        self.close_source: Callable[[], None] = lambda: None

    def extra(self, prefix: str) -> dict[str, Any]:
        self.close_source()
        self.loop.close()
        ms = np.asarray(self.latency_ms)
        if not ms.size:
            return {}
        return {
            f"{prefix}_p50_ms": float(np.percentile(ms, 50)),
            f"{prefix}_p99_ms": float(np.percentile(ms, 99)),
            f"{prefix}_mean_ms": float(ms.mean()),
        }


def _imu_thread_stage() -> Stage:
    state: dict[str, _LoopStage] = {}

    def setup() -> Callable[[], Any]:
        from robotd.sensors.imu.mpu6050 import Mpu6050
        from robotd.sensors.imu.mpu6050_source import Mpu6050Source
        from robotd.sim.fake_mpu6050 import FakeMPU6050

        ls = state["s"] = _LoopStage()
        source = Mpu6050Source(
            Mpu6050(FakeMPU6050(seed=0), rate_hz=RATE_HZ), bias_calibration_s=0.2
        )
        source.start()
        ls.close_source = source.close
        ls.loop.run_until_complete(source.wait_ready(5.0))
        source.drain()

        async def one() -> None:
            sample = await source.get(1.0)
            ls.latency_ms.append((time.monotonic_ns() - sample.t_ns) / 1e6)

        return lambda: ls.loop.run_until_complete(one())

    return Stage(
        "sensors.imu_thread_to_loop",
        setup,
        n=400,
        warmup=20,
        extra=lambda: state["s"].extra("age"),
    )


class _Gate:
    """Lets the grab thread produce exactly one frame per ``release()``."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.stop = False

    def wait(self) -> bool:
        while not self.event.wait(0.1):
            if self.stop:
                return False
        self.event.clear()
        return True


def _camera_stage(name: str, make: Callable[[_Gate], FrameSource]) -> Stage:
    state: dict[str, _LoopStage] = {}

    def setup() -> Callable[[], Any]:
        ls = state["s"] = _LoopStage()
        gate = _Gate()
        source = make(gate)

        def close() -> None:
            gate.stop = True
            source.close()

        ls.close_source = close
        source.start()

        async def one() -> None:
            frame = await source.next_frame(5.0)
            ls.latency_ms.append((time.monotonic_ns() - frame.t_ns) / 1e6)

        def call() -> None:
            gate.event.set()
            ls.loop.run_until_complete(one())

        return call

    return Stage(name, setup, n=200, warmup=10, extra=lambda: state["s"].extra("handoff"))


def _file_source(gate: _Gate) -> FrameSource:
    import cv2

    from robotd.sensors.camera.file import FileFrameSource

    folder = Path(tempfile.mkdtemp(prefix="robotd-bench-"))
    path = folder / "omni.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), 30.0, (FRAME_W, FRAME_H))
    for i in range(60):  # an omni-like picture: a green disc, field lines, a robot body
        img = np.full((FRAME_H, FRAME_W, 3), 40, np.uint8)
        centre = (FRAME_W // 2, FRAME_H // 2)
        cv2.circle(img, centre, 180, (60, 160, 60), -1)
        cv2.line(img, (140 + i, 60), (500 - i, 300), (255, 255, 255), 4)
        cv2.circle(img, centre, 90 + i % 20, (255, 255, 255), 3)
        cv2.circle(img, centre, 30, (20, 20, 20), -1)
        writer.write(img)
    writer.release()

    class GatedFile(FileFrameSource):
        def _grab(self) -> tuple[np.ndarray, int, float | None] | None:
            return super()._grab() if gate.wait() else None

        def close(self) -> None:
            super().close()
            path.unlink(missing_ok=True)
            folder.rmdir()

    return GatedFile(path, speed=0, loop=True, lossless=False)


def _sim_source(gate: _Gate) -> FrameSource:
    from robotd.sensors.camera.sim import SimFrameSource

    image = np.zeros((FRAME_H, FRAME_W, 3), np.uint8)

    def render(t_ns: int) -> np.ndarray:
        return image.copy()  # the renderer's own cost is measured in sim.omni_render

    class GatedSim(SimFrameSource):
        def _grab(self) -> tuple[np.ndarray, int, float | None] | None:
            return super()._grab() if gate.wait() else None

    return GatedSim(render, fps=1000.0, realtime=False)


def stages() -> list[Stage]:
    """IMU cost per sample (against the fake) and camera source-to-loop latency."""
    return [
        Stage("sensors.imu_fifo_sample", lambda: _imu_poll(True), n=4000, warmup=200),
        Stage("sensors.imu_fake_only", _fake_only, n=4000, warmup=200),
        Stage("sensors.imu_data_ready_sample", lambda: _imu_poll(False), n=4000, warmup=200),
        Stage("sensors.imu_source_sample", _source_step, n=4000, warmup=200),
        _imu_thread_stage(),
        _camera_stage("sensors.camera_file_to_loop", _file_source),
        _camera_stage("sensors.camera_sim_to_loop", _sim_source),
    ]
