"""Wheel odometry for :class:`robotd.fusion.ekf.PoseEkf`: the body-velocity update (with the
gyro, the turn-rate row that calibrates the bias and c_w), zero-velocity updates at rest,
the slip test while slipping, and the skid start the traction check finds
(:class:`OdometryUpdate`, one per filter)."""

from __future__ import annotations

import logging
import math

import numpy as np

import robotd.fusion.model as m
from robotd.config.schema import FusionSection
from robotd.fusion.accel_zero import AccelZero
from robotd.fusion.kalman import Kalman, mahalanobis2
from robotd.fusion.measurements import FieldOdometrySample, OdometrySample, SkidStart
from robotd.fusion.slip import RESUME, SKIP, SlipMonitor
from robotd.fusion.state import GYRO_STALE_NS, Bookkeeping, WheelTurn
from robotd.fusion.traction import TractionCheck
from robotd.fusion.types import FloatArray, FusionStats
from robotd.fusion.vouch import WheelVouch

log = logging.getLogger("robotd.fusion.ekf")

# Odometry samples (100 Hz) with not one tick moved before the robot counts as standing:
# the motors take ~0.1 s to spin down, and a wheel creeping under a tick per sample
# still turns the robot slowly. The gyro must agree: within its noise of the bias.
ZUPT_MIN_SAMPLES = 10
ZUPT_MAX_RATE_RAD_S = 0.003  # ~4 sigma of the MPU6050's noise: a slow spin-down is not rest
ZUPT_SIGMA_M_S = 0.005  # at rest: velocity noise (a push while the wheels stand)
ZUPT_SIGMA_RAD_S = 0.0005  # at rest: turn rate noise (0.03 deg/s; motors holding, vibration)


