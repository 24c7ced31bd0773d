"""PoseEkf: filterpy's ExtendedKalmanFilter over odometry, gyro and vision.

State and frames are in :mod:`robotd.fusion.model` (x, y, θ, body velocity u, v, gyro
bias, odometry scales c_v, c_w); each input becomes a measurement
(:mod:`robotd.fusion.measurements`), which the machinery of :mod:`robotd.fusion.engine`
(prediction, history + replay, snapshots) hands to the update for its kind. Sources:

- gyro: the heading integrates the latest sample minus the bias (an input, not a
  measurement); eq. 7's integrated heading only initialises the filter or re-references
  it when the heading button changes θ_o;
- wheel odometry -> body velocity through the least-squares inverse of eq. 4-5
  (:meth:`PoseEkf.update_wheels`), or field-frame velocity turned into the body frame
  with eq. 3 (:meth:`PoseEkf.update_odometry`); it measures c_v·(u, v) and, against the
  gyro, c_w·(g − bias), which calibrates the scales and the bias; wheels that stand
  still give zero-velocity updates. Position process noise grows with distance driven;
- CNN fixes: the local mode of the class probabilities with its local covariance
  (:meth:`PoseEkf.update_cnn`, :mod:`robotd.fusion.vision`) or any position with its
  covariance (:meth:`PoseEkf.update_position`): floored, inflated per axis for errors
  that repeat while the robot stays in one row or column, Mahalanobis-gated against
  wrong cells, and kept off the heading (Schmidt-style damped gain);
- marker poses (x, y, yaw) with their covariance, gated, the yaw wrapped;
- ``set_pose`` and ``set_heading``.

Every input carries its capture time; late inputs are applied at that time by history +
replay. Persistent, self-consistent vision disagreement re-initialises the position (a
kidnapping) or widens it (a push), :mod:`robotd.fusion.kidnap`. The accelerometer, slip
episodes and the field-line compass: docs/FUSION.md. Synchronous and deterministic: the
class never reads a clock.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from robotd.angles import wrap_angle
from robotd.config.schema import Config
from robotd.fusion.engine import EkfEngine
from robotd.fusion.measurements import (
    AccelSample,
    FieldOdometrySample,
    GyroSample,
    HeadingModFix,
    LineFix,
    OdometrySample,
    PoseFix,
    PositionFix,
    SetHeading,
    SetPose,
)
from robotd.fusion.types import FloatArray
from robotd.fusion.vision import open_at_grid_edge
from robotd.kinematics import OmniDrive


class PoseEkf(EkfEngine):
    """Pose filter; see the module docstring. All ``t_ns`` are ``time.monotonic_ns()`` ints.

    Args:
        params: the ``[fusion]`` config section.
        drive: wheel geometry, for :meth:`update_wheels`.
        gyro_range_dps: the gyro's full-scale range; samples at the rail are refused.
        x0, y0, theta0: initial pose (m, m, rad), uncertain by ``init_sigma_*``.

    :meth:`predict_to`, :meth:`estimate` and the properties come from the engine.
    """

    @classmethod
    def from_config(cls, cfg: Config) -> PoseEkf:
        """A filter for ``cfg.fusion`` with the wheel geometry of ``cfg.drive``."""
        d = cfg.drive
        drive = OmniDrive(d.alpha_deg, l=d.center_to_wheel_m, r=d.wheel_radius_m)
        return cls(cfg.fusion, drive, gyro_range_dps=cfg.imu.gyro_range_dps)

    # ---------------------------------------------------------------- public inputs

    def update_odometry(self, t_ns: int, vx_f: float, vy_f: float, omega: float) -> bool:
        """Wheel odometry as field-frame velocity (m/s, m/s, rad/s) measured at ``t_ns``.

        The velocity is turned back into the body frame (eq. 3) with the filter's own
        heading at ``t_ns``. Returns True when applied (False if older than the history).
        """
        return self._add_odometry(
            FieldOdometrySample(int(t_ns), float(vx_f), float(vy_f), float(omega))
        )

    def update_wheels(self, t_ns: int, wheel_rad_s: FloatArray) -> bool:
        """Wheel angular speeds (rad/s, one per wheel) measured at ``t_ns``.

        Uses the least-squares inverse of eq. 4-5; the wheels' disagreement with a rigid
        motion (a slip cue) widens the measurement noise. Raises ValueError for a wrong
        number of wheels.
        """
        w = np.asarray(wheel_rad_s, dtype=np.float64).reshape(-1)
        body = self.drive.body_velocity_robot(w)
        slip = self.drive.residual(w) * float(np.mean(self.drive.r))
        return self._add_odometry(
            OdometrySample(int(t_ns), float(body[0]), float(body[1]), float(body[2]), slip)
        )

    def update_gyro(
        self, t_ns: int, rate_rad_s: float, heading_rad: float | None = None, accel: Any = None
    ) -> bool:
        """A gyro sample: turn rate dθ/dt (rad/s, CCW positive, bias included) at ``t_ns``.

        ``heading_rad`` (eq. 7's θ_f from the heading estimator) is the same gyro
        integrated, so between button presses it carries no information the rate does
        not; it is used (a) while the filter's own heading is less certain than
        ``gyro_heading_sigma_deg`` (start-up), and (b) when it jumps against the filter by
        more than ``gyro_heading_jump_deg`` between two samples — the heading-offset
        button (θ_o changed): the filter's heading is then re-referenced to it.
        ``accel``: the accelerometer sample of the same instant in the robot frame (an
        object with ``ax``, ``ay`` in m/s² and ``saturated``, e.g.
        :class:`robotd.sensors.imu.accel.PlanarAccel`), the velocity input and the bump
        and slip cue of :mod:`robotd.fusion.slip`. Returns True when applied (False for a
        gated garbage rate or a too-old sample).
        """
        h = None if heading_rad is None else float(heading_rad)
        a = None
        if (
            accel is not None and self.params.accel_input
            and math.isfinite(accel.ax) and math.isfinite(accel.ay)
        ):  # fmt: skip
            a = AccelSample(float(accel.ax), float(accel.ay), bool(accel.saturated))
        return self._add(GyroSample(int(t_ns), float(rate_rad_s), h, a))

    def update_position(self, t_ns: int, xy: Any, cov2: Any, source: str = "cnn") -> bool:
        """A vision position fix (m, field frame) with its 2x2 covariance (m²), captured at ``t_ns``.

        Returns True when accepted, False when the Mahalanobis gate refused it (or it is
        older than the history). Raises ValueError for a malformed ``xy``/``cov2``.
        """
        z, r = _position_input(xy, cov2, "position fix")
        return self._add(PositionFix(int(t_ns), z, r, source))

    def update_line_position(
        self, t_ns: int, xy: Any, cov2: Any, source: str = "line_fix"
    ) -> bool:  # fmt: skip
        """A position from the field lines near the prior (:mod:`robotd.vision.linefit`):
        field-frame xy (m) with its 2x2 covariance (m²), for a frame captured at ``t_ns``.

        Unlike a CNN fix it is precise (centimetres across the lines seen) but only local:
        while the filter's position std exceeds ``line_fit_max_prior_m`` (the fit started
        from a prior that far off may have locked on the wrong line) it is taken only
        within ``line_fit_cnn_agree_m`` of a CNN fix captured within 0.2 s (feed the CNN
        fix of a frame first); it is refused while the last ``line_fit_disputed_after``
        CNN fixes all disagreed with the filter; within ``line_fit_gate_m`` of the filter
        it passes the gate, further out ``gate_chi2`` decides. While slipping it corrects
        the velocity too, which is what it is for: a shove the accelerometer clipped leaves
        a velocity error that the 0.75 m cells see only when the cell changes. With grip
        the wheels carry the velocity and the fix leaves it alone.
        Returns True when accepted. Raises ValueError for a malformed ``xy``/``cov2``.
        """
        z, r = _position_input(xy, cov2, "line fix")
        return self._add(LineFix(int(t_ns), z, r, source))

    def update_cnn(self, t_ns: int, probs: Any, source: str = "cnn") -> bool:
        """A CNN result (class probabilities over the grid) for a frame captured at ``t_ns``.

        Fuses the local mode with its local covariance (:mod:`robotd.fusion.vision`);
        a result whose 3 x 3 neighbourhood holds less than ``vision_min_p_local`` of the
        probability is not used (counted as rejected). Nor is one for a frame taken while
        the filter puts the robot more than ``vision_off_grid_m`` outside the 108-cell
        grid: the network can only name a cell, so off the grid (on the carpet round the
        field) every answer is wrong, and often the same wrong answer for seconds.
        Returns True when accepted.
        """
        fix = self._fixer(probs)
        if fix.p_local < self.params.vision_min_p_local:
            self.stats.count(source, False)
            self.stats.unsure += 1
            return False
        e = self.estimate(t_ns) if self._t_ns is not None else None
        g, margin = self._fixer.grid, self.params.vision_off_grid_m
        if e is not None and not (
            -margin <= e.x <= g.width_m + margin and -margin <= e.y <= g.height_m + margin
        ):
            self.stats.count(source, False)
            self.stats.off_grid += 1
            return False
        if e is not None and self.params.vision_open_edges:
            edged = open_at_grid_edge(fix, g, (e.x, e.y))
            if edged is not fix:
                self.stats.edge_opened += 1
                fix = edged
        return self.update_position(t_ns, fix.xy, fix.cov, source)

    def update_heading_mod(
        self, t_ns: int, theta: float, sigma_rad: float, period_rad: float = math.pi / 2,
        source: str = "lines",
    ) -> bool:  # fmt: skip
        """A heading known up to a multiple of ``period_rad`` (rad), std ``sigma_rad``, at ``t_ns``.

        The line compass (:mod:`robotd.vision.compass`) gives θ mod 90°; the candidate
        nearest the filter's own heading at ``t_ns`` is the measurement. Refused while the
        filter's heading std exceeds ``line_heading_max_prior_deg`` (the candidates would
        be ambiguous) and by the ``gate_chi2_heading`` gate. Returns True when accepted.
        Raises ValueError for a non-finite input or a period or std that is not > 0.
        """
        vals = (float(theta), float(sigma_rad), float(period_rad))
        if not (all(math.isfinite(v) for v in vals) and vals[1] > 0 and vals[2] > 0):
            raise ValueError(
                f"heading fix needs finite theta and sigma_rad, period_rad > 0; got {vals!r}"
            )
        return self._add(HeadingModFix(int(t_ns), *vals, source))

    def update_pose(
        self, t_ns: int, x: float, y: float, theta: float, cov3: Any, source: str = "markers"
    ) -> bool:
        """A pose fix (m, m, rad) with its 3x3 covariance (x, y, yaw), captured at ``t_ns``.

        Returns True when accepted (gated with ``gate_chi2_pose``). Raises ValueError for a
        malformed covariance.
        """
        r = np.asarray(cov3, dtype=np.float64)
        z = np.array([x, y, wrap_angle(theta)], dtype=np.float64)
        if r.shape != (3, 3) or not (np.all(np.isfinite(r)) and np.all(np.isfinite(z))):
            raise ValueError(f"pose fix needs finite x, y, theta and cov3 (3, 3); got {cov3!r}")
        fix = PoseFix(int(t_ns), float(z[0]), float(z[1]), float(z[2]), 0.5 * (r + r.T), source)
        return self._add(fix)

    def set_pose(self, t_ns: int, x: float, y: float, theta: float) -> bool:
        """Force the pose (m, m, rad) at ``t_ns``, e.g. the robot placed on a known spot."""
        return self._add(SetPose(int(t_ns), float(x), float(y), wrap_angle(theta)))

    def set_heading(self, t_ns: int, theta: float) -> bool:
        """Force the heading (rad) at ``t_ns`` and keep the position: the paper's button
        (robot placed along +y_f: θ = π/2)."""
        return self._add(SetHeading(int(t_ns), wrap_angle(theta)))


def _position_input(xy: Any, cov2: Any, what: str) -> tuple[FloatArray, FloatArray]:
    """``xy`` and ``cov2`` as a finite (2,) vector and a symmetric finite (2, 2) matrix;
    ValueError naming ``what`` otherwise."""
    z = np.asarray(xy, dtype=np.float64).reshape(-1)
    r = np.asarray(cov2, dtype=np.float64)
    if (
        z.shape != (2,)
        or r.shape != (2, 2)
        or not (np.all(np.isfinite(z)) and np.all(np.isfinite(r)))
    ):
        raise ValueError(f"{what} needs finite xy (2,) and cov2 (2, 2); got {xy!r}, {cov2!r}")
    return z, 0.5 * (r + r.T)
