"""The accelerometer's planar zero, kept right while the robot drives.

The start-up calibration takes the mean reading at rest as the accelerometer's zero
(robotd.sensors.imu.calibration). That zero is wrong when the robot was not really at
rest (another robot pushing it during the calibration: the quietest of the windows is
then used) and it drifts with temperature and with the tilt of the carpet under the
robot. The filter integrates the accelerometer only during slip episodes (bumps and
shoves, robotd.fusion.slip), where an offset of 1 m/s² becomes a velocity error of
1 m/s per second — seconds of metres-wrong position in a long contact.

Outside those episodes the wheels measure the velocity; over a window of
``WINDOW_S`` the velocity change they saw must equal the integrated acceleration (plus
the turn of the body frame, u̇ = a_x + ω·v, v̇ = a_y − ω·u). The mean difference is the
zero's error; :class:`AccelZero` moves its offset a fraction ``GAIN`` towards each
window's estimate (a time constant of ~``WINDOW_S / GAIN`` seconds), skipping windows
with a hit, a slip episode, or a gap in either sensor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Final

WINDOW_S: Final = 0.5
GAIN: Final = 0.1
MAX_GAP_NS: Final = 50_000_000  # a sensor silent longer than this breaks the window
MAX_OFFSET_M_S2: Final = 3.0  # a correction beyond this is not an offset: clamp
NO_INTEGRAL: Final = (0.0, 0.0)  # the integral of a window not started (one object: ``is``)


@dataclass(frozen=True, slots=True)
class OdometryAt:
    """A wheel-odometry body velocity (m/s, robot frame, over the odometry scale) at ``t_ns``."""

    t_ns: int
    u_m_s: float
    v_m_s: float


@dataclass(frozen=True, slots=True)
class AccelZeroState:
    """The learned zero and the window in progress, part of the filter's snapshots."""

    offset: tuple[float, float] = (0.0, 0.0)  # m/s², robot frame: subtract from readings
    windows: int = 0  # windows used so far
    start: OdometryAt | None = None  # odometry at the window's start (None: no window)
    integral: tuple[float, float] = NO_INTEGRAL  # ∫(a + turn term) dt since the start, m/s
    last_accel_ns: int | None = None  # the latest accelerometer sample's time
    last_odometry: OdometryAt | None = None


class AccelZero:
    """Planar accelerometer offset (m/s², robot frame) learned against wheel odometry.

    Feed :meth:`accel` with each accelerometer sample (as read, offset not removed) and
    :meth:`odometry` with each wheel-odometry body velocity; :attr:`offset` is what to
    subtract from readings. :meth:`interrupt` drops the current window (a hit, a slip
    episode). Deterministic, no clock of its own; :meth:`state` / :meth:`restore` for
    the filter's snapshots (one immutable :class:`AccelZeroState`, replaced as it changes).
    """

    def __init__(self) -> None:
        self._state = AccelZeroState()

    @property
    def offset(self) -> tuple[float, float]:
        """The zero (m/s², robot frame) to subtract from readings."""
        return self._state.offset

    @property
    def windows(self) -> int:
        """Windows used so far."""
        return self._state.windows

    def state(self) -> AccelZeroState:
        """The state (for snapshots)."""
        return self._state

    def restore(self, state: AccelZeroState) -> None:
        """Back to a :meth:`state`."""
        self._state = state

    def interrupt(self) -> None:
        """Forget the window in progress (the wheels are not the velocity now)."""
        s = self._state
        if s.start is not None or s.integral is not NO_INTEGRAL:
            self._state = replace(s, start=None, integral=NO_INTEGRAL)

    def accel(self, t_ns: int, ax: float, ay: float, omega: float) -> None:
        """One reading (m/s², robot frame, as read) at ``t_ns``; ``omega`` the turn rate (rad/s)."""
        s = self._state
        last, odo = s.last_accel_ns, s.last_odometry
        if s.start is None or last is None or odo is None:
            self._state = AccelZeroState(s.offset, s.windows, s.start, s.integral, t_ns, odo)
            return
        dt = (t_ns - last) / 1e9
        if not 0.0 < dt * 1e9 <= MAX_GAP_NS:  # a gap: the window in progress is gone
            self._state = AccelZeroState(s.offset, s.windows, None, NO_INTEGRAL, t_ns, odo)
            return
        u, v = odo.u_m_s, odo.v_m_s
        ix, iy = s.integral
        integral = (ix + (ax + omega * v) * dt, iy + (ay - omega * u) * dt)
        # Positional (offset, windows, start, integral, last_accel_ns, last_odometry): once
        # per sample, and keywords or replace() would cost a few % of a gyro update.
        self._state = AccelZeroState(s.offset, s.windows, s.start, integral, t_ns, odo)

    def odometry(self, t_ns: int, u: float, v: float) -> None:
        """A wheel-odometry body velocity (m/s, already divided by the odometry scale)."""
        s = self._state
        prev, now, acc = s.last_odometry, OdometryAt(t_ns, u, v), s.last_accel_ns
        start, integral = s.start, s.integral
        if prev is None or t_ns - prev.t_ns > MAX_GAP_NS or acc is None or t_ns - acc > MAX_GAP_NS:
            start, integral = None, NO_INTEGRAL  # a gap: the window in progress is gone
        offset, windows = s.offset, s.windows
        if start is None:
            start, integral = now, NO_INTEGRAL
        elif (span := (t_ns - start.t_ns) / 1e9) >= WINDOW_S:
            # The window's mean reading minus the mean acceleration the wheels saw: the
            # zero's error in this window; the offset follows it by GAIN.
            ex = (integral[0] - (u - start.u_m_s)) / span
            ey = (integral[1] - (v - start.v_m_s)) / span
            offset = (
                _clamp(offset[0] + GAIN * (ex - offset[0])),
                _clamp(offset[1] + GAIN * (ey - offset[1])),
            )
            windows += 1
            start, integral = now, NO_INTEGRAL
        self._state = AccelZeroState(offset, windows, start, integral, acc, now)


def _clamp(a: float) -> float:
    return math.copysign(min(abs(a), MAX_OFFSET_M_S2), a)
