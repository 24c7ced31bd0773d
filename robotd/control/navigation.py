"""Go-to-point navigation (Dikairono et al. 2020, section 2.4) and the motion limits it obeys.

The paper's navigation takes the goal (x_fR, y_fR, θ_fR) and the robot's pose and
outputs field-frame velocities (ẋ_f, ẏ_f, θ̇_f), which eq. 3-5 turn into wheel speeds
(:class:`robotd.kinematics.OmniDrive`). The paper gives only the inputs and outputs;
the law here is the usual one for an omni-directional base:

- translate straight at the goal (the base can move sideways, so heading and
  translation are independent) with speed ``min(v_max, k_p·d, sqrt(2·a_max·d))`` —
  the square-root term is the speed from which the robot can still stop at the goal
  with its acceleration limit;
- turn the shortest way to θ_goal with ``min(ω_max, k_θ·|e|, sqrt(2·α_max·|e|))``;
- then :class:`VelocityLimiter` bounds the change per step (acceleration, turn
  acceleration), so commands are smooth whatever their source.

Everything is synchronous and takes ``t_ns`` explicitly (no clock reads).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from robotd.angles import wrap_angle
from robotd.config.schema import ControlSection


@dataclass(frozen=True)
class FieldVelocity:
    """A velocity command in the field frame: ẋ_f, ẏ_f (m/s) and θ̇ (rad/s, CCW)."""

    vx: float = 0.0
    vy: float = 0.0
    omega: float = 0.0

    @property
    def speed(self) -> float:
        """Translational speed (m/s)."""
        return math.hypot(self.vx, self.vy)


STOP = FieldVelocity()


@dataclass(frozen=True)
class MotionLimits:
    """Limits on the commanded motion: speed (m/s), acceleration (m/s²), turn rate (rad/s),
    turn acceleration (rad/s²)."""

    max_speed_m_s: float
    max_accel_m_s2: float
    max_turn_rate_rad_s: float
    max_turn_accel_rad_s2: float

    @classmethod
    def from_config(cls, c: ControlSection) -> MotionLimits:
        """The limits of the ``[control]`` section."""
        return cls(
            c.max_speed_m_s, c.max_accel_m_s2, c.max_turn_rate_rad_s, c.max_turn_accel_rad_s2
        )


class VelocityLimiter:
    """Clamps speed and turn rate, and bounds their change per step by the acceleration limits.

    The first call after :meth:`reset` starts from rest (a stopped robot accelerates).
    """

    def __init__(self, limits: MotionLimits) -> None:
        self.limits = limits
        self._last = STOP
        self._t_ns: int | None = None

    def reset(self, t_ns: int | None = None) -> None:
        """Forget the previous output: the robot is (being) stopped."""
        self._last = STOP
        self._t_ns = t_ns

    def continue_from(self, t_ns: int, velocity: FieldVelocity) -> None:
        """Carry on from ``velocity`` at ``t_ns`` (another limiter was in charge until now)."""
        self._last = velocity
        self._t_ns = t_ns

    @property
    def last(self) -> FieldVelocity:
        """The previous output."""
        return self._last

    def limit(self, t_ns: int, want: FieldVelocity) -> FieldVelocity:
        """The command closest to ``want`` that respects every limit at ``t_ns``."""
        lim = self.limits
        vx, vy = want.vx, want.vy
        speed = math.hypot(vx, vy)
        if speed > lim.max_speed_m_s:
            vx, vy = vx * lim.max_speed_m_s / speed, vy * lim.max_speed_m_s / speed
        om = max(-lim.max_turn_rate_rad_s, min(lim.max_turn_rate_rad_s, want.omega))
        dt = 0.0 if self._t_ns is None else max(0.0, (t_ns - self._t_ns) / 1e9)
        last = self._last
        dvx, dvy = vx - last.vx, vy - last.vy
        dv = math.hypot(dvx, dvy)
        dv_max = lim.max_accel_m_s2 * dt
        if dv > dv_max:
            vx, vy = last.vx + dvx * dv_max / dv, last.vy + dvy * dv_max / dv
        dom_max = lim.max_turn_accel_rad_s2 * dt
        om = last.omega + max(-dom_max, min(dom_max, om - last.omega))
        self._last = FieldVelocity(vx, vy, om)
        self._t_ns = t_ns
        return self._last


@dataclass(frozen=True)
class Goal:
    """A go-to-point goal: position (m) and heading (rad) in the field frame."""

    x: float
    y: float
    theta: float


@dataclass(frozen=True)
class NavOutput:
    """One navigation step: the limited field velocity, whether the goal is reached, and
    the remaining distance (m) and heading error (rad, goal minus current, wrapped)."""

    velocity: FieldVelocity
    reached: bool
    distance_m: float
    heading_error_rad: float


class GoToPoint:
    """Drive to a :class:`Goal` from the fused pose (paper 2.4), within the motion limits.

    Args:
        limits: speed / acceleration / turn limits.
        position_gain_1_s: speed per metre of remaining distance (1/s).
        heading_gain_1_s: turn rate per radian of heading error (1/s).
        tolerance_m, tolerance_rad: the goal counts as reached inside both.
    """

    def __init__(
        self,
        limits: MotionLimits,
        *,
        position_gain_1_s: float,
        heading_gain_1_s: float,
        tolerance_m: float,
        tolerance_rad: float,
    ) -> None:
        if tolerance_m <= 0 or tolerance_rad <= 0:
            raise ValueError(
                f"goal tolerances must be > 0, got {tolerance_m} m, {tolerance_rad} rad"
            )
        self.limits = limits
        self.kp = position_gain_1_s
        self.kth = heading_gain_1_s
        self.tol_m = tolerance_m
        self.tol_rad = tolerance_rad
        self.limiter = VelocityLimiter(limits)
        self.goal: Goal | None = None

    @classmethod
    def from_config(cls, c: ControlSection) -> GoToPoint:
        """Gains, tolerances and limits from the ``[control]`` section."""
        return cls(
            MotionLimits.from_config(c),
            position_gain_1_s=c.position_gain_1_s,
            heading_gain_1_s=c.heading_gain_1_s,
            tolerance_m=c.goal_tolerance_m,
            tolerance_rad=math.radians(c.goal_tolerance_deg),
        )

    def set_goal(self, goal: Goal) -> None:
        """Head for ``goal`` from the current motion (no jump in the command)."""
        if not all(math.isfinite(v) for v in (goal.x, goal.y, goal.theta)):
            raise ValueError(f"goal must be finite, got {goal}")
        self.goal = goal

    def clear(self, t_ns: int | None = None) -> None:
        """Drop the goal and forget the previous command (the robot is stopped)."""
        self.goal = None
        self.limiter.reset(t_ns)

    def desired(self, x: float, y: float, theta: float) -> tuple[FieldVelocity, float, float]:
        """The unlimited-in-change command towards the goal from pose (x, y, θ), with d and e_θ."""
        if self.goal is None:
            return STOP, 0.0, 0.0
        lim = self.limits
        dx, dy = self.goal.x - x, self.goal.y - y
        d = math.hypot(dx, dy)
        e = wrap_angle(self.goal.theta - theta)
        speed = min(lim.max_speed_m_s, self.kp * d, math.sqrt(2.0 * lim.max_accel_m_s2 * d))
        turn = min(
            lim.max_turn_rate_rad_s,
            self.kth * abs(e),
            math.sqrt(2.0 * lim.max_turn_accel_rad_s2 * abs(e)),
        )
        vx, vy = (dx / d * speed, dy / d * speed) if d > 1e-9 else (0.0, 0.0)
        return FieldVelocity(vx, vy, math.copysign(turn, e)), d, e

    def update(self, t_ns: int, x: float, y: float, theta: float) -> NavOutput:
        """One control step at ``t_ns`` from the pose (m, m, rad)."""
        want, d, e = self.desired(x, y, theta)
        reached = self.goal is not None and d <= self.tol_m and abs(e) <= self.tol_rad
        if self.goal is None or reached:
            want = STOP
        return NavOutput(self.limiter.limit(t_ns, want), reached, d, e)
