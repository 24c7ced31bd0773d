"""A :class:`~robotd.daemon.pipeline.Pipeline` that writes every call it is given into the
match log (robotd.daemon.call_log), so that ``robotd replay`` can make the same calls
again, in the same order, on a simulated clock.

Only the calls that change the filter or the plan are written: the inputs (gyro, MCU,
frames' results, fixes, the operator's word) and every estimate asked for, because each
one also lets the time-ordered feed release what is due (the estimate it answered is
written beside it, for the replay to compare against). Writing is a queue put; the file
is written by the log's own thread.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from robotd.config import Config
from robotd.daemon.call_log import CONFIG_TOPIC, PIPELINE_TOPIC, config_record, encode_call
from robotd.daemon.pipeline import FramePlan, Pipeline, WheelInterval
from robotd.fusion.types import PoseEstimate
from robotd.matchlog.writer import LogWriter
from robotd.sensors.clock import MONOTONIC, Clock
from robotd.sensors.imu.source import GyroSample
from robotd.vision.cnn import CnnResult
from robotd.vision.compass import CompassReading
from robotd.vision.linefit import LineFix


class RecordingPipeline(Pipeline):
    """The pipeline, each call also written to the log :meth:`attach` gives it (wall-clock
    log times); nothing is written before."""

    def __init__(
        self, cfg: Config, clock: Clock = MONOTONIC, *, wall_ns: Callable[[], int] = time.time_ns
    ) -> None:
        super().__init__(cfg, clock)
        self._log: LogWriter | None = None
        self._wall_ns = wall_ns

    def attach(self, log: LogWriter) -> None:
        """Write from now on into ``log``, starting with the config and model identity."""
        self._log = log
        wall = self._wall_ns()
        log.write(CONFIG_TOPIC, config_record(self.cfg), wall, wall)

    def _write(
        self, call: str, *args: Any, pose: PoseEstimate | None = None, at_ns: int | None = None
    ) -> None:
        """The record of ``call``; ``at_ns``: the clock's now when it was made (default now)."""
        if self._log is None:
            return
        xyt = None if pose is None else (pose.x, pose.y, pose.theta)
        t_ns = self.clock.now_ns() if at_ns is None else at_ns
        wall = self._wall_ns()
        self._log.write(PIPELINE_TOPIC, encode_call(t_ns, call, args, xyt), wall, wall)

    def gyro(self, sample: GyroSample) -> None:
        self._write("gyro", sample)
        super().gyro(sample)

    def gyro_seen(self, t_ns: int) -> None:
        self._write("gyro_seen", t_ns)
        super().gyro_seen(t_ns)

    def mcu_seen(self, t_ns: int) -> None:
        self._write("mcu_seen", t_ns)
        super().mcu_seen(t_ns)

    def odometry_message(
        self,
        mcu_time_us: int,
        ticks: tuple[int, ...],
        *,
        t_end_ns: int,
        received_ns: int,
        ticks_per_rev: int | None = None,
    ) -> WheelInterval | None:
        self._write("odometry_message", mcu_time_us, ticks, t_end_ns, received_ns, ticks_per_rev)
        return super().odometry_message(
            mcu_time_us, ticks, t_end_ns=t_end_ns, received_ns=received_ns,
            ticks_per_rev=ticks_per_rev,
        )  # fmt: skip

    def odometry_reset(self) -> None:
        self._write("odometry_reset")
        super().odometry_reset()

    def plan_frame(self, t_ns: int) -> FramePlan:
        self._write("plan_frame", t_ns)
        return super().plan_frame(t_ns)

    def vision_result(
        self, t_ns: int, result: CnnResult, reading: CompassReading | None
    ) -> tuple[bool, bool | None]:
        self._write("vision_result", t_ns, result, reading)
        return super().vision_result(t_ns, result, reading)

    def line_fix(self, t_ns: int, fix: LineFix) -> bool:
        self._write("line_fix", t_ns, fix)
        return super().line_fix(t_ns, fix)

    def pose_fix(
        self, t_ns: int, x: float, y: float, theta: float, cov: np.ndarray, source: str
    ) -> bool:
        self._write("pose_fix", t_ns, x, y, theta, cov, source)
        return super().pose_fix(t_ns, x, y, theta, cov, source)

    def set_pose(self, t_ns: int, x: float, y: float, theta: float) -> None:
        self._write("set_pose", t_ns, x, y, theta)
        super().set_pose(t_ns, x, y, theta)

    def heading_button(self, t_ns: int, theta: float) -> bool:
        self._write("heading_button", t_ns, theta)
        return super().heading_button(t_ns, theta)

    def estimate_at(self, t_ns: int) -> PoseEstimate:
        called_ns = self.clock.now_ns()  # the feed releases by this now
        est = super().estimate_at(t_ns)
        self._write("estimate_at", t_ns, pose=est, at_ns=called_ns)
        return est
