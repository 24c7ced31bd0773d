"""The simulated world: our robot as a rigid body on its four omni wheels, other robots, a ball.

What moves the robot is the four *actual* wheel angular speeds (rad/s; in the daemon
they come from the simulated MCU's motor model). The body follows the rigid-body motion
that best fits them (the least-squares inverse of eq. 3-5, robotd.kinematics), less wheel
slip:

- a systematic loss: the body moves ``sim.slip_frac`` slower than the wheels say (rollers
  creep, the carpet gives), more when turning (``2 * slip_frac``);
- traction: the body's acceleration (field frame: the force the tyres pass on) is limited
  to ``sim.traction_accel_m_s2`` — command a harder change and the wheels spin, the body
  lags. Spinning while driving straight needs none (the momentum is kept, turned into the
  new robot frame each step);
- random slip: white noise on the body velocity, ``sim.slip_noise`` of the speed.

Odometry from the wheel speeds therefore drifts from the truth the way a real robot's does.
Other robots drive match-like random trajectories (robotd.sim.trajectories) and are
obstacles to our robot (it is stopped at contact, as by a push); the ball rolls with
friction, bounces off the carpet's edges and is pushed by whatever robot touches it. The
lighting drifts slowly. Not simulated: wheel dynamics (the MCU owns the motor model),
collisions between other robots, the ball's spin and height.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from robotd.angles import wrap_angle
from robotd.config import Config
from robotd.field import Grid, field_preset
from robotd.kinematics import OmniDrive, field_to_robot_matrix
from robotd.sim.omni_paint import Lighting
from robotd.sim.trajectories import Trajectory, match_random

BALL_FRICTION_M_S2 = 0.4  # rolling deceleration on carpet
BALL_RESTITUTION = 0.5  # speed kept when bouncing off the carpet's edge
KICK_M_S = 0.3  # a touching robot pushes the ball away at least this fast
BALL_RADIUS_M = 0.11


@dataclass
class Opponent:
    """Another robot: a trajectory, started at ``t0_s`` of world time, and its radius."""

    trajectory: Trajectory
    radius_m: float
    t0_s: float = 0.0

    def pose_at(self, t_s: float) -> tuple[float, float, float]:
        """Its pose; after its trajectory ends it stands at the end."""
        return self.trajectory.pose_at(t_s - self.t0_s)


class World:
    """Rigid-body robot, opponents, ball and lighting; see the module docstring.

    Args:
        cfg: drive geometry (``[drive]``), field, and ``[sim]`` (opponents, slip, radius).
        seed: seeds the opponents' paths, slip noise, the ball and the lighting drift.
        start: initial pose (x, y, θ); default the centre of the grid facing +y_f.
    """

    def __init__(
        self, cfg: Config, seed: int, *, start: tuple[float, float, float] | None = None
    ) -> None:
        self.cfg = cfg
        d = cfg.drive
        self.drive = OmniDrive(d.alpha_deg, d.center_to_wheel_m, d.wheel_radius_m)
        self.field = field_preset(cfg.field.preset)
        self.grid = Grid()
        self.seed = int(seed)
        self._rng = np.random.default_rng([self.seed, 0x301D])
        x0, y0 = self.grid.width_m / 2, self.grid.height_m / 2
        self._x, self._y, self._theta = start if start is not None else (x0, y0, math.pi / 2)
        self._v_robot = np.zeros(3)  # (ẋ_r, ẏ_r, θ̇): the body's actual robot-frame velocity
        self.t_s = 0.0
        self.radius_m = cfg.sim.robot_radius_m
        self.opponents = [
            Opponent(
                match_random(self.seed * 1000 + i + 1, 600.0, max_speed_m_s=1.5), self.radius_m
            )
            for i in range(cfg.sim.opponents)
        ]
        self._ball = np.array([x0 + 0.8, y0 + 1.2])
        self._ball_v = np.zeros(2)
        self.scene_variant = 1 + self.seed % cfg.sim.scene_variants
        self.lighting = Lighting()
        self.contacts = 0  # times our robot ran into an opponent or the carpet's edge
        # Field-frame velocity (m/s) of the last step from the body's actual displacement,
        # pushes and stops at contact included: what an accelerometer's integral follows.
        self._moved = np.zeros(2)

    # --- state --------------------------------------------------------------------------

    @property
    def pose(self) -> tuple[float, float, float]:
        """(x, y, θ) of our robot: m, m, rad in frame F."""
        return (self._x, self._y, self._theta)

    @property
    def velocity(self) -> tuple[float, float, float]:
        """Actual field-frame velocity (vx_f, vy_f, ω): m/s, m/s, rad/s."""
        vx, vy, om = field_to_robot_matrix(self._theta).T @ self._v_robot
        return (float(vx), float(vy), float(om))

    @property
    def moved_velocity(self) -> tuple[float, float]:
        """Field-frame velocity (m/s) over the last step from the displacement, contacts included.

        :attr:`velocity` is the body's own velocity state, set to zero at a contact; this is
        how the body actually moved (pushed along by another robot, stopped by the edge),
        whose changes an accelerometer senses. Zero after :meth:`kidnap`.
        """
        return (float(self._moved[0]), float(self._moved[1]))

    @property
    def obstacles(self) -> list[tuple[float, float, float]]:
        """Other robots now, as (x, y, radius_m)."""
        out = []
        for o in self.opponents:
            ox, oy, _ = o.pose_at(self.t_s)
            out.append((float(ox), float(oy), o.radius_m))
        return out

    @property
    def ball(self) -> tuple[float, float]:
        """The ball's centre (x, y), m."""
        return (float(self._ball[0]), float(self._ball[1]))

    def kidnap(self, x: float, y: float, theta: float) -> None:
        """Pick the robot up and put it down at (x, y, θ), at rest."""
        self._x, self._y, self._theta = float(x), float(y), wrap_angle(float(theta))
        self._v_robot[:] = 0.0
        self._moved[:] = 0.0

    def place_ball(self, x: float, y: float, vx: float = 0.0, vy: float = 0.0) -> None:
        """Put the ball at (x, y) m rolling at (vx, vy) m/s."""
        self._ball[:] = (x, y)
        self._ball_v[:] = (vx, vy)

    # --- dynamics -----------------------------------------------------------------------

    def step(self, dt_s: float, wheel_rad_s: npt.ArrayLike) -> None:
        """Advance ``dt_s`` seconds with the wheels turning at ``wheel_rad_s`` (4 values, rad/s).

        Raises ValueError for a negative step or the wrong number of wheel speeds.
        """
        if not dt_s >= 0:
            raise ValueError(f"World.step needs dt_s >= 0, got {dt_s}")
        sim = self.cfg.sim
        wheels = np.asarray(wheel_rad_s, dtype=np.float64).reshape(-1)
        target = self.drive.body_velocity_robot(wheels)  # what the wheels say, robot frame
        target[:2] *= 1.0 - sim.slip_frac
        target[2] *= 1.0 - 2.0 * sim.slip_frac
        # Traction: acceleration beyond what the tyres hold is lost to wheel spin.
        max_dv = sim.traction_accel_m_s2 * dt_s
        dv = target[:2] - self._v_robot[:2]
        norm = float(np.hypot(*dv))
        if norm > max_dv:
            dv *= max_dv / norm
        max_dw = sim.traction_accel_m_s2 / max(self.drive.l, 1e-3) * dt_s
        dw = float(np.clip(target[2] - self._v_robot[2], -max_dw, max_dw))
        self._v_robot[:2] += dv
        self._v_robot[2] += dw
        if sim.slip_noise > 0 and dt_s > 0:
            speed = float(np.hypot(*self._v_robot[:2]))
            self._v_robot[:2] += self._rng.normal(0.0, sim.slip_noise * speed, 2)
            self._v_robot[2] += self._rng.normal(0.0, sim.slip_noise * abs(self._v_robot[2]))
        x_before, y_before = self._x, self._y
        # Integrate at the mid-step heading (exact enough at control rates).
        mid = self._theta + 0.5 * self._v_robot[2] * dt_s
        vx, vy, om = field_to_robot_matrix(mid).T @ self._v_robot
        self._x += float(vx) * dt_s
        self._y += float(vy) * dt_s
        theta_before = self._theta
        self._theta = wrap_angle(self._theta + float(om) * dt_s)
        # The body turned, its momentum did not: with no force the field-frame velocity
        # stays, so its robot-frame form turns the other way. (Without this the velocity
        # would turn with the body for free, and a robot spinning while it drives straight
        # would need ω·|v| of traction just to keep its course: a skid that is not real.)
        self._v_robot = (
            field_to_robot_matrix(self._theta)
            @ field_to_robot_matrix(theta_before).T
            @ self._v_robot
        )
        self.t_s += dt_s
        self._collide()
        if dt_s > 0:
            self._moved[:] = ((self._x - x_before) / dt_s, (self._y - y_before) / dt_s)
        self._step_ball(dt_s)
        self._drift_lighting(dt_s)

    def _collide(self) -> None:
        """Keep our robot on the carpet and out of the opponents (stopped, as by a push)."""
        x0, y0, x1, y1 = self.field.carpet
        r = self.radius_m
        cx = min(max(self._x, x0 + r), x1 - r)
        cy = min(max(self._y, y0 + r), y1 - r)
        hit = (cx, cy) != (self._x, self._y)
        self._x, self._y = cx, cy
        for ox, oy, orad in self.obstacles:
            dx, dy = self._x - ox, self._y - oy
            dist = math.hypot(dx, dy)
            if 1e-9 < dist < r + orad:
                push = (r + orad - dist) / dist
                self._x += dx * push
                self._y += dy * push
                hit = True
        if hit:
            self._v_robot[:2] = 0.0
            self.contacts += 1

    def _step_ball(self, dt_s: float) -> None:
        speed = float(np.hypot(*self._ball_v))
        if speed > 0:
            slower = max(speed - BALL_FRICTION_M_S2 * dt_s, 0.0)
            self._ball_v *= slower / speed
        self._ball += self._ball_v * dt_s
        x0, y0, x1, y1 = self.field.carpet
        for axis, lo, hi in ((0, x0, x1), (1, y0, y1)):
            if not lo + BALL_RADIUS_M <= self._ball[axis] <= hi - BALL_RADIUS_M:
                self._ball[axis] = min(
                    max(self._ball[axis], lo + BALL_RADIUS_M), hi - BALL_RADIUS_M
                )
                self._ball_v[axis] *= -BALL_RESTITUTION
        robots = [(self._x, self._y, self.radius_m, self.velocity[:2])]
        for o in self.opponents:
            ox, oy, _ = o.pose_at(self.t_s)
            vx, vy, _ = o.trajectory.velocity_at(self.t_s - o.t0_s)
            robots.append((ox, oy, o.radius_m, (vx, vy)))
        for rx, ry, rr, (vx, vy) in robots:
            off = self._ball - (rx, ry)
            dist = float(np.hypot(*off))
            if 1e-9 < dist < rr + BALL_RADIUS_M:
                normal = off / dist
                self._ball = np.array([rx, ry]) + normal * (rr + BALL_RADIUS_M)
                along = max(float(np.dot((vx, vy), normal)), 0.0)
                self._ball_v = normal * max(2.0 * along, KICK_M_S)

    def _drift_lighting(self, dt_s: float) -> None:
        """Clouds and dimmers: exposure and white balance wander slowly (about a minute)."""
        if dt_s <= 0:
            return
        k = min(dt_s / 60.0, 1.0)
        noise = self._rng.normal(0.0, math.sqrt(k) * 0.08, 4)
        li = self.lighting
        # Scalar clamps, not np.clip: this runs at every physics step (250 Hz in the
        # daemon's simulated robot), where np.clip's overhead was a third of the step.
        self.lighting = Lighting(
            gain=_clamp(li.gain + float(noise[0]) - k * (li.gain - 1.0), 0.6, 1.4),
            gamma=li.gamma,
            white_balance=tuple(
                _clamp(w + float(n) - k * (w - 1.0), 0.85, 1.15)
                for w, n in zip(li.white_balance, noise[1:], strict=True)
            ),  # type: ignore[arg-type]
            black=li.black,
            blur_sigma=li.blur_sigma,
            noise_level=li.noise_level,
        )


def _clamp(value: float, lo: float, hi: float) -> float:
    """``value`` limited to [lo, hi]."""
    return min(max(value, lo), hi)
