"""Resets of :class:`robotd.fusion.ekf.PoseEkf`: the kidnap / push answer, marker poses,
``set_pose``, ``set_heading`` and the velocity after a bump (split off the filter class to
keep files small)."""

from __future__ import annotations

import math

import robotd.fusion.model as m
from robotd.fusion.engine import EkfEngine
from robotd.fusion.history import Event


class PoseResets(EkfEngine):
    """The handlers that move or re-seed the pose; see :class:`robotd.fusion.ekf.PoseEkf`."""

    def _shift(self, offset: tuple[float, float]) -> None:
        """Answer a consistent vision offset: move by it if large (kidnapped), else widen P."""
        kf, p = self._kf, self.params
        if math.hypot(*offset) >= p.kidnap_shift_m:
            kf.x[m.X] += offset[0]
            kf.x[m.Y] += offset[1]
            kf.P[0:2, :] = 0.0
            kf.P[:, 0:2] = 0.0
            kf.P[0, 0] = kf.P[1, 1] = p.kidnap_sigma_m**2
            self._source = "reinit"
            # The velocity stays, and so does a slip episode: while slipping, fixes do not
            # reach the velocity (the accelerometer carries it), so the jump did not
            # spoil it; the wheels meanwhile may lie (a robot put down spins them, and the
            # safety gate's stop for the lost pose makes them skid).
        else:  # pushed: let the next fixes pull the position over
            kf.P[0, 0] += offset[0] ** 2 + p.kidnap_sigma_m**2 / 4
            kf.P[1, 1] += offset[1] ** 2 + p.kidnap_sigma_m**2 / 4
        self._vision.clear()

    def _apply_pose(self, ev: Event, first: bool) -> bool:
        z, r, source = ev.data
        hx = self._kf.x[:3].copy()
        ok, _ = self._update(m.H_POSE, hx, z, r, m.residual_pose, self.params.gate_chi2_pose)
        if ok:
            self._source = source
        return ok

    def _apply_set(self, ev: Event, first: bool) -> bool:
        x, y, th = ev.data
        kf, p = self._kf, self.params
        kf.x[m.X], kf.x[m.Y], kf.x[m.TH] = x, y, th
        kf.P[0:3, :] = 0.0
        kf.P[:, 0:3] = 0.0
        kf.P[0, 0] = kf.P[1, 1] = p.set_pose_sigma_m**2
        kf.P[2, 2] = math.radians(p.set_pose_sigma_deg) ** 2
        self._vision.clear()
        self._gyro_offset = None  # the pose given wins over the gyro's reference
        self._source = "set_pose"
        if first:
            self._kidnap.reset()
        return True

    def _apply_heading(self, ev: Event, first: bool) -> bool:
        (th,) = ev.data
        kf = self._kf
        kf.x[m.TH] = th
        kf.P[m.TH, :] = 0.0
        kf.P[:, m.TH] = 0.0
        kf.P[m.TH, m.TH] = math.radians(self.params.set_pose_sigma_deg) ** 2
        self._gyro_offset = None
        return True

    def _bump(self, ax: float, ay: float, span_s: float = 0.0) -> None:
        """A saturated hit along (ax, ay) m/s² (robot frame) over a sample of ``span_s`` s.

        The reading at the rail is a lower bound of the acceleration, so its velocity change
        (a x span) is added first: a robot shoved from rest moves off at least that fast
        (the part the sensor could not measure is left to the vision fixes: a prior for it
        was measured and left off, docs/FUSION.md). Then the body cannot go on into the
        obstacle (an inelastic collision): the velocity component against the hit goes — a
        robot that drove head-on into a standing one stops rather than bouncing back. What
        else happened is unknown, so the velocity is widened by ``bump_dv_m_s`` per axis.
        """
        kf, norm = self._kf, math.hypot(ax, ay)
        if norm > 0:
            kf.x[m.U] += ax * span_s
            kf.x[m.V] += ay * span_s
            nx, ny = ax / norm, ay / norm
            vn = kf.x[m.U] * nx + kf.x[m.V] * ny
            if vn < 0:
                kf.x[m.U] -= vn * nx
                kf.x[m.V] -= vn * ny
        dv2 = self.params.bump_dv_m_s**2
        kf.P[m.U, m.U] += dv2
        kf.P[m.V, m.V] += dv2
