"""A :class:`~robotd.daemon.pipeline.Pipeline` that writes every call it is given into the
match log (robotd.daemon.call_log), so that ``robotd replay`` can make the same calls
again, in the same order, on a simulated clock.

Only the calls that change the filter or the plan are written: the inputs (gyro, MCU,
frames' results, fixes, the operator's word) and every estimate asked for, because each
one also lets the time-ordered feed release what is due (the estimate it answered is
written beside it, for the replay to compare against). The calls go out in batches,
one message per published message or MAX_BATCH calls: a message per call cost the
log's thread more GIL than the loop could spare. Each record also holds every
reading of the clock the call made (the feed's "now"), so that the replay's clock gives
the very same answers: the feed's wait adapts to how late samples arrive, and a
microsecond's difference there moves a sample to the next flush. Writing is a queue put;
the file is written by the log's own thread.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from robotd.config import Config
from robotd.daemon.call_log import (
    CONFIG_TOPIC,
    PIPELINE_TOPIC,
    config_record,
    encode_batch,
    encode_call,
)
from robotd.daemon.pipeline import FramePlan, Pipeline, WheelInterval
from robotd.fusion.types import PoseEstimate
from robotd.matchlog.writer import LogWriter
from robotd.sensors.clock import MONOTONIC, Clock
from robotd.sensors.imu.source import GyroSample
from robotd.vision.cnn import CnnResult
from robotd.vision.compass import CompassReading
from robotd.vision.linefit import LineFix

MAX_BATCH = 256  # calls in one message at most (a publish flushes sooner: ~100 Hz)


class RecordingClock:
    """``clock``, each :meth:`now_ns` answer also kept until :meth:`take_reads`."""

    def __init__(self, clock: Clock) -> None:
        self._clock = clock
        self._reads: list[int] = []

    def now_ns(self) -> int:
        t = self._clock.now_ns()
        self._reads.append(t)
        return t

    def sleep(self, seconds: float) -> None:
        self._clock.sleep(seconds)

    def take_reads(self) -> list[int]:
        """The answers since the last call, oldest first."""
        reads, self._reads = self._reads, []
        return reads


class RecordingPipeline(Pipeline):
    """The pipeline, each call also written to the log :meth:`attach` gives it (wall-clock
    log times); nothing is written before."""

    def __init__(
        self, cfg: Config, clock: Clock = MONOTONIC, *, wall_ns: Callable[[], int] = time.time_ns
    ) -> None:
        self._recording_clock = RecordingClock(clock)
        super().__init__(cfg, self._recording_clock)
        self._log: LogWriter | None = None
        self._wall_ns = wall_ns
        self._batch: list[bytes] = []

    def attach(self, log: LogWriter) -> None:
        """Write from now on into ``log``, starting with the config and model identity."""
        self._log = log
        wall = self._wall_ns()
        log.write(CONFIG_TOPIC, config_record(self.cfg), wall, wall)

    def _begin(self) -> int:
        """The call's time: the clock now (reads before it are not this call's)."""
        self._recording_clock.take_reads()
        return self.clock.now_ns()

    def _write(self, t_ns: int, call: str, *args: Any, pose: PoseEstimate | None = None) -> None:
        """The record of ``call`` made at ``t_ns``, with the clock reads it made."""
        reads = self._recording_clock.take_reads()
        if self._log is None:
            return
        xyt = None if pose is None else (pose.x, pose.y, pose.theta)
        self._batch.append(encode_call(t_ns, call, args, xyt, reads=reads[1:]))  # [0]: t_ns
        if len(self._batch) >= MAX_BATCH:
            self.flush_log()

    def flush_log(self) -> None:
        """Write the calls made since the last flush as one message (the daemon calls this
        before each message it publishes, so the log keeps the live order)."""
        if self._log is not None and self._batch:
            wall = self._wall_ns()
            self._log.write(PIPELINE_TOPIC, encode_batch(self._batch), wall, wall)
        self._batch = []

    def gyro(self, sample: GyroSample) -> None:
        t = self._begin()
        super().gyro(sample)
        self._write(t, "gyro", sample)

    def gyro_seen(self, t_ns: int) -> None:
        t = self._begin()
        super().gyro_seen(t_ns)
        self._write(t, "gyro_seen", t_ns)

    def mcu_seen(self, t_ns: int) -> None:
        t = self._begin()
        super().mcu_seen(t_ns)
        self._write(t, "mcu_seen", t_ns)

    def odometry_message(
        self,
        mcu_time_us: int,
        ticks: tuple[int, ...],
        *,
        t_end_ns: int,
        received_ns: int,
        ticks_per_rev: int | None = None,
    ) -> WheelInterval | None:
        t = self._begin()
        out = super().odometry_message(
            mcu_time_us, ticks, t_end_ns=t_end_ns, received_ns=received_ns,
            ticks_per_rev=ticks_per_rev,
        )  # fmt: skip
        self._write(t, "odometry_message", mcu_time_us, ticks, t_end_ns, received_ns, ticks_per_rev)
        return out

    def odometry_reset(self) -> None:
        t = self._begin()
        super().odometry_reset()
        self._write(t, "odometry_reset")

    def plan_frame(self, t_ns: int) -> FramePlan:
        t = self._begin()
        out = super().plan_frame(t_ns)
        self._write(t, "plan_frame", t_ns)
        return out

    def vision_result(
        self, t_ns: int, result: CnnResult, reading: CompassReading | None
    ) -> tuple[bool, bool | None]:
        t = self._begin()
        out = super().vision_result(t_ns, result, reading)
        self._write(t, "vision_result", t_ns, result, reading)
        return out

    def line_fix(self, t_ns: int, fix: LineFix) -> bool:
        t = self._begin()
        out = super().line_fix(t_ns, fix)
        self._write(t, "line_fix", t_ns, fix)
        return out

    def pose_fix(
        self, t_ns: int, x: float, y: float, theta: float, cov: np.ndarray, source: str
    ) -> bool:
        t = self._begin()
        out = super().pose_fix(t_ns, x, y, theta, cov, source)
        self._write(t, "pose_fix", t_ns, x, y, theta, cov, source)
        return out

    def set_pose(self, t_ns: int, x: float, y: float, theta: float) -> None:
        t = self._begin()
        super().set_pose(t_ns, x, y, theta)
        self._write(t, "set_pose", t_ns, x, y, theta)

    def heading_button(self, t_ns: int, theta: float) -> bool:
        t = self._begin()
        out = super().heading_button(t_ns, theta)
        self._write(t, "heading_button", t_ns, theta)
        return out

    def estimate_at(self, t_ns: int) -> PoseEstimate:
        t = self._begin()
        est = super().estimate_at(t_ns)
        self._write(t, "estimate_at", t_ns, pose=est)
        return est
