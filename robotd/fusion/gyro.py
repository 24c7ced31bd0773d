"""Gyro samples for :class:`robotd.fusion.ekf.PoseEkf`: the turn-rate input, the heading
estimator's θ_f at start-up and after the heading button, and the accelerometer sample
that comes with each (the velocity input while slipping, its zero, bumps and hits)
(:class:`GyroUpdate`, one per filter)."""

from __future__ import annotations

import logging
import math

import numpy as np

import robotd.fusion.model as m
from robotd.angles import wrap_angle
from robotd.config.schema import FusionSection
from robotd.fusion.accel_zero import AccelZero
from robotd.fusion.kalman import Kalman
from robotd.fusion.measurements import AccelSample, GyroSample
from robotd.fusion.resets import Resets
from robotd.fusion.slip import SlipMonitor
from robotd.fusion.state import ACCEL_STALE_NS, Bookkeeping
from robotd.fusion.traction import TractionCheck
from robotd.fusion.types import FusionStats

log = logging.getLogger("robotd.fusion.ekf")

GYRO_SATURATION = 0.98  # a rate this close to the full-scale range is clipped: not a reading


class GyroUpdate:
    """The gyro update; see :meth:`robotd.fusion.ekf.PoseEkf.update_gyro`.

    Args:
        params: the ``[fusion]`` config section.
        gyro_range_dps: the gyro's full-scale range; samples at the rail are refused.
        kalman: the filter's state and covariance.
        book: the bookkeeping (held gyro and accelerometer inputs, the heading offset).
        slip, accel_zero: the slip monitor and the accelerometer zero.
        traction: the traction check, None when switched off.
        resets: answers a bump.
        stats: the filter's counters.
    """

    def __init__(
        self, params: FusionSection, gyro_range_dps: float, kalman: Kalman, book: Bookkeeping,
        *, slip: SlipMonitor, accel_zero: AccelZero, traction: TractionCheck | None,
        resets: Resets, stats: FusionStats,
    ) -> None:  # fmt: skip
        self.params = params
        self.limit_rad_s = GYRO_SATURATION * math.radians(gyro_range_dps)
        self._kalman = kalman
        self._book = book
        self._slip = slip
        self._accel_zero = accel_zero
        self._traction = traction
        self._resets = resets
        self._stats = stats

    def usable(self, rate_rad_s: float) -> bool:
        """A finite rate within the range (not clipped)."""
        return math.isfinite(rate_rad_s) and abs(rate_rad_s) < self.limit_rad_s

    def apply(self, sample: GyroSample, first: bool) -> bool:
        """The accelerometer part first; then the rate becomes the turn-rate input (False
        for a clipped or garbage rate: the previous input keeps turning the heading), and
        the heading estimator's θ_f is used if given."""
        if sample.accel is not None:
            self._accel(sample.t_ns, sample.rate_rad_s, sample.accel, first)
        if not self.usable(sample.rate_rad_s):
            return False
        self._book.gyro_in = sample
        if sample.heading_rad is not None:
            self._heading(sample.heading_rad, first)
        return True

    def _accel(self, t_ns: int, rate: float, accel: AccelSample, first: bool) -> None:
        """The accelerometer sample: the zero learns (with grip), the traction check is fed
        (first time), the velocity input is held; a reading at the rail (a bump) or over
        ``bump_accel_m_s2`` (a hit) starts a slip episode."""
        zero, traction, slip, stats = self._accel_zero, self._traction, self._slip, self._stats
        slipping = slip.active
        om = rate - float(self._kalman.x[m.BIAS])
        if slipping or not math.isfinite(rate):
            zero.interrupt()
        elif not accel.saturated:
            zero.accel(t_ns, accel.ax_m_s2, accel.ay_m_s2, om)
        off_x, off_y = zero.offset
        ax, ay = accel.ax_m_s2 - off_x, accel.ay_m_s2 - off_y
        if first and traction is not None:
            if slipping or accel.saturated or not math.isfinite(om):
                traction.reset()
            else:
                traction.accel(t_ns, ax, ay, om)
        book, prev = self._book, self._book.accel_t_ns
        book.accel_t_ns = t_ns
        if accel.saturated:  # a collision beyond the sensor's range: the velocity is unknown now
            zero.interrupt()
            span_s = 0.0 if prev is None else min(t_ns - prev, ACCEL_STALE_NS) / 1e9
            self._resets.bump(ax, ay, span_s)
            book.accel_m_s2 = (0.0, 0.0)  # the clipped value is no measurement
            if slip.bump(t_ns) and first:
                stats.slip_events += 1
            if first:
                stats.bumps += 1
            return
        book.accel_m_s2 = (ax, ay)
        if math.hypot(ax, ay) > self.params.bump_accel_m_s2:
            zero.interrupt()
            # A hit the sensor could still measure: harder than the drive can push, so
            # the wheels are not what moves the body now. The accelerometer takes over
            # the velocity from this very sample on (its impulse included).
            if slip.bump(t_ns) and first:
                stats.slip_events += 1
            if first:
                stats.hits += 1

    def _heading(self, heading: float, first: bool) -> None:
        """The heading estimator's θ_f (rad): it re-references the filter's heading when it
        jumps by more than ``gyro_heading_jump_deg`` against it between two samples (the
        heading-offset button), and updates it while the filter's own is less certain than
        ``gyro_heading_sigma_deg`` (start-up)."""
        p, k, book = self.params, self._kalman, self._book
        sigma = math.radians(p.gyro_heading_sigma_deg)
        offset = wrap_angle(heading - float(k.x[m.TH]))
        last = book.gyro_offset
        jump_rad = math.radians(p.gyro_heading_jump_deg)
        if last is not None and abs(wrap_angle(offset - last)) > jump_rad:
            k.x[m.TH] = heading
            k.P[m.TH, :] = 0.0
            k.P[:, m.TH] = 0.0
            k.P[m.TH, m.TH] = sigma * sigma
            if first:
                self._stats.heading_resets += 1
                log.info("gyro heading re-referenced (heading button?): jump of %.1f deg",
                         math.degrees(wrap_angle(offset - last)))  # fmt: skip
        elif k.P[m.TH, m.TH] > sigma * sigma:
            rh = np.array([[sigma * sigma]])
            hx = np.array([k.x[m.TH]])
            k.gated_update(m.H_HEADING, hx, np.array([heading]), rh, m.residual_heading, None)
        book.gyro_offset = wrap_angle(heading - float(k.x[m.TH]))
