"""Benchmark stages: the pose EKF (target: predict + update <= 100 µs).

Each stage times one input as the daemon delivers it, on a filter that has already run
for a while (history full, so pruning and bookkeeping are included):

- ``fusion.gyro``: one 200 Hz gyro sample: predict 5 ms with it as the turn-rate input
  (the gyro is an input of the motion model, so this is the predict half);
- ``fusion.odometry``: predict + wheel-odometry update (eq. 4-5 inverse inside): the
  predict + update the 100 µs target is about;
- ``fusion.cnn_fix``: predict + gated CNN position update, on time;
- ``fusion.line_fix``: predict + a line-fit position update (robotd.vision.linefit), on time;
- ``fusion.cnn_fix_late``: a CNN fix captured 100 ms ago: insertion plus the replay of
  the ~30 gyro/odometry events since (history + replay).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from robotd.bench.core import Stage
from robotd.config import Config
from robotd.fusion import PoseEkf

MS = 1_000_000
TARGET_US = 100.0


class _Feed:
    """A filter warmed up on 2 s of circling, and a clock that moves on with each call."""

    def __init__(self) -> None:
        self.ekf = PoseEkf.from_config(Config())
        self.ekf.set_pose(0, 3.0, 4.0, 0.0)
        self.t = 0
        self.cov = np.eye(2) * 0.05
        self.line_cov = np.array([[0.0025, 0.0], [0.0, 0.3]])  # one line seen, across y
        self.wheels = self.ekf.drive.wheel_speeds(0.5, 0.3, 0.8, 0.0)
        for k in range(400):
            self.gyro()
            if k % 2:
                self.odo()

    def gyro(self) -> None:
        self.t += 5 * MS
        self.ekf.update_gyro(self.t, 0.8)

    def odo(self) -> None:
        self.t += 5 * MS
        self.ekf.update_wheels(self.t, self.wheels)

    def fix(self) -> None:
        self.t += 5 * MS
        x = self.ekf.state  # a fix 0.14 m off the estimate: accepted, a real update
        self.ekf.update_position(self.t, (x[0] + 0.1, x[1] - 0.1), self.cov)

    def line_fix(self) -> None:
        self.t += 5 * MS
        x = self.ekf.state  # 3 cm off the estimate: accepted
        self.ekf.update_line_position(self.t, (x[0] + 0.02, x[1] - 0.02), self.line_cov)


def _gyro() -> Callable[[], Any]:
    return _Feed().gyro


def _odo() -> Callable[[], Any]:
    return _Feed().odo


def _fix() -> Callable[[], Any]:
    return _Feed().fix


def _line_fix() -> Callable[[], Any]:
    return _Feed().line_fix


def _late_fix() -> Callable[[], Any]:
    feed = _Feed()
    t_fix = feed.t - 100 * MS
    e = feed.ekf.estimate(t_fix)
    xy = (e.x, e.y)
    cov = np.eye(2) * 0.05
    return lambda: feed.ekf.update_position(t_fix, xy, cov)


def _target() -> dict[str, Any]:
    return {"target_us": TARGET_US}


def stages() -> list[Stage]:
    """The EKF's per-input costs (see the module docstring)."""
    return [
        Stage("fusion.gyro", _gyro, n=3000, warmup=200, extra=_target),
        Stage("fusion.odometry", _odo, n=3000, warmup=200, extra=_target),
        Stage("fusion.cnn_fix", _fix, n=1000, warmup=50, extra=_target),
        Stage("fusion.line_fix", _line_fix, n=1000, warmup=50, extra=_target),
        Stage("fusion.cnn_fix_late", _late_fix, n=300, warmup=20),
    ]
