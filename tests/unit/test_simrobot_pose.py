"""The simulated robot's ground-truth lookup that the render-ahead camera relies on."""

from __future__ import annotations

import math

import pytest

from robotd.config import Config
from robotd.daemon.simrobot import EXTRAPOLATE_MAX_S, SimRobot


def robot_with_history(steps: list[tuple[int, float, float, float]]) -> SimRobot:
    robot = SimRobot(Config(), seed=0, render=False)
    robot._poses.extend(steps)  # what the physics thread appends after each step
    return robot


def test_pose_between_steps_is_interpolated_with_wrapped_heading() -> None:
    robot = robot_with_history([(0, 0.0, 0.0, math.pi - 0.1), (10, 1.0, 2.0, -math.pi + 0.1)])
    x, y, th = robot.pose_at(5)
    assert (x, y) == pytest.approx((0.5, 1.0))
    assert abs(th) == pytest.approx(math.pi)  # across the wrap, not through 0


def test_pose_after_the_newest_step_follows_the_last_motion_for_a_bounded_time() -> None:
    ms = 1_000_000
    robot = robot_with_history([(0, 0.0, 0.0, 0.0), (2 * ms, 0.004, 0.0, 0.002)])  # 2 m/s
    x, _y, th = robot.pose_at(6 * ms)
    assert x == pytest.approx(0.012)  # 4 ms further at 2 m/s
    assert th == pytest.approx(0.006)
    far = robot.pose_at(10_000 * ms)
    limit = 0.004 + 2.0 * EXTRAPOLATE_MAX_S
    assert far[0] == pytest.approx(limit)  # never runs away with a stale history


def test_pose_before_the_history_is_the_oldest_step() -> None:
    robot = robot_with_history([(100, 1.0, 1.0, 0.5), (200, 2.0, 2.0, 0.5)])
    assert robot.pose_at(0) == (1.0, 1.0, 0.5)
