"""PoseEkf: filterpy's ExtendedKalmanFilter over odometry, gyro and vision.

State and frames are in :mod:`robotd.fusion.model` (x, y, θ, body velocity u, v, gyro
bias, odometry scales c_v, c_w); the machinery (prediction, gating, damped updates,
history + replay) in :mod:`robotd.fusion.engine`. Sources:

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

import logging
import math
from typing import Any

import numpy as np

import robotd.fusion.model as m
from robotd.angles import wrap_angle
from robotd.config.schema import Config
from robotd.fusion.engine import (
    ACCEL_STALE_NS,
    GYRO_STALE_NS,
    ZUPT_MAX_RATE_RAD_S,
    ZUPT_MIN_SAMPLES,
    ZUPT_SIGMA_M_S,
    ZUPT_SIGMA_RAD_S,
    _mahalanobis2,
)
from robotd.fusion.history import Event
from robotd.fusion.slip import RESUME, SKIP
from robotd.fusion.types import FloatArray, PoseEstimate
from robotd.fusion.vision import open_at_grid_edge
from robotd.fusion.vision_fix import VisionFixes
from robotd.kinematics import OmniDrive

log = logging.getLogger(__name__)


class PoseEkf(VisionFixes):
    """Pose filter; see the module docstring. All ``t_ns`` are ``time.monotonic_ns()`` ints.

    Args:
        params: the ``[fusion]`` config section.
        drive: wheel geometry, for :meth:`update_wheels`.
        gyro_range_dps: the gyro's full-scale range; samples at the rail are refused.
        x0, y0, theta0: initial pose (m, m, rad), uncertain by ``init_sigma_*``.
    """

    @classmethod
    def from_config(cls, cfg: Config) -> PoseEkf:
        """A filter for ``cfg.fusion`` with the wheel geometry of ``cfg.drive``."""
        d = cfg.drive
        drive = OmniDrive(d.alpha_deg, l=d.center_to_wheel_m, r=d.wheel_radius_m)
        return cls(cfg.fusion, drive, gyro_range_dps=cfg.imu.gyro_range_dps)

    # ---------------------------------------------------------------- public inputs

    def predict_to(self, t_ns: int) -> None:
        """Advance the live state to ``t_ns`` by the motion model alone (no-op if not later)."""
        if self._t_ns is None:
            self._t_ns = t_ns
            self._history.base = self._snapshot(t_ns)
        self._predict(t_ns)

    def update_odometry(self, t_ns: int, vx_f: float, vy_f: float, omega: float) -> bool:
        """Wheel odometry as field-frame velocity (m/s, m/s, rad/s) measured at ``t_ns``.

        The velocity is turned back into the body frame (eq. 3) with the filter's own
        heading at ``t_ns``. Returns True when applied (False if older than the history).
        """
        ok = self._add("odo_f", t_ns, (float(vx_f), float(vy_f), float(omega)))
        self._start_skid()
        return ok

    def _start_skid(self) -> None:
        """A skid the traction check found: a slip episode from its start (history + replay)."""
        start, self._skid_at = self._skid_at, None
        if start is not None:
            self._add("skid", start, ())

    def update_wheels(self, t_ns: int, wheel_rad_s: FloatArray) -> bool:
        """Wheel angular speeds (rad/s, one per wheel) measured at ``t_ns``.

        Uses the least-squares inverse of eq. 4-5; the wheels' disagreement with a rigid
        motion (a slip cue) widens the measurement noise. Raises ValueError for a wrong
        number of wheels.
        """
        w = np.asarray(wheel_rad_s, dtype=np.float64).reshape(-1)
        body = self.drive.body_velocity_robot(w)
        slip = self.drive.residual(w) * float(np.mean(self.drive.r))
        ok = self._add("odo_b", t_ns, (float(body[0]), float(body[1]), float(body[2]), slip))
        self._start_skid()
        return ok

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
            a = (float(accel.ax), float(accel.ay), bool(accel.saturated))
        return self._add("gyro", t_ns, (float(rate_rad_s), h, a))

    def update_position(self, t_ns: int, xy: Any, cov2: Any, source: str = "cnn") -> bool:
        """A vision position fix (m, field frame) with its 2x2 covariance (m²), captured at ``t_ns``.

        Returns True when accepted, False when the Mahalanobis gate refused it (or it is
        older than the history). Raises ValueError for a malformed ``xy``/``cov2``.
        """
        z, r = _position_input(xy, cov2, "position fix")
        return self._add("pos", t_ns, (z, r, source))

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
        return self._add("line_fix", t_ns, (z, r, source))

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
        return self._add("heading_mod", t_ns, (*vals, source))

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
        return self._add("pose", t_ns, (z, 0.5 * (r + r.T), source))

    def set_pose(self, t_ns: int, x: float, y: float, theta: float) -> bool:
        """Force the pose (m, m, rad) at ``t_ns``, e.g. the robot placed on a known spot."""
        return self._add("set", t_ns, (float(x), float(y), wrap_angle(theta)))

    def set_heading(self, t_ns: int, theta: float) -> bool:
        """Force the heading (rad) at ``t_ns`` and keep the position: the paper's button
        (robot placed along +y_f: θ = π/2)."""
        return self._add("heading", t_ns, (wrap_angle(theta),))

    # ---------------------------------------------------------------- outputs

    def estimate(self, t_ns: int | None = None) -> PoseEstimate:
        """The pose at ``t_ns`` (default: the live state's time), without changing the filter."""
        live = self._t_ns if self._t_ns is not None else 0
        if t_ns is None or t_ns == live:
            x, p, t = self._kf.x, self._kf.P, live
        else:
            snap = (
                self._snapshot(live) if t_ns > live else self._history.snapshot_at_or_before(t_ns)
            )
            x, p, t = snap.x.copy(), snap.p.copy(), t_ns
            f = np.eye(m.DIM_X)
            dt = max(0.0, (t_ns - snap.t_ns) / 1e9)
            gyro_in, wheel_in, accel_in = snap.aux[4], snap.aux[5], snap.aux[7]
            rate, is_gyro = self._rate_input(snap.t_ns, gyro_in, wheel_in, x)
            acc = self._accel_input(snap.t_ns, accel_in) if snap.aux[8].active else None
            m.propagate(x, dt, rate, is_gyro, f, acc)
            p = f @ p @ f.T + self._process_noise(snap.x, dt, acc is not None)
        vx, vy = m.field_velocity(x)
        rate, is_gyro = self._rate_input(t, self._gyro_in, self._wheel_in, x)
        om = rate - float(x[m.BIAS]) if is_gyro else rate
        return PoseEstimate(
            t_ns=t, x=float(x[m.X]), y=float(x[m.Y]), theta=float(x[m.TH]), vx=vx, vy=vy,
            omega=om, cov3=p[:3, :3].copy(), source=self._source, gyro_bias=float(x[m.BIAS]),
        )  # fmt: skip

    # ---------------------------------------------------------------- handlers

    def _apply_odo_f(self, ev: Event, first: bool) -> bool:
        vx_f, vy_f, om = ev.data
        u, v = m.body_from_field(vx_f, vy_f, float(self._kf.x[m.TH]))
        return self._apply_odo(ev.t_ns, u, v, om, 0.0, first)

    def _apply_odo_b(self, ev: Event, first: bool) -> bool:
        u, v, om, slip = ev.data
        return self._apply_odo(ev.t_ns, u, v, om, slip, first)

    def _apply_odo(
        self, t_ns: int, u: float, v: float, om: float, slip_m_s: float, first: bool
    ) -> bool:
        p = self.params
        x = self._kf.x
        sv = p.odo_sigma_m_s + p.odo_slip_frac * math.hypot(u, v) + slip_m_s
        sw = p.odo_sigma_rad_s + p.odo_turn_slip_frac * abs(om) + slip_m_s / self.drive.l
        self._wheel_in = (t_ns, om)
        if self._slip.active and not self._wheels_agree(t_ns, u, v, sv, first):
            self._still = 0
            return False
        if not self._slip.active:
            cv = float(x[m.CV])
            self._accel_zero.odometry(t_ns, u / cv, v / cv)
            if first and self._traction is not None:
                self._skid_at = self._traction.odometry(t_ns, u / cv, v / cv)
        # Zero-velocity update: wheels that have not moved a single encoder tick for a few
        # samples in a row mean a robot at rest, far more surely than the noise floor that
        # covers tick quantisation while driving. At rest the gyro reads its bias alone.
        self._still = self._still + 1 if u == v == om == 0.0 else 0
        gyro = self._gyro_in
        calm = gyro is None or abs(gyro[1] - x[m.BIAS]) < ZUPT_MAX_RATE_RAD_S
        if self._still >= ZUPT_MIN_SAMPLES and calm:
            sv, sw = min(sv, ZUPT_SIGMA_M_S), min(sw, ZUPT_SIGMA_RAD_S)
            self.stats.still_updates += 1
        gyro = self._gyro_in
        if gyro is not None and t_ns - gyro[0] <= GYRO_STALE_NS:
            r = np.zeros((3, 3))
            r[0, 0] = r[1, 1] = sv * sv
            r[2, 2] = sw * sw + (x[m.CW] * p.gyro_sigma_rad_s) ** 2
            hx = m.odometry_model(x, gyro[1], self._h_odo3)
            z = np.array([u, v, om])
            self._update(self._h_odo3, hx, z, r, m.residual_plain, None, damp=self._odo_damp)
        else:  # no gyro: the wheels' turn rate is the heading input instead
            r = np.eye(2) * sv * sv
            hx = m.odometry_model(x, None, self._h_odo2)
            self._update(self._h_odo2, hx, np.array([u, v]), r, m.residual_plain, None)
        return True

    def _apply_skid(self, ev: Event, first: bool) -> bool:
        # From here the accelerometer carries the velocity, the wheels are re-judged.
        if self._slip.start(ev.t_ns) and first:
            self.stats.slip_events += 1
            self.stats.skids += 1
            log.info("skid: the wheels changed speed without the body (traction check)")
        self._accel_zero.interrupt()
        return True

    def _wheels_agree(self, t_ns: int, u: float, v: float, sv: float, first: bool) -> bool:
        """The slip test (:mod:`robotd.fusion.slip`): may odometry (u, v) at ``t_ns`` be used?"""
        kf = self._kf
        h = self._h_odo2
        hx = m.odometry_model(kf.x, None, h)
        y = np.array([u, v]) - hx
        d2 = _mahalanobis2(y, h @ kf.P @ h.T + np.eye(2) * sv * sv)
        was = self._slip.active
        if self._wheels_vouched(t_ns, y):
            return True
        # Wheels that have not moved a tick: the robot does not slide on for long.
        miss = 0.0 if u == v == 0.0 else math.hypot(*y)
        verdict = self._slip.odometry(t_ns, d2, miss, sv)
        if first and self._slip.active and not was:
            self.stats.slip_events += 1
            log.info(
                "slip: wheel odometry disagrees with the accelerometer by %.2f m/s", math.hypot(*y)
            )
        if verdict == SKIP:
            if first:
                self.stats.odo_skipped += 1
            return False
        if verdict == RESUME and self._slip.timed_out:  # the wheels take over again
            self._widen_velocity_to(y)
        return True

    def _apply_gyro(self, ev: Event, first: bool) -> bool:
        rate, heading, accel = ev.data
        p = self.params
        if accel is not None:
            zero, traction = self._accel_zero, self._traction
            om = rate - float(self._kf.x[m.BIAS])
            if self._slip.active or not math.isfinite(rate):
                zero.interrupt()
            elif not accel[2]:
                zero.accel(ev.t_ns, accel[0], accel[1], om)
            accel = (accel[0] - zero.offset[0], accel[1] - zero.offset[1], accel[2])
            if first and traction is not None:
                if self._slip.active or accel[2] or not math.isfinite(om):
                    traction.reset()
                else:
                    traction.accel(ev.t_ns, accel[0], accel[1], om)
            prev = self._accel_in
            self._accel_in = (ev.t_ns, accel[0], accel[1])
            if accel[2]:  # a collision beyond the sensor's range: the velocity is unknown now
                zero.interrupt()
                span_s = 0.0 if prev is None else min(ev.t_ns - prev[0], ACCEL_STALE_NS) / 1e9
                self._bump(accel[0], accel[1], span_s)
                self._accel_in = (ev.t_ns, 0.0, 0.0)  # the clipped value is no measurement
                if self._slip.bump(ev.t_ns) and first:
                    self.stats.slip_events += 1
                if first:
                    self.stats.bumps += 1
            elif math.hypot(accel[0], accel[1]) > p.bump_accel_m_s2:
                zero.interrupt()
                # A hit the sensor could still measure: harder than the drive can push, so
                # the wheels are not what moves the body now. The accelerometer takes over
                # the velocity from this very sample on (its impulse included).
                if self._slip.bump(ev.t_ns) and first:
                    self.stats.slip_events += 1
                if first:
                    self.stats.hits += 1
        if not (math.isfinite(rate) and abs(rate) < self.gyro_limit_rad_s):
            return False  # saturated or garbage: the previous input keeps turning the heading
        self._gyro_in = (ev.t_ns, rate)
        ok = True
        if heading is None:
            return ok
        kf = self._kf
        sigma = math.radians(p.gyro_heading_sigma_deg)
        offset = wrap_angle(heading - float(kf.x[m.TH]))
        last = self._gyro_offset
        jump_rad = math.radians(p.gyro_heading_jump_deg)
        if last is not None and abs(wrap_angle(offset - last)) > jump_rad:
            kf.x[m.TH] = heading
            kf.P[m.TH, :] = 0.0
            kf.P[:, m.TH] = 0.0
            kf.P[m.TH, m.TH] = sigma * sigma
            if first:
                self.stats.heading_resets += 1
                log.info("gyro heading re-referenced (heading button?): jump of %.1f deg",
                         math.degrees(wrap_angle(offset - last)))  # fmt: skip
        elif kf.P[m.TH, m.TH] > sigma * sigma:
            rh = np.array([[sigma * sigma]])
            hx = np.array([kf.x[m.TH]])
            self._update(m.H_HEADING, hx, np.array([heading]), rh, m.residual_heading, None)
        self._gyro_offset = wrap_angle(heading - float(kf.x[m.TH]))
        return ok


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
