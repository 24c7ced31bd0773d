"""Traction check: wheels that change speed while the body does not (skid, blocked robot).

Outside a slip episode the wheels are the filter's velocity input, so their own
innovation cannot show that they slip (robotd.fusion.slip). The accelerometer can:
over a short window the velocity change the wheels report must equal the integrated
acceleration (plus the turn of the body frame, u̇ = a_x + ω·v, v̇ = a_y − ω·u). A robot
that drives into a standing one slowly (no hit), or whose tyres spin when the drive asks
for more than the carpet holds, shows the wheels speeding up while the body felt nothing.

:class:`TractionCheck` is fed in arrival order (it is not part of the filter's replayed
state); when the mismatch over ``window_s`` exceeds ``threshold_m_s`` it returns the
window's start time, and the filter starts a slip episode *there* (inserted into its
history, so the odometry of the window is re-judged and the velocity the wheels had
wrongly built up is undone).

The accelerometer has to earn that say first: the check is armed only after
``ARM_WINDOWS`` separate windows in which the wheels changed speed by at least
``ARM_DV_M_S`` and the accelerometer felt the same change. An accelerometer that does
not sense the motion — stuck, mounted wrong, a simulated MCU whose IMU feels only
gravity — would otherwise call every start a skid and freeze the estimate.
"""

from __future__ import annotations

import math
from collections import deque

ARM_WINDOWS = 3  # confirming windows before the check may report a skid
ARM_DV_M_S = 0.3  # the wheels' speed change that makes a window confirming, m/s


class TractionCheck:
    """See the module docstring. Units: ns, m/s, m/s², rad/s; robot frame."""

    def __init__(self, window_s: float, threshold_m_s: float) -> None:
        if not (window_s > 0 and threshold_m_s > 0):
            raise ValueError(
                f"traction check needs window_s > 0 and threshold_m_s > 0, "
                f"got {window_s}, {threshold_m_s}"
            )
        self.window_ns = round(window_s * 1e9)
        self.threshold = threshold_m_s
        self._odo: deque[tuple[int, float, float, float, float]] = deque()  # t, u, v, Iu, Iv
        self._integral = [0.0, 0.0]  # ∫(a + turn term) dt since start, m/s
        self._last_acc_ns: int | None = None
        self.skids = 0
        self.confirmed = 0  # windows in which the accelerometer felt what the wheels did
        self._confirmed_ns: int | None = None

    @property
    def armed(self) -> bool:
        """True once the accelerometer has shown that it feels the robot's motion."""
        return self.confirmed >= ARM_WINDOWS

    def reset(self) -> None:
        """Forget the history (a slip episode, a hit, a re-initialisation)."""
        self._odo.clear()
        self._last_acc_ns = None

    def accel(self, t_ns: int, ax: float, ay: float, omega: float) -> None:
        """One accelerometer sample (offset removed) and the turn rate at ``t_ns``."""
        last, self._last_acc_ns = self._last_acc_ns, t_ns
        if last is None or not self._odo or not 0 < t_ns - last <= 50_000_000:
            if last is not None and t_ns - last > 50_000_000:
                self.reset()
            return
        dt = (t_ns - last) / 1e9
        u, v = self._odo[-1][1], self._odo[-1][2]
        self._integral[0] += (ax + omega * v) * dt
        self._integral[1] += (ay - omega * u) * dt

    def odometry(self, t_ns: int, u: float, v: float) -> int | None:
        """A wheel-odometry body velocity at ``t_ns``; the skid's start time, or None."""
        odo = self._odo
        acc = self._last_acc_ns
        if acc is None or abs(t_ns - acc) > 50_000_000:  # no accelerometer: nothing to check
            odo.clear()
            return None
        if odo and not 0 < t_ns - odo[-1][0] <= 50_000_000:
            odo.clear()
        odo.append((t_ns, u, v, self._integral[0], self._integral[1]))
        while len(odo) > 2 and t_ns - odo[1][0] >= self.window_ns:
            odo.popleft()
        t0, u0, v0, iu0, iv0 = odo[0]
        if t_ns - t0 < self.window_ns:
            return None
        du, dv = u - u0, v - v0
        miss = math.hypot(du - (self._integral[0] - iu0), dv - (self._integral[1] - iv0))
        if miss <= self.threshold:
            last = self._confirmed_ns
            if (
                math.hypot(du, dv) >= ARM_DV_M_S
                and miss <= 0.5 * math.hypot(du, dv)
                and (last is None or t_ns - last >= self.window_ns)
            ):
                self.confirmed += 1
                self._confirmed_ns = t_ns
            return None
        if not self.armed:
            return None
        self.skids += 1
        self.reset()
        return t0
