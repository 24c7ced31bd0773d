"""The simulated robot's ground-truth lookup that the render-ahead camera relies on."""

from __future__ import annotations

import math
import threading
import time

import pytest

from robotd.config import Config
from robotd.daemon.simrobot import EXTRAPOLATE_MAX_S, FRAME_WAIT_MAX_S, SimRobot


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


def test_a_frame_past_a_stalled_physics_thread_waits_for_the_step_that_covers_it() -> None:
    """A frame stamped 50 ms after the newest step (the physics thread held off) shows the
    world at its stamp once the thread steps again, not the extrapolation's 20 ms cap."""
    ms = 1_000_000
    robot = robot_with_history([(0, 0.0, 0.0, 0.0), (2 * ms, 0.004, 0.0, 0.0)])  # 2 m/s

    def physics_resumes() -> None:
        time.sleep(0.03)
        with robot._stepped:
            robot._poses.append((52 * ms, 0.104, 0.0, 0.0))
            robot._stepped.notify_all()

    thread = threading.Thread(target=physics_resumes)
    thread.start()
    x, _y, _th = robot._pose_for_frame(52 * ms)
    thread.join()
    assert x == pytest.approx(0.104)
    assert robot.frames_waited == 1
    # within the extrapolation's reach a frame does not wait
    assert robot._pose_for_frame(60 * ms)[0] == pytest.approx(0.104 + 2.0 * 0.008)
    assert robot.frames_waited == 1


def test_a_frame_waits_for_the_physics_a_bounded_time() -> None:
    ms = 1_000_000
    robot = robot_with_history([(0, 0.0, 0.0, 0.0), (2 * ms, 0.004, 0.0, 0.0)])
    t0 = time.monotonic()
    x, _y, _th = robot._pose_for_frame(10_000 * ms)  # the physics never steps again
    waited = time.monotonic() - t0
    assert 0.9 * FRAME_WAIT_MAX_S <= waited < 10 * FRAME_WAIT_MAX_S  # then it renders anyway
    assert x == pytest.approx(0.004 + 2.0 * EXTRAPOLATE_MAX_S)


def test_the_chip_sees_the_motion_of_each_sample_time_not_the_newest_step() -> None:
    """After a stall the fake MPU6050 makes up the samples it owes for past times: each
    gets the physics step covering it (the turn rate and moved velocity of then)."""
    ms = 1_000_000
    robot = SimRobot(Config(), seed=0, render=False)
    robot._motion.extend([(2 * ms, 0.0, 0.5, 0.1, 0.0), (4 * ms, 0.001, 1.5, 0.3, 0.0),
                          (6 * ms, 0.004, 2.5, 0.5, 0.0)])  # fmt: skip
    assert robot._chip_truth(3 * ms) == (0.001, 1.5, 0.3, 0.0)  # the step that covers it
    assert robot._chip_truth(1 * ms) == (0.0, 0.5, 0.1, 0.0)  # before the history: oldest


def test_a_chip_sample_past_the_newest_step_steps_the_world_to_it() -> None:
    """No physics thread at all (a stalled one): the chip's samples still see the robot
    turn, because reading one past the newest step steps the world to now."""
    from firmware_iface import messages as m

    robot = SimRobot(Config(), seed=0, render=False)
    robot.mcu.start()  # the MCU's thread only
    try:
        wheels = robot.world.drive.wheel_speeds(0.0, 0.0, 2.0, robot.pose[2])  # 2 rad/s
        w0, w1, w2, w3 = (float(w) for w in wheels)
        turn = m.WheelSpeeds(wheel_rad_s=(w0, w1, w2, w3))
        omega = 0.0
        for _ in range(25):  # 0.5 s: the motors and the body are up to speed
            robot.mcu.call(lambda model: model.handle(turn, time.monotonic()))
            time.sleep(0.02)
            _th, omega, _vx, _vy = robot._chip_truth(time.monotonic_ns())
    finally:
        robot.mcu.close()
    assert robot.steps > 0
    assert omega == pytest.approx(2.0 * (1 - 2 * robot.cfg.sim.slip_frac), rel=0.1)
