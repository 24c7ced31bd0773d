"""What moves or re-seeds the pose: the kidnap / push answer, marker poses, ``set_pose``,
``set_heading``, and the velocity after a bump (:class:`Resets`, one per filter)."""

from __future__ import annotations

import math

import numpy as np

import robotd.fusion.model as m
from robotd.config.schema import FusionSection
from robotd.fusion.kalman import Kalman
from robotd.fusion.kidnap import KidnapDetector
from robotd.fusion.measurements import PoseFix, SetHeading, SetPose
from robotd.fusion.state import Bookkeeping


class Resets:
    """The pose resets of :class:`robotd.fusion.ekf.PoseEkf`; see the methods.

    Args:
        params: the ``[fusion]`` config section.
        kalman: the filter's state and covariance.
        book: the bookkeeping (source, vision marks, gyro offset are reset here).
        kidnap: the kidnap test, forgotten on ``set_pose``.
    """

    def __init__(
        self, params: FusionSection, kalman: Kalman, book: Bookkeeping, kidnap: KidnapDetector
    ) -> None:
        self.params = params
        self._kalman = kalman
        self._book = book
        self._kidnap = kidnap

    def shift(self, offset: tuple[float, float]) -> None:
        """Answer a consistent vision offset (m, field frame): move by it if large
        (kidnapped), else widen P so that the next fixes pull the position over (pushed)."""
        k, p = self._kalman, self.params
        if math.hypot(*offset) >= p.kidnap_shift_m:
            k.x[m.X] += offset[0]
            k.x[m.Y] += offset[1]
            k.P[0:2, :] = 0.0
            k.P[:, 0:2] = 0.0
            k.P[0, 0] = k.P[1, 1] = p.kidnap_sigma_m**2
            self._book.source = "reinit"
            # The velocity stays, and so does a slip episode: while slipping, fixes do not
            # reach the velocity (the accelerometer carries it), so the jump did not
            # spoil it; the wheels meanwhile may lie (a robot put down spins them, and the
            # safety gate's stop for the lost pose makes them skid).
        else:  # pushed: let the next fixes pull the position over
            k.P[0, 0] += offset[0] ** 2 + p.kidnap_sigma_m**2 / 4
            k.P[1, 1] += offset[1] ** 2 + p.kidnap_sigma_m**2 / 4
        self._book.vision.clear()

    def apply_pose(self, fix: PoseFix) -> bool:
        """A marker pose: gated with ``gate_chi2_pose``, the yaw residual wrapped."""
        k = self._kalman
        z = np.array([fix.x_m, fix.y_m, fix.theta_rad], dtype=np.float64)
        ok, _ = k.gated_update(
            m.H_POSE, k.x[:3].copy(), z, fix.cov, m.residual_pose, self.params.gate_chi2_pose
        )
        if ok:
            self._book.source = fix.source
        return ok

    def set_pose(self, cmd: SetPose, first: bool) -> bool:
        """The pose given, uncertain by ``set_pose_sigma_*``; the vision marks, the gyro's
        heading reference and (first time) the kidnap test start over."""
        k, p = self._kalman, self.params
        k.x[m.X], k.x[m.Y], k.x[m.TH] = cmd.x_m, cmd.y_m, cmd.theta_rad
        k.P[0:3, :] = 0.0
        k.P[:, 0:3] = 0.0
        k.P[0, 0] = k.P[1, 1] = p.set_pose_sigma_m**2
        k.P[2, 2] = math.radians(p.set_pose_sigma_deg) ** 2
        book = self._book
        book.vision.clear()
        book.gyro_offset = None  # the pose given wins over the gyro's reference
        book.source = "set_pose"
        if first:
            self._kidnap.reset()
        return True

    def set_heading(self, cmd: SetHeading) -> bool:
        """The heading given, uncertain by ``set_pose_sigma_deg``; the position stays."""
        k = self._kalman
        k.x[m.TH] = cmd.theta_rad
        k.P[m.TH, :] = 0.0
        k.P[:, m.TH] = 0.0
        k.P[m.TH, m.TH] = math.radians(self.params.set_pose_sigma_deg) ** 2
        self._book.gyro_offset = None
        return True

    def bump(self, ax: float, ay: float, span_s: float = 0.0) -> None:
        """A saturated hit along (ax, ay) m/s² (robot frame) over a sample of ``span_s`` s.

        The reading at the rail is a lower bound of the acceleration, so its velocity change
        (a x span) is added first: a robot shoved from rest moves off at least that fast
        (the part the sensor could not measure is left to the vision fixes: a prior for it
        was measured and left off, docs/FUSION.md). Then the body cannot go on into the
        obstacle (an inelastic collision): the velocity component against the hit goes — a
        robot that drove head-on into a standing one stops rather than bouncing back. What
        else happened is unknown, so the velocity is widened by ``bump_dv_m_s`` per axis.
        """
        k, norm = self._kalman, math.hypot(ax, ay)
        x = k.x
        if norm > 0:
            x[m.U] += ax * span_s
            x[m.V] += ay * span_s
            nx, ny = ax / norm, ay / norm
            vn = x[m.U] * nx + x[m.V] * ny
            if vn < 0:
                x[m.U] -= vn * nx
                x[m.V] -= vn * ny
        dv2 = self.params.bump_dv_m_s**2
        k.P[m.U, m.U] += dv2
        k.P[m.V, m.V] += dv2
