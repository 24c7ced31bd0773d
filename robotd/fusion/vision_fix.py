"""Vision fixes for :class:`robotd.fusion.ekf.PoseEkf`: CNN (and other cell-level) position
fixes with their gating, slip-time rules, correlated-error R inflation and the kidnap /
push answer; line-fit positions; the line compass's heading modulo 90°
(:class:`VisionFixes`, one per filter)."""

from __future__ import annotations

import logging
import math

import numpy as np

import robotd.fusion.model as m
from robotd.angles import wrap_angle
from robotd.config.schema import FusionSection
from robotd.fusion.history import Event
from robotd.fusion.kalman import Kalman
from robotd.fusion.kidnap import KidnapDetector
from robotd.fusion.measurements import HeadingModFix, LineFix, PositionFix
from robotd.fusion.resets import Resets
from robotd.fusion.slip import SlipMonitor
from robotd.fusion.state import Bookkeeping, VisionMark
from robotd.fusion.types import FloatArray, FusionStats
from robotd.fusion.vouch import WheelVouch

log = logging.getLogger("robotd.fusion.ekf")

LINE_CNN_MAX_DT_NS = 200_000_000  # a CNN fix this close in capture time is "of the same moment"


class VisionFixes:
    """The vision updates; see :meth:`robotd.fusion.ekf.PoseEkf.update_position`,
    ``update_line_position`` and ``update_heading_mod``.

    Args:
        params: the ``[fusion]`` config section.
        kalman: the filter's state and covariance.
        book: the bookkeeping (vision marks, odometer, source).
        slip, vouch, kidnap: the slip monitor, the wheel vouch and the kidnap test.
        resets: answers a kidnapping or a push.
        stats: the filter's counters.
    """

    def __init__(
        self, params: FusionSection, kalman: Kalman, book: Bookkeeping, *, slip: SlipMonitor,
        vouch: WheelVouch, kidnap: KidnapDetector, resets: Resets, stats: FusionStats,
    ) -> None:  # fmt: skip
        self.params = params
        self._kalman = kalman
        self._book = book
        self._slip = slip
        self._vouch = vouch
        self._kidnap = kidnap
        self._resets = resets
        self._stats = stats
        # The newest CNN fix, accepted or not: a line fix taken while the filter is unsure
        # must agree with it (apply_line). Arrival bookkeeping, not snapshotted.
        self._last_cnn: PositionFix | None = None
        # Cell-level fixes have errors that repeat along rows and columns; through the
        # position-heading correlation they would steer the heading (and the gyro bias and
        # turn scale) that the gyro knows far better: those gain rows are zero.
        self._damp = np.ones(m.DIM_X)
        self._damp[[m.TH, m.BIAS, m.CW]] = 0.0
        # While slipping, cell-level fixes leave the velocity alone (apply_position).
        self._damp_slip = self._damp.copy()
        self._damp_slip[[m.U, m.V]] = 0.0
        # Line fixes (robotd.vision.linefit) are precise enough to measure the velocity a
        # clipped hit left wrong, while slipping (the vision damping: full velocity rows);
        # with grip the wheels measure it better, and a 5 cm fix taken while the velocity is
        # uncertain (odometry late on a loaded machine) would kick it by tenths of a m/s
        # (coupled always, the markers HIL test failed 3 times in 9: docs/FUSION.md).
        self._line_damp_slip = self._damp
        self._line_damp_grip = self._damp_slip

    def apply_position(self, fix: PositionFix, ev: Event, first: bool) -> bool:
        """A cell-level position fix (the event ``ev`` records a kidnap decision for replays)."""
        p, k, slipping = self.params, self._kalman, self._slip.active
        z = fix.xy
        if fix.source == "cnn":
            self._last_cnn = fix
        floor = p.vision_min_sigma_m**2
        r_rep = fix.cov.copy()
        r_rep[0, 0] = max(r_rep[0, 0], floor)
        r_rep[1, 1] = max(r_rep[1, 1], floor)
        # The inflation assumes the filter knows how far the robot moved since the last
        # fix; while slipping it does not (a shoved robot moves while its estimate stands).
        d = np.ones(2) if slipping else np.sqrt(self._inflation(fix.source, fix.t_ns))
        r_use = r_rep * (d[:, None] * d[None, :])
        hx = k.x[:2].copy()
        if slipping and math.hypot(z[0] - hx[0], z[1] - hx[1]) > p.slip_max_residual_m:
            # While slipping the position is uncertain enough for the gate to pass fixes
            # metres off, and the robot shoving ours hides much of the image: the CNN then
            # names far-off cells, one of which would drag position and velocity away. A
            # far offset that persists is the kidnap test's business (fed below).
            ok, y = False, z - hx
        else:
            # While slipping the accelerometer carries the velocity well (it felt the
            # hit); cell-level fixes near an opponent that hides half the image are off
            # by tenths of a metre, and through the position-velocity correlation the
            # episode built up each would add tenths of a m/s that nothing corrects
            # before the episode ends.
            damp = self._damp_slip if slipping else self._damp
            ok, y = k.gated_update(
                m.H_POS, hx, z, r_use, m.residual_plain, p.gate_chi2, r_gate=r_rep, damp=damp,
            )  # fmt: skip
            if ok and slipping and p.slip_vouch_m_s > 0:
                self._vouch_for_wheels(fix.t_ns, y, k.x[:2] - hx, first)
        if ok:
            self._book.vision[fix.source] = VisionMark(fix.t_ns, self._book.odometer.copy())
            self._book.source = fix.source
        if ev.shift is not None:
            self._resets.shift(ev.shift)
        elif first:
            ev.shift = self._kidnap_verdict(fix, y, ok)
            if ev.shift is not None:
                self._resets.shift(ev.shift)
        return ok

    def _vouch_for_wheels(self, t_ns: int, y: FloatArray, pull: FloatArray, first: bool) -> None:
        """An accepted fix while slipping: evidence for the wheels (robotd.fusion.vouch)."""
        vouch = self._vouch
        vouch.follow(self._slip.since_ns)
        was = vouch.vouched
        now = vouch.fix(t_ns, (float(y[0]), float(y[1])), (pull[0], pull[1]))
        if now and first and not was:
            self._stats.vouched += 1
            log.info("slip ends: a second of fixes drifts as the wheels say")

    def _kidnap_verdict(
        self, fix: PositionFix, y: FloatArray, ok: bool
    ) -> tuple[float, float] | None:
        """Feed the kidnap test; the offset to answer with when it calls a kidnapping or
        a push (counted and logged here), else None."""
        p, stats = self.params, self._stats
        verdict = self._kidnap.observe(fix.t_ns, y, ok, fix.xy, slipping=self._slip.active)
        if verdict is None:
            return None
        self._kidnap.reset()
        off = math.hypot(*verdict.offset_xy)
        if off >= p.kidnap_shift_m:
            stats.kidnaps += 1
            stats.last_kidnap_t_ns = fix.t_ns
            stats.kidnap_times_ns[:-99] = []  # keep the last 100
            stats.kidnap_times_ns.append(fix.t_ns)
            log.warning(
                "vision disagrees persistently (%d of %d fixes, spread %.2f m): "
                "kidnapped robot, re-initialising position by (%.2f, %.2f) m",
                verdict.n_rejected, verdict.n_total, verdict.spread_m, *verdict.offset_xy,
            )  # fmt: skip
        else:
            stats.pushes += 1
            log.info("vision disagrees by %.2f m consistently (pushed?): widening the "
                     "position uncertainty", off)  # fmt: skip
        return verdict.offset_xy

    def apply_line(self, fix: LineFix) -> bool:
        """A line-fit position; see :meth:`robotd.fusion.ekf.PoseEkf.update_line_position`."""
        k, p, z = self._kalman, self.params, fix.xy
        if float(np.linalg.eigvalsh(k.P[:2, :2])[-1]) > p.line_fit_max_prior_m**2:
            # The fit searched around a prior this uncertain: it may have locked on a
            # marking next to the right one (with a prior 0.4 m off, 7 of 134 fits did,
            # 0.66-1.05 m away: scripts/linefit_accuracy.py 21 200 0.4). Taken only if the CNN's fix of the same moment, which knows nothing
            # of the prior, agrees; it does not know where to within a cell, but a wrong
            # marking is further off than that (seed 11016: after the kidnap
            # re-initialisation the slip episode kept P at 0.3-1.3 m for 2 s while the
            # fits were right to 2-5 cm, and the estimate drifted 0.57 m away).
            cnn = self._last_cnn
            if cnn is None or abs(fix.t_ns - cnn.t_ns) > LINE_CNN_MAX_DT_NS:
                return False
            if math.hypot(z[0] - cnn.xy[0], z[1] - cnn.xy[1]) > p.line_fit_cnn_agree_m:
                return False
        if self._kidnap.disputing(p.line_fit_disputed_after):
            # The CNN disagrees with the prior the fit searched around: after a kidnapping
            # the fits match markings near the old place, and while slipping each would
            # also move the velocity the re-initialisation then keeps.
            return False
        damp = self._line_damp_slip if self._slip.active else self._line_damp_grip
        hx = k.x[:2].copy()
        # The chi2 gate alone locks a confident filter out exactly when it is wrong: wheels
        # skidding before the traction check calls it, or a slip episode's velocity off
        # after a clipped hit, run the estimate 0.3-1 m away while P stays centimetres
        # (seeds 11006, 11016). The fit only searched near the prior and guards itself
        # against a wrong marking (alias, inlier share, the dispute rule), so a fix
        # within line_fit_gate_m always passes.
        near = math.hypot(z[0] - hx[0], z[1] - hx[1]) <= p.line_fit_gate_m
        ok, _ = k.gated_update(
            m.H_POS, hx, z, fix.cov, m.residual_plain, None if near else p.gate_chi2, damp=damp
        )
        return ok

    def apply_heading_mod(self, fix: HeadingModFix) -> bool:
        """θ modulo a period; see :meth:`robotd.fusion.ekf.PoseEkf.update_heading_mod`."""
        k, p = self._kalman, self.params
        theta, period = fix.theta_rad, fix.period_rad
        if k.P[m.TH, m.TH] > math.radians(p.line_heading_max_prior_deg) ** 2:
            return False  # the filter cannot tell which of the candidates it is
        z = wrap_angle(theta + round((float(k.x[m.TH]) - theta) / period) * period)
        sig = max(fix.sigma_rad, math.radians(p.line_heading_min_sigma_deg))
        y = wrap_angle(z - float(k.x[m.TH]))
        # The chi2 gate alone would lock a confident filter out for good once its heading
        # drifted past ~3 std (P_θθ only shrinks while lines are refused); the lines are
        # never that wrong (robotd.vision.compass: max error ~1° on randomised frames), so
        # residuals within line_heading_gate_deg always pass.
        gate = None if abs(y) <= math.radians(p.line_heading_gate_deg) else p.gate_chi2_heading
        ok, _ = k.gated_update(
            m.H_HEADING, k.x[m.TH : m.TH + 1].copy(), np.array([z]), np.array([[sig * sig]]),
            m.residual_heading, gate,
        )  # fmt: skip
        return ok

    def _inflation(self, source: str, t_ns: int) -> FloatArray:
        """Per axis, how many fixes share one error (the R inflation, >= 1).

        A cell-level position error repeats until the robot crosses into another cell,
        and per axis: driving along a row leaves the across-row error unchanged however
        far the robot goes. So the share of fresh information in a fix is the distance
        driven along that axis since the last accepted fix over the decorrelation
        distance, plus the time since over the decorrelation time (image noise, other
        robots moving); R is divided by that share.
        """
        last = self._book.vision.get(source)
        if last is None:
            return np.ones(2)
        p = self.params
        fresh = (self._book.odometer - last.odometer) / max(p.vision_decorrelation_m, 1e-9)
        fresh += (t_ns - last.t_ns) / 1e9 / p.vision_decorrelation_s
        return np.clip(1.0 / np.maximum(fresh, 1e-9), 1.0, p.vision_max_inflation)
