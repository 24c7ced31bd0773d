"""SafetyGate: the last word on whether the wheels may turn, and how fast.

Motion is allowed only when every condition holds (otherwise the gate outputs zero
wheel speeds and names the first reason, in this order):

1. ``estop``: an emergency stop was raised and not yet cleared (latched: clearing it
   needs an explicit :meth:`SafetyGate.clear_estop` and then a new ``start``);
2. ``not_started``: ``start`` was not given (or ``stop`` was);
3. ``mcu_link``: the microcontroller link is down or silent for ``mcu_timeout_s``;
4. ``stale_sensor:<name>``: a required sensor (gyro, odometry) is older than
   ``sensor_timeout_s`` or never seen;
5. ``pose_lost``: the pose is older than ``pose_timeout_s``, never seen, or its
   position standard deviation exceeds ``max_pose_sigma_m``.

Velocity commands expire (:class:`VelocityCommand`). Wheel speeds from eq. 3-5 are
scaled down together when any one exceeds ``max_wheel_speed_rad_s``, which keeps the
direction of motion (clamping wheels one by one would not). Synchronous, takes
``t_ns`` explicitly, and keeps a transition history for tests and health.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from robotd.config.schema import Config
from robotd.control.navigation import FieldVelocity
from robotd.kinematics import OmniDrive

FloatArray = npt.NDArray[np.float64]

REQUIRED_SENSORS = ("gyro", "odometry")


GATE_HISTORY_MAX = 1000  # transitions kept for tests and health


@dataclass(frozen=True)
class VelocityCommand:
    """A field-frame velocity command received at ``t_ns`` that lapses after ``timeout_s``."""

    velocity: FieldVelocity
    t_ns: int
    timeout_s: float

    def active(self, t_ns: int) -> bool:
        """True while the command has not expired at ``t_ns``."""
        return 0 <= t_ns - self.t_ns <= self.timeout_s * 1e9


@dataclass(frozen=True)
class GateOutput:
    """Wheel angular speeds to send (rad/s), and why they are zero if they are."""

    wheel_rad_s: FloatArray
    moving: bool
    reason: str | None
    clamped: bool = False


class SafetyGate:
    """See the module docstring.

    Args:
        drive: the eq. 3-5 wheel model.
        max_wheel_speed_rad_s: per-wheel limit (rad/s).
        pose_timeout_s, max_pose_sigma_m: when the pose counts as lost.
        sensor_timeout_s: maximum age of each required sensor.
        mcu_timeout_s: maximum silence of the MCU link.
        required_sensors: names fed through :meth:`sensor_seen` that must be fresh.
    """

    def __init__(
        self,
        drive: OmniDrive,
        *,
        max_wheel_speed_rad_s: float,
        pose_timeout_s: float,
        max_pose_sigma_m: float,
        sensor_timeout_s: float,
        mcu_timeout_s: float,
        required_sensors: tuple[str, ...] = REQUIRED_SENSORS,
    ) -> None:
        if max_wheel_speed_rad_s <= 0:
            raise ValueError(f"max_wheel_speed_rad_s must be > 0, got {max_wheel_speed_rad_s}")
        self.drive = drive
        self.max_wheel = float(max_wheel_speed_rad_s)
        self.pose_timeout_ns = int(pose_timeout_s * 1e9)
        self.max_pose_sigma_m = max_pose_sigma_m
        self.sensor_timeout_ns = int(sensor_timeout_s * 1e9)
        self.mcu_timeout_ns = int(mcu_timeout_s * 1e9)
        self.required = tuple(required_sensors)
        self.started = False
        self.estop_reason: str | None = None
        self._mcu_up = False
        self._mcu_t_ns: int | None = None
        self._sensors: dict[str, int] = {}
        self._pose_t_ns: int | None = None
        self._pose_sigma_m = math.inf
        self._last_reason: str | None = "not_started"
        # Bounded: a gate that flaps for hours must not grow memory (the soak saw 3 a match).
        self.history: deque[tuple[int, str]] = deque(maxlen=GATE_HISTORY_MAX)

    @classmethod
    def from_config(cls, cfg: Config, drive: OmniDrive | None = None) -> SafetyGate:
        """A gate with the ``[control]`` timeouts and the ``[drive]`` wheel limit."""
        d, c = cfg.drive, cfg.control
        if drive is None:
            drive = OmniDrive(d.alpha_deg, l=d.center_to_wheel_m, r=d.wheel_radius_m)
        return cls(
            drive,
            max_wheel_speed_rad_s=d.max_wheel_speed_rad_s,
            pose_timeout_s=c.pose_timeout_s,
            max_pose_sigma_m=c.max_pose_sigma_m,
            sensor_timeout_s=c.sensor_timeout_s,
            mcu_timeout_s=c.mcu_timeout_s,
        )

    # ------------------------------------------------------------- commands and liveness

    def start(self, t_ns: int) -> None:
        """Allow motion (refused while an e-stop is latched: clear it first).

        Raises:
            RuntimeError: while the e-stop is latched.
        """
        if self.estop_reason is not None:
            raise RuntimeError(f"e-stop latched ({self.estop_reason}); clear_estop() before start")
        self.started = True
        self.history.append((t_ns, "start"))

    def stop(self, t_ns: int) -> None:
        """Forbid motion until the next ``start``."""
        self.started = False
        self.history.append((t_ns, "stop"))

    def estop(self, t_ns: int, reason: str = "estop") -> None:
        """Emergency stop: zero wheels now, latched until :meth:`clear_estop` and ``start``."""
        self.estop_reason = reason or "estop"
        self.started = False
        self.history.append((t_ns, f"estop:{self.estop_reason}"))

    def clear_estop(self, t_ns: int) -> None:
        """Release the e-stop latch (motion still needs ``start``)."""
        self.estop_reason = None
        self.history.append((t_ns, "clear_estop"))

    def sensor_seen(self, name: str, t_ns: int) -> None:
        """A fresh sample of sensor ``name`` at ``t_ns``."""
        self._sensors[name] = t_ns

    def pose_seen(self, t_ns: int, sigma_m: float) -> None:
        """A fresh pose at ``t_ns`` whose largest position std is ``sigma_m`` (m)."""
        self._pose_t_ns = t_ns
        self._pose_sigma_m = sigma_m

    def mcu_seen(self, t_ns: int) -> None:
        """A message from the MCU at ``t_ns`` (the link is up)."""
        self._mcu_up = True
        self._mcu_t_ns = t_ns

    def mcu_lost(self, t_ns: int) -> None:
        """The MCU link reported itself down (disconnect, handshake failure)."""
        self._mcu_up = False
        self.history.append((t_ns, "mcu_lost"))

    # ------------------------------------------------------------- decisions

    def check(self, t_ns: int) -> str | None:
        """The reason motion is not allowed at ``t_ns``, or None when it is."""
        if self.estop_reason is not None:
            return "estop"
        if not self.started:
            return "not_started"
        if (
            not self._mcu_up
            or self._mcu_t_ns is None
            or t_ns - self._mcu_t_ns > self.mcu_timeout_ns
        ):
            return "mcu_link"
        for name in self.required:
            seen = self._sensors.get(name)
            if seen is None or t_ns - seen > self.sensor_timeout_ns:
                return f"stale_sensor:{name}"
        if (
            self._pose_t_ns is None
            or t_ns - self._pose_t_ns > self.pose_timeout_ns
            or not self._pose_sigma_m <= self.max_pose_sigma_m
        ):
            return "pose_lost"
        return None

    def clamp(self, wheel_rad_s: FloatArray) -> tuple[FloatArray, bool]:
        """Scale all wheels down together so none exceeds the limit; (wheels, clamped)."""
        w = np.asarray(wheel_rad_s, dtype=np.float64)
        if not np.all(np.isfinite(w)):
            return np.zeros_like(w), True
        peak = float(np.max(np.abs(w))) if w.size else 0.0
        if peak > self.max_wheel:
            return w * (self.max_wheel / peak), True
        return w, False

    def apply(self, t_ns: int, velocity: FieldVelocity, theta: float) -> GateOutput:
        """Wheel speeds for a field velocity at heading θ (rad), or zeros with the reason."""
        reason = self.check(t_ns)
        if reason != self._last_reason:
            self.history.append((t_ns, f"gate:{reason or 'open'}"))
            self._last_reason = reason
        zeros = np.zeros(self.drive.n_wheels)
        if reason is not None:
            return GateOutput(zeros, False, reason)
        wheels, clamped = self.clamp(
            self.drive.wheel_speeds(velocity.vx, velocity.vy, velocity.omega, theta)
        )
        return GateOutput(wheels, bool(np.any(wheels != 0.0)), None, clamped)