class OdometryUpdate:
    """The odometry updates; see :meth:`robotd.fusion.ekf.PoseEkf.update_wheels`.

    Args:
        params: the ``[fusion]`` config section.
        center_to_wheel_m: the drive's wheel lever (turns the wheels' slip into turn noise).
        kalman: the filter's state and covariance.
        book: the bookkeeping (the held wheel turn rate and gyro, the rest count).
        slip, vouch, accel_zero: the slip monitor, the wheel vouch, the accelerometer zero.
        traction: the traction check, None when switched off.
        stats: the filter's counters.
    """

    def __init__(
        self, params: FusionSection, center_to_wheel_m: float, kalman: Kalman, book: Bookkeeping,
        *, slip: SlipMonitor, vouch: WheelVouch, accel_zero: AccelZero,
        traction: TractionCheck | None, stats: FusionStats,
    ) -> None:  # fmt: skip
        self.params = params
        self._lever_m = center_to_wheel_m
        self._kalman = kalman
        self._book = book
        self._slip = slip
        self._vouch = vouch
        self._accel_zero = accel_zero
        self._traction = traction
        self._stats = stats
        self._h3 = np.zeros((3, m.DIM_X))  # Jacobians, rewritten by each use
        self._h2 = np.zeros((2, m.DIM_X))
        self._skid_at: int | None = None  # a skid's start found by the last first-time sample

    def take_skid(self) -> int | None:
        """The start (ns) of a skid the traction check found on the sample just applied
        for the first time, once; the filter then adds a :class:`SkidStart` there."""
        start, self._skid_at = self._skid_at, None
        return start

    def apply_field(self, sample: FieldOdometrySample, first: bool) -> bool:
        """Field-frame odometry: turned into the robot frame with the filter's heading (eq. 3)."""
        th = float(self._kalman.x[m.TH])
        u, v = m.body_from_field(sample.vx_m_s, sample.vy_m_s, th)
        return self._apply(sample, u, v, sample.omega_rad_s, 0.0, first)

    def apply_wheels(self, sample: OdometrySample, first: bool) -> bool:
        """Robot-frame odometry from the wheels' speeds."""
        return self._apply(
            sample, sample.u_m_s, sample.v_m_s, sample.omega_rad_s, sample.slip_m_s, first
        )

    def apply_skid(self, skid: SkidStart, first: bool) -> bool:
        """From here the accelerometer carries the velocity, the wheels are re-judged."""
        if self._slip.start(skid.t_ns) and first:
            self._stats.slip_events += 1
            self._stats.skids += 1
            log.info("skid: the wheels changed speed without the body (traction check)")
        self._accel_zero.interrupt()
        return True

    def _apply(
        self, sample: WheelTurn, u: float, v: float, om: float, slip_m_s: float, first: bool
    ) -> bool:
        """Body velocity (u, v) m/s and turn rate ``om`` rad/s, robot frame, with the wheels'
        own disagreement ``slip_m_s``; False when the slip test refused it."""
        p, k, book, t_ns = self.params, self._kalman, self._book, sample.t_ns
        x = k.x
        sv = p.odo_sigma_m_s + p.odo_slip_frac * math.hypot(u, v) + slip_m_s
        sw = p.odo_sigma_rad_s + p.odo_turn_slip_frac * abs(om) + slip_m_s / self._lever_m
        book.wheel_in = sample
        if self._slip.active and not self._wheels_agree(t_ns, u, v, sv, first):
            book.still = 0
            return False
        if not self._slip.active:
            cv = float(x[m.CV])
            self._accel_zero.odometry(t_ns, u / cv, v / cv)
            if first and self._traction is not None:
                self._skid_at = self._traction.odometry(t_ns, u / cv, v / cv)
        # Zero-velocity update: wheels that have not moved a single encoder tick for a few
        # samples in a row mean a robot at rest, far more surely than the noise floor that
        # covers tick quantisation while driving. At rest the gyro reads its bias alone.
        book.still = book.still + 1 if u == v == om == 0.0 else 0
        gyro = book.gyro_in
        calm = gyro is None or abs(gyro.rate_rad_s - x[m.BIAS]) < ZUPT_MAX_RATE_RAD_S
        if book.still >= ZUPT_MIN_SAMPLES and calm:
            sv, sw = min(sv, ZUPT_SIGMA_M_S), min(sw, ZUPT_SIGMA_RAD_S)
            self._stats.still_updates += 1
        if gyro is not None and t_ns - gyro.t_ns <= GYRO_STALE_NS:
            r = np.zeros((3, 3))
            r[0, 0] = r[1, 1] = sv * sv
            r[2, 2] = sw * sw + (x[m.CW] * p.gyro_sigma_rad_s) ** 2
            hx = m.odometry_model(x, gyro.rate_rad_s, self._h3)
            z = np.array([u, v, om])
            k.gated_update(self._h3, hx, z, r, m.residual_plain, None)
        else:  # no gyro: the wheels' turn rate is the heading input instead
            r = np.eye(2) * sv * sv
            hx = m.odometry_model(x, None, self._h2)
            k.gated_update(self._h2, hx, np.array([u, v]), r, m.residual_plain, None)
        return True

    def _wheels_agree(self, t_ns: int, u: float, v: float, sv: float, first: bool) -> bool:
        """The slip test (:mod:`robotd.fusion.slip`): may odometry (u, v) at ``t_ns`` be used?"""
        k, slip = self._kalman, self._slip
        h = self._h2
        hx = m.odometry_model(k.x, None, h)
        y = np.array([u, v]) - hx
        d2 = mahalanobis2(y, h @ k.P @ h.T + np.eye(2) * sv * sv)
        was = slip.active
        if self._wheels_vouched(t_ns, y):
            return True
        # Wheels that have not moved a tick: the robot does not slide on for long.
        miss = 0.0 if u == v == 0.0 else math.hypot(*y)
        verdict = slip.odometry(t_ns, d2, miss, sv)
        if first and slip.active and not was:
            self._stats.slip_events += 1
            log.info(
                "slip: wheel odometry disagrees with the accelerometer by %.2f m/s", math.hypot(*y)
            )
        if verdict == SKIP:
            if first:
                self._stats.odo_skipped += 1
            return False
        if verdict == RESUME and slip.timed_out:  # the wheels take over again
            k.widen_velocity_to(y)
        return True

    def _wheels_vouched(self, t_ns: int, miss: FloatArray) -> bool:
        """While slipping, odometry at ``t_ns`` that misses the filter's velocity by
        ``miss`` (robot frame, m/s): True when the fixes vouched for the wheels
        (robotd.fusion.vouch) — the episode ends and the velocity is widened so the wheels
        take over; else the claim is noted for the next fix."""
        if self.params.slip_vouch_m_s <= 0:
            return False
        vouch = self._vouch
        vouch.follow(self._slip.since_ns)
        if vouch.vouched:
            self._slip.end(t_ns)
            self._kalman.widen_velocity_to(miss)
            return True
        th = float(self._kalman.x[m.TH])
        s, c = math.sin(th), math.cos(th)
        vouch.wheels(s * miss[0] + c * miss[1], -c * miss[0] + s * miss[1])  # eq. 3 transposed
        return False
