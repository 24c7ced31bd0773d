"""Vision position fixes for :class:`robotd.fusion.ekf.PoseEkf`: gating, the slip-time rules,
the correlated-error R inflation and the kidnap / push answer (split off the filter class
to keep files small)."""

from __future__ import annotations

import logging
import math

import numpy as np

import robotd.fusion.model as m
from robotd.angles import wrap_angle
from robotd.fusion.history import Event
from robotd.fusion.resets import PoseResets
from robotd.fusion.types import FloatArray

log = logging.getLogger("robotd.fusion.ekf")

LINE_CNN_MAX_DT_NS = 200_000_000  # a CNN fix this close in capture time is "of the same moment"


class VisionFixes(PoseResets):
    """The position-fix handler; see :meth:`robotd.fusion.ekf.PoseEkf.update_position`."""

    def _apply_pos(self, ev: Event, first: bool) -> bool:
        z, r_rep, source = ev.data
        p = self.params
        if source == "cnn":
            self._last_cnn = (ev.t_ns, z)
        floor = p.vision_min_sigma_m**2
        r_rep = r_rep.copy()
        r_rep[0, 0] = max(r_rep[0, 0], floor)
        r_rep[1, 1] = max(r_rep[1, 1], floor)
        # The inflation assumes the filter knows how far the robot moved since the last
        # fix; while slipping it does not (a shoved robot moves while its estimate stands).
        plain = self._slip.active
        d = np.ones(2) if plain else np.sqrt(self._inflation(source, ev.t_ns))
        r_use = r_rep * (d[:, None] * d[None, :])
        hx = self._kf.x[:2].copy()
        if self._slip.active and math.hypot(z[0] - hx[0], z[1] - hx[1]) > p.slip_max_residual_m:
            # While slipping the position is uncertain enough for the gate to pass fixes
            # metres off, and the robot shoving ours hides much of the image: the CNN then
            # names far-off cells, one of which would drag position and velocity away. A
            # far offset that persists is the kidnap test's business (fed below).
            ok, y = False, z - hx
        else:
            damp = self._vision_damp
            if self._slip.active:
                # While slipping the accelerometer carries the velocity well (it felt the
                # hit); cell-level fixes near an opponent that hides half the image are
                # off by tenths of a metre, and through the position-velocity correlation
                # the episode built up each would add tenths of a m/s that nothing
                # corrects before the episode ends.
                damp = self._vision_damp_slip
            ok, y = self._update(
                m.H_POS, hx, z, r_use, m.residual_plain, p.gate_chi2, r_gate=r_rep, damp=damp,
            )  # fmt: skip
            if ok and self._slip.active and p.slip_vouch_m_s > 0:
                self._vouch.follow(self._slip.since_ns)
                pull = self._kf.x[:2] - hx
                was = self._vouch.vouched
                now = self._vouch.fix(ev.t_ns, (float(y[0]), float(y[1])), (pull[0], pull[1]))
                if now and first and not was:
                    self.stats.vouched += 1
                    log.info("slip ends: a second of fixes drifts as the wheels say")
        if ok:
            self._vision[source] = (ev.t_ns, self._odometer.copy())
            self._source = source
        if ev.shift is not None:
            self._shift(ev.shift)
        elif first:
            verdict = self._kidnap.observe(ev.t_ns, y, ok, z, slipping=self._slip.active)
            if verdict is not None:
                self._kidnap.reset()
                ev.shift = verdict.offset_xy
                off = math.hypot(*verdict.offset_xy)
                if off >= p.kidnap_shift_m:
                    self.stats.kidnaps += 1
                    self.stats.last_kidnap_t_ns = ev.t_ns
                    self.stats.kidnap_times_ns[:-99] = []  # keep the last 100
                    self.stats.kidnap_times_ns.append(ev.t_ns)
                    log.warning(
                        "vision disagrees persistently (%d of %d fixes, spread %.2f m): "
                        "kidnapped robot, re-initialising position by (%.2f, %.2f) m",
                        verdict.n_rejected, verdict.n_total, verdict.spread_m, *verdict.offset_xy,
                    )  # fmt: skip
                else:
                    self.stats.pushes += 1
                    log.info("vision disagrees by %.2f m consistently (pushed?): widening the "
                             "position uncertainty", off)  # fmt: skip
                self._shift(ev.shift)
        return ok

    def _apply_line_fix(self, ev: Event, first: bool) -> bool:
        z, r, _source = ev.data
        kf, p = self._kf, self.params
        if float(np.linalg.eigvalsh(kf.P[:2, :2])[-1]) > p.line_fit_max_prior_m**2:
            # The fit searched around a prior this uncertain: it may have locked on a
            # marking next to the right one (with a prior 0.4 m off, 7 of 134 fits did,
            # 0.66-1.05 m away: scripts/linefit_accuracy.py 21 200 0.4). Taken only if the CNN's fix of the same moment, which knows nothing
            # of the prior, agrees; it does not know where to within a cell, but a wrong
            # marking is further off than that (seed 11016: after the kidnap
            # re-initialisation the slip episode kept P at 0.3-1.3 m for 2 s while the
            # fits were right to 2-5 cm, and the estimate drifted 0.57 m away).
            last = self._last_cnn
            if last is None or abs(ev.t_ns - last[0]) > LINE_CNN_MAX_DT_NS:
                return False
            if math.hypot(z[0] - last[1][0], z[1] - last[1][1]) > p.line_fit_cnn_agree_m:
                return False
        if self._kidnap.disputing(p.line_fit_disputed_after):
            # The CNN disagrees with the prior the fit searched around: after a kidnapping
            # the fits match markings near the old place, and while slipping each would
            # also move the velocity the re-initialisation then keeps.
            return False
        damp = self._line_damp_slip if self._slip.active else self._line_damp_grip
        hx = kf.x[:2].copy()
        # The chi2 gate alone locks a confident filter out exactly when it is wrong: wheels
        # skidding before the traction check calls it, or a slip episode's velocity off
        # after a clipped hit, run the estimate 0.3-1 m away while P stays centimetres
        # (seeds 11006, 11016). The fit only searched near the prior and guards itself
        # against a wrong marking (alias, inlier share, the dispute rule), so a fix
        # within line_fit_gate_m always passes.
        near = math.hypot(z[0] - hx[0], z[1] - hx[1]) <= p.line_fit_gate_m
        ok, _ = self._update(
            m.H_POS, hx, z, r, m.residual_plain, None if near else p.gate_chi2, damp=damp
        )
        return ok

    def _apply_heading_mod(self, ev: Event, first: bool) -> bool:
        theta, sigma, period, _source = ev.data
        kf, p = self._kf, self.params
        if kf.P[m.TH, m.TH] > math.radians(p.line_heading_max_prior_deg) ** 2:
            return False  # the filter cannot tell which of the candidates it is
        z = wrap_angle(theta + round((float(kf.x[m.TH]) - theta) / period) * period)
        sig = max(sigma, math.radians(p.line_heading_min_sigma_deg))
        y = wrap_angle(z - float(kf.x[m.TH]))
        # The chi2 gate alone would lock a confident filter out for good once its heading
        # drifted past ~3 std (P_θθ only shrinks while lines are refused); the lines are
        # never that wrong (robotd.vision.compass: max error ~1° on randomised frames), so
        # residuals within line_heading_gate_deg always pass.
        gate = None if abs(y) <= math.radians(p.line_heading_gate_deg) else p.gate_chi2_heading
        ok, _ = self._update(
            m.H_HEADING, kf.x[m.TH : m.TH + 1].copy(), np.array([z]), np.array([[sig * sig]]),
            m.residual_heading, gate,
        )  # fmt: skip
        return ok

    def _wheels_vouched(self, t_ns: int, miss: FloatArray) -> bool:
        """While slipping, odometry at ``t_ns`` that misses the filter's velocity by
        ``miss`` (robot frame, m/s): True when the fixes vouched for the wheels
        (robotd.fusion.vouch) — the episode ends and the velocity is widened so the wheels
        take over; else the claim is noted for the next fix."""
        if self.params.slip_vouch_m_s <= 0:
            return False
        kf, vouch = self._kf, self._vouch
        vouch.follow(self._slip.since_ns)
        if vouch.vouched:
            self._slip.end(t_ns)
            self._widen_velocity_to(miss)
            return True
        th = float(kf.x[m.TH])
        s, c = math.sin(th), math.cos(th)
        vouch.wheels(s * miss[0] + c * miss[1], -c * miss[0] + s * miss[1])  # eq. 3 transposed
        return False

    def _inflation(self, source: str, t_ns: int) -> FloatArray:
        """Per axis, how many fixes share one error (the R inflation, >= 1).

        A cell-level position error repeats until the robot crosses into another cell,
        and per axis: driving along a row leaves the across-row error unchanged however
        far the robot goes. So the share of fresh information in a fix is the distance
        driven along that axis since the last accepted fix over the decorrelation
        distance, plus the time since over the decorrelation time (image noise, other
        robots moving); R is divided by that share.
        """
        last = self._vision.get(source)
        if last is None:
            return np.ones(2)
        p = self.params
        fresh = (self._odometer - last[1]) / max(p.vision_decorrelation_m, 1e-9)
        fresh += (t_ns - last[0]) / 1e9 / p.vision_decorrelation_s
        return np.clip(1.0 / np.maximum(fresh, 1e-9), 1.0, p.vision_max_inflation)
