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
from typing import Final

WINDOW_S: Final = 0.5
GAIN: Final = 0.1
MAX_GAP_NS: Final = 50_000_000  # a sensor silent longer than this breaks the window
MAX_OFFSET_M_S2: Final = 3.0  # a correction beyond this is not an offset: clamp

_Odo = tuple[int, float, float]  # (t_ns, u, v)
ZeroState = tuple[
    tuple[float, float], int, _Odo | None, tuple[float, float], int | None, _Odo | None
]


class AccelZero:
    """Planar accelerometer offset (m/s², robot frame) learned against wheel odometry.

    Feed :meth:`accel` with each accelerometer sample (as read, offset not removed) and
    :meth:`odometry` with each wheel-odometry body velocity; :attr:`offset` is what to
    subtract from readings. :meth:`interrupt` drops the current window (a hit, a slip
    episode). Deterministic, no clock of its own; :meth:`state` / :meth:`restore` for
    the filter's snapshots.
    """

    def __init__(self) -> None:
        self.offset = (0.0, 0.0)
        self.windows = 0  # windows used so far
        self._start: _Odo | None = None  # odometry at the window's start
        self._sum = [0.0, 0.0]  # ∫(a + turn term) dt since the start, m/s
        self._last_acc_ns: int | None = None
        self._last_odo: _Odo | None = None

    def state(self) -> ZeroState:
        """The state as a tuple (for snapshots)."""
        return (self.offset, self.windows, self._start, (self._sum[0], self._sum[1]),
                self._last_acc_ns, self._last_odo)  # fmt: skip

    def restore(self, state: ZeroState) -> None:
        """Back to a :meth:`state` tuple."""
        self.offset, self.windows, self._start, acc_sum, self._last_acc_ns, self._last_odo = state
        self._sum = list(acc_sum)

    def interrupt(self) -> None:
        """Forget the window in progress (the wheels are not the velocity now)."""
        self._start = None
        self._sum = [0.0, 0.0]

    def accel(self, t_ns: int, ax: float, ay: float, omega: float) -> None:
        """One reading (m/s², robot frame, as read) at ``t_ns``; ``omega`` the turn rate (rad/s)."""
        last, self._last_acc_ns = self._last_acc_ns, t_ns
        if self._start is None or last is None or self._last_odo is None:
            return
        dt = (t_ns - last) / 1e9
        if not 0.0 < dt * 1e9 <= MAX_GAP_NS:
            self.interrupt()
            return
        u, v = self._last_odo[1], self._last_odo[2]
        self._sum[0] += (ax + omega * v) * dt
        self._sum[1] += (ay - omega * u) * dt

    def odometry(self, t_ns: int, u: float, v: float) -> None:
        """A wheel-odometry body velocity (m/s, already divided by the odometry scale)."""
        prev, self._last_odo = self._last_odo, (t_ns, u, v)
        acc = self._last_acc_ns
        if prev is None or t_ns - prev[0] > MAX_GAP_NS or acc is None or t_ns - acc > MAX_GAP_NS:
            self.interrupt()
        if self._start is None:
            self._start, self._sum = (t_ns, u, v), [0.0, 0.0]
            return
        span = (t_ns - self._start[0]) / 1e9
        if span < WINDOW_S:
            return
        # The window's mean reading minus the mean acceleration the wheels saw: the zero's
        # error in this window; the offset follows it by GAIN.
        ex = (self._sum[0] - (u - self._start[1])) / span
        ey = (self._sum[1] - (v - self._start[2])) / span
        ox = _clamp(self.offset[0] + GAIN * (ex - self.offset[0]))
        oy = _clamp(self.offset[1] + GAIN * (ey - self.offset[1]))
        self.offset = (ox, oy)
        self.windows += 1
        self._start, self._sum = (t_ns, u, v), [0.0, 0.0]


def _clamp(a: float) -> float:
    return math.copysign(min(abs(a), MAX_OFFSET_M_S2), a)
