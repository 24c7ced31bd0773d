"""What the accelerometer of a simulated robot senses: the body's mean planar acceleration
over a sample period, from how the world moved it (contacts included).

:func:`mean_body_accel` serves a simulation that keeps a log of its physics steps (the fast
match evaluation, robotd.evaluation.match); :class:`AccelSampler` one that runs in real
time (the simulated robot of ``robotd sim``, robotd.daemon.simrobot).
"""

from __future__ import annotations

from typing import Any

from robotd.kinematics import field_to_robot


def mean_body_accel(log: Any, t_ns: int, period_ns: int) -> tuple[float, float]:
    """The mean robot-frame planar acceleration (m/s²) over the sample period round ``t_ns``.

    ``log``: (step end ns, true heading rad, vx, vy m/s) per physics step, the velocity
    from the body's displacement (a stop or push at contact shows as the step it
    happened in). The mean over the period is the velocity change across it, which keeps
    every impulse's integral (what the chip's anti-alias filter passes on).
    """
    half = period_ns // 2
    v0, v1 = _step_at(log, t_ns - half), _step_at(log, t_ns + half)
    th = _step_at(log, t_ns)[2]
    span = 2 * half / 1e9
    return field_to_robot((v1[0] - v0[0]) / span, (v1[1] - v0[1]) / span, th)


class AccelSampler:
    """The accelerometer's planar reading for a simulator that runs in real time.

    Called at each sample time with the body's moved velocity (field frame, m/s, contacts
    included: :attr:`robotd.sim.world.World.moved_velocity`) and heading, it returns the
    mean robot-frame acceleration (m/s²) since the previous call: the velocity change
    across the sample period, so a contact's impulse keeps its integral whatever the
    physics step (what the chip's anti-alias filter passes on). Repeated or earlier times
    return the last reading.
    """

    def __init__(self) -> None:
        self._prev: tuple[int, float, float] | None = None
        self._last = (0.0, 0.0)

    def __call__(self, t_ns: int, vx: float, vy: float, theta: float) -> tuple[float, float]:
        prev = self._prev
        if prev is not None and t_ns <= prev[0]:
            return self._last
        self._prev = (t_ns, vx, vy)
        if prev is None:
            return self._last
        dt = (t_ns - prev[0]) / 1e9
        self._last = field_to_robot((vx - prev[1]) / dt, (vy - prev[2]) / dt, theta)
        return self._last


def _step_at(log: Any, t_ns: int) -> tuple[float, float, float]:
    """(vx, vy, θ) of the physics step covering ``t_ns`` (the newest after the log)."""
    hit = log[-1]
    for entry in reversed(log):  # samples are near the newest steps
        if entry[0] < t_ns:
            break
        hit = entry
    _, th, vx, vy = hit
    return (vx, vy, th)
