"""What :class:`robotd.fusion.ekf.PoseEkf` is fed: one frozen dataclass per kind of input.

Every input carries its capture time ``t_ns`` (an int of ``time.monotonic_ns()``); the
filter applies it at that time, late ones by history + replay (robotd.fusion.history).
``stats_key`` is the name :class:`robotd.fusion.types.FusionStats` counts it under: the
fixes' ``source``, a fixed name for the others.

Frames as in robotd.field and robotd.kinematics: the field frame F (x_f, y_f in m, θ
CCW from +x_f) and the robot frame R (x_r to the robot's right, y_r forward). The
public ``update_*`` methods of the filter check and convert their arguments and build
these; the engine dispatches on the class (robotd.fusion.engine).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, TypeAlias

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class AccelSample:
    """A planar accelerometer reading in the robot frame, m/s², as read (the filter
    removes the zero it learned, robotd.fusion.accel_zero); ``saturated``: at the rail
    of the sensor's range (a collision whose size it could not measure)."""

    ax_m_s2: float
    ay_m_s2: float
    saturated: bool


@dataclass(frozen=True, slots=True)
class GyroSample:
    """A gyro sample: the turn rate dθ/dt (rad/s, CCW positive, bias included).

    ``heading_rad``: the heading estimator's integrated θ_f (eq. 7; rad, field frame)
    of the same instant, used only at start-up and to follow the heading-offset button;
    ``accel``: the accelerometer sample of the same instant (the velocity input and
    the bump and slip cue, robotd.fusion.slip), None without one.
    """

    stats_key: ClassVar[str] = "gyro"

    t_ns: int
    rate_rad_s: float
    heading_rad: float | None = None
    accel: AccelSample | None = None


@dataclass(frozen=True, slots=True)
class OdometrySample:
    """Wheel odometry as a body velocity: ``u_m_s`` along x_r, ``v_m_s`` along y_r (m/s)
    and the turn rate ``omega_rad_s`` (rad/s, CCW), from the wheels' speeds through the
    least-squares inverse of eq. 4-5; ``slip_m_s``: the wheels' disagreement with a
    rigid motion (m/s), which widens the sample's noise."""

    stats_key: ClassVar[str] = "odometry"

    t_ns: int
    u_m_s: float
    v_m_s: float
    omega_rad_s: float
    slip_m_s: float = 0.0


@dataclass(frozen=True, slots=True)
class FieldOdometrySample:
    """Wheel odometry as a field-frame velocity ``vx_m_s``, ``vy_m_s`` (ẋ_f, ẏ_f, m/s)
    and the turn rate ``omega_rad_s`` (rad/s, CCW); the filter turns the velocity into
    the robot frame with its own heading at ``t_ns`` (eq. 3)."""

    stats_key: ClassVar[str] = "odometry"

    t_ns: int
    vx_m_s: float
    vy_m_s: float
    omega_rad_s: float


@dataclass(frozen=True, slots=True)
class PositionFix:
    """A position ``xy`` (m, field frame, shape (2,)) with its covariance ``cov`` (m²,
    (2, 2), symmetric): a CNN fix (source ``"cnn"``, the local mode of the class
    probabilities, robotd.fusion.vision) or any other cell-level position source."""

    t_ns: int
    xy: FloatArray
    cov: FloatArray
    source: str = "cnn"

    @property
    def stats_key(self) -> str:
        """The source."""
        return self.source


@dataclass(frozen=True, slots=True)
class LineFix:
    """A position from the field lines near the filter's prior (robotd.vision.linefit):
    ``xy`` (m, field frame, (2,)) with the fit's covariance ``cov`` (m², (2, 2),
    symmetric: large along a line, centimetres across it)."""

    t_ns: int
    xy: FloatArray
    cov: FloatArray
    source: str = "line_fix"

    @property
    def stats_key(self) -> str:
        """The source."""
        return self.source


@dataclass(frozen=True, slots=True)
class HeadingModFix:
    """A heading known up to a multiple of ``period_rad``: ``theta_rad`` (rad, field
    frame) with std ``sigma_rad``, e.g. θ mod 90° from the line compass
    (robotd.vision.compass). All finite, ``sigma_rad`` and ``period_rad`` > 0."""

    t_ns: int
    theta_rad: float
    sigma_rad: float
    period_rad: float
    source: str = "lines"

    @property
    def stats_key(self) -> str:
        """The source."""
        return self.source


@dataclass(frozen=True, slots=True)
class PoseFix:
    """A pose fix (markers): ``x_m``, ``y_m`` (m) and ``theta_rad`` (rad, wrapped), field
    frame, with the 3x3 covariance ``cov`` of (x, y, yaw) (m², m·rad, rad², symmetric)."""

    t_ns: int
    x_m: float
    y_m: float
    theta_rad: float
    cov: FloatArray
    source: str = "markers"

    @property
    def stats_key(self) -> str:
        """The source."""
        return self.source


@dataclass(frozen=True, slots=True)
class SetPose:
    """Force the pose: ``x_m``, ``y_m`` (m) and ``theta_rad`` (rad, wrapped), field frame
    (the robot placed on a known spot)."""

    stats_key: ClassVar[str] = "set_pose"

    t_ns: int
    x_m: float
    y_m: float
    theta_rad: float


@dataclass(frozen=True, slots=True)
class SetHeading:
    """Force the heading ``theta_rad`` (rad, field frame, wrapped) and keep the position:
    the paper's button (robot placed along +y_f: θ = π/2)."""

    stats_key: ClassVar[str] = "set_heading"

    t_ns: int
    theta_rad: float


@dataclass(frozen=True, slots=True)
class SkidStart:
    """A skid the traction check found (robotd.fusion.traction), back-dated to the start
    of its window: a slip episode from ``t_ns`` on."""

    stats_key: ClassVar[str] = "traction"

    t_ns: int


Measurement: TypeAlias = (
    GyroSample | OdometrySample | FieldOdometrySample | PositionFix | LineFix | HeadingModFix
    | PoseFix | SetPose | SetHeading | SkidStart
)  # fmt: skip
