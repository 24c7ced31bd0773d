"""From a marker fix (the 360 camera's pose) to what the EKF takes (the robot's pose).

Pure functions and small state, no asyncio (the task is :mod:`robotd.daemon.markers_source`):

- :class:`Mount`: where the camera sits on the robot. The camera's forward axis is
  ``mount_yaw_deg`` CCW from the robot's forward axis y_r, its centre at ``mount_offset_m``
  = (x_r right, y_r forward) from the robot's centre, ``camera_height_m`` above the floor.
  Converts poses both ways and carries the (x, y, yaw) covariance through the Jacobian.
- :func:`ekf_covariance`: the solver's covariance is the image's alone (sub-millimetre in
  simulation); the EKF is also told the floors ``fix_min_sigma_*`` (survey error, the
  camera's calibration) and the motion during the capture-time uncertainty
  ``capture_time_sigma_s`` (speed x time, per axis), so a fix taken while driving is not
  believed to the tenth of a millimetre at a time known to a few milliseconds.
- :class:`RejectStreak`: a marker fix is absolute and good to centimetres; when the EKF's
  gate refuses ``reinit_after_rejects`` of them in a row and they agree with each other
  (each follows from the one before at a speed a robot can have: an opponent pushing it
  moves it steadily, a misread marker jumps), the filter is wrong (started on a wrong
  heading, pushed, kidnapped) and the daemon resets the pose to the fix.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np

from robotd.angles import wrap_angle
from robotd.errors import ConfigError

# Consecutive refused fixes agree when the second follows from the first at no more than
# these rates (a robot shoved by another: metres per second, not a teleport), plus slack.
AGREE_SPEED_M_S: Final = 4.0
AGREE_TURN_RAD_S: Final = math.radians(360.0)
AGREE_M: Final = 0.10
AGREE_RAD: Final = math.radians(3.0)


@dataclass(frozen=True)
class Mount:
    """The 360 camera on the robot: yaw offset (rad), centre (x_r, y_r) m, height m."""

    yaw_rad: float = 0.0
    offset_right_m: float = 0.0
    offset_forward_m: float = 0.0
    height_m: float = 0.9

    @classmethod
    def from_config(cls, m: Any) -> Mount:
        """From ``cfg.markers``; ConfigError for an offset that is not two numbers."""
        off = list(m.mount_offset_m)
        if len(off) != 2:
            raise ConfigError(
                f"[markers] mount_offset_m = {off!r}: expected [x_r, y_r] (m, right and forward)"
            )
        return cls(math.radians(m.mount_yaw_deg), float(off[0]), float(off[1]), m.camera_height_m)

    def _offset_f(self, theta: float) -> tuple[float, float]:
        """The camera's offset from the robot centre in frame F at robot heading θ."""
        c, s = math.cos(theta), math.sin(theta)
        # forward = (cos θ, sin θ), right = (sin θ, -cos θ)
        ox, oy = self.offset_right_m, self.offset_forward_m
        return ox * s + oy * c, -ox * c + oy * s

    def camera_from_robot(self, x: float, y: float, theta: float) -> tuple[float, float, float]:
        """Camera (x, y, yaw) in frame F for the robot at (x, y, θ)."""
        dx, dy = self._offset_f(theta)
        return x + dx, y + dy, wrap_angle(theta + self.yaw_rad)

    def robot_from_camera(
        self, x: float, y: float, yaw: float, cov3: np.ndarray | None = None
    ) -> tuple[float, float, float, np.ndarray | None]:
        """Robot (x, y, θ) and its 3x3 covariance from the camera's (x, y, yaw, cov3)."""
        theta = wrap_angle(yaw - self.yaw_rad)
        dx, dy = self._offset_f(theta)
        if cov3 is None:
            return x - dx, y - dy, theta, None
        # d(offset_f)/dθ = (-dy, dx): the robot centre swings round the camera with yaw
        jac = np.array([[1.0, 0.0, dy], [0.0, 1.0, -dx], [0.0, 0.0, 1.0]])
        cov = jac @ np.asarray(cov3, dtype=np.float64) @ jac.T
        return x - dx, y - dy, theta, 0.5 * (cov + cov.T)


def ekf_covariance(
    cov3: np.ndarray,
    *,
    min_sigma_m: float,
    min_sigma_rad: float,
    time_sigma_s: float,
    vx: float = 0.0,
    vy: float = 0.0,
    omega: float = 0.0,
) -> np.ndarray:
    """The covariance the EKF is given for a fix of (x, y, θ) (m², rad²; see the module doc).

    Adds the motion during ``time_sigma_s`` (field velocity vx, vy m/s, turn rate rad/s)
    and lifts each variance to its floor; correlations of the solver's part are kept.
    """
    out = np.array(cov3, dtype=np.float64, copy=True)
    out[0, 0] += (vx * time_sigma_s) ** 2
    out[1, 1] += (vy * time_sigma_s) ** 2
    out[2, 2] += (omega * time_sigma_s) ** 2
    for i, floor in ((0, min_sigma_m), (1, min_sigma_m), (2, min_sigma_rad)):
        out[i, i] = max(out[i, i], floor * floor)
    return 0.5 * (out + out.T)


@dataclass
class RejectStreak:
    """Counts consecutive refused fixes that agree with each other (see the module doc)."""

    needed: int
    count: int = 0
    _last: tuple[int, float, float, float] | None = field(default=None, repr=False)
    resets: int = 0

    def accepted(self) -> None:
        """The filter took a fix: no streak."""
        self.count = 0
        self._last = None

    def rejected(self, t_ns: int, x: float, y: float, theta: float) -> bool:
        """A refused fix (x, y m, θ rad) captured at ``t_ns``; True: reset the pose now."""
        prev = self._last
        agrees = False
        if prev is not None:
            dt = abs(t_ns - prev[0]) / 1e9
            agrees = (
                math.hypot(x - prev[1], y - prev[2]) <= AGREE_SPEED_M_S * dt + AGREE_M
                and abs(wrap_angle(theta - prev[3])) <= AGREE_TURN_RAD_S * dt + AGREE_RAD
            )
        self.count = self.count + 1 if agrees else 1
        self._last = (t_ns, x, y, theta)
        if self.needed > 0 and self.count >= self.needed:
            self.resets += 1
            self.accepted()
            return True
        return False
