"""The simulated robot's physics thread against the MCU's encoders (robotd.daemon.simrobot)."""

from __future__ import annotations

import asyncio
import math
import time

import numpy as np

from firmware_iface import messages as m
from robotd.config import load_config
from robotd.daemon.simrobot import SimRobot

STALL_S = 0.5


def drive_straight(robot: SimRobot, seconds: float, stall_at_s: float | None) -> float:
    """Drive forward for ``seconds`` (commands at 50 Hz, as a host keeps the watchdog fed),
    optionally holding the physics thread off for STALL_S from ``stall_at_s``; returns the
    world's travel over the encoders' travel (both in metres)."""
    drive = robot.world.drive
    wheels = drive.wheel_speeds(0.4, 0.0, 0.0, robot.pose[2])
    w0, w1, w2, w3 = (float(w) for w in wheels)
    command = m.WheelSpeeds(wheel_rad_s=(w0, w1, w2, w3))
    x0, y0, _ = robot.pose
    a0 = np.asarray(robot.mcu.wheel_angles_rad)
    t0 = time.monotonic()
    stalled = False
    while (t := time.monotonic() - t0) < seconds:
        robot.mcu.call(lambda model: model.handle(command, time.monotonic()))
        if stall_at_s is not None and not stalled and t >= stall_at_s:
            stalled = True
            with robot._lock:  # the physics thread cannot step: a descheduled process
                end = time.monotonic() + STALL_S
                while time.monotonic() < end:
                    robot.mcu.call(lambda model: model.handle(command, time.monotonic()))
                    time.sleep(0.02)
        time.sleep(0.02)
    stop = m.WheelSpeeds(wheel_rad_s=(0.0,) * 4)
    robot.mcu.call(lambda model: model.handle(stop, time.monotonic()))
    time.sleep(0.3)  # the motors spin down and the physics has stepped it all
    x1, y1, _ = robot.pose
    vx, vy, _om = drive.body_velocity_robot(np.asarray(robot.mcu.wheel_angles_rad) - a0)
    return math.hypot(x1 - x0, y1 - y0) / math.hypot(vx, vy)


async def test_a_stalled_physics_thread_catches_up_what_the_encoders_counted() -> None:
    """After the physics thread was held off 0.5 s of a 1.5 s drive, the world has moved as
    far as the encoders say the wheels went (less the sim's slip), not 0.45 s short; a
    clean-clone CI run ended a goto 0.20 m short of its goal after a 0.58 s process stall."""
    cfg = load_config(env={}, overrides=["sim.opponents=0", "sim.slip_noise=0"])
    robot = SimRobot(cfg, seed=1, render=False)
    await robot.start()
    try:
        ratio = await asyncio.to_thread(drive_straight, robot, 1.5, 0.5)
    finally:
        await robot.close()
    expected = 1.0 - cfg.sim.slip_frac
    assert abs(ratio - expected) < 0.02, f"world/encoder travel {ratio:.3f}, want {expected:.3f}"
    assert robot.catch_up_max_s >= 0.9 * STALL_S
