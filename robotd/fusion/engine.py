"""The machinery under :class:`robotd.fusion.ekf.PoseEkf`: prediction with the turn-rate
input, the history + replay of late inputs, snapshots, and the dispatch of each input to
the update for its kind.

:class:`EkfEngine` owns the parts — the Kalman state (robotd.fusion.kalman), the
bookkeeping (robotd.fusion.state), the slip monitor, wheel vouch, accelerometer zero,
traction check, kidnap test and CNN cell fixer — and the per-kind updates, which get
the parts they use when they are made: :class:`robotd.fusion.gyro.GyroUpdate`,
:class:`robotd.fusion.odometry.OdometryUpdate`,
:class:`robotd.fusion.vision_fix.VisionFixes` and :class:`robotd.fusion.resets.Resets`.
Synchronous and deterministic: no clock reads.
"""

from __future__ import annotations

import logging
import math
from typing import assert_never

import numpy as np

import robotd.fusion.model as m
from robotd.config.schema import FusionSection
from robotd.field import Grid
from robotd.fusion.accel_zero import AccelZero
from robotd.fusion.gyro import GyroUpdate
from robotd.fusion.history import Event, History
from robotd.fusion.kalman import Kalman
from robotd.fusion.kidnap import KidnapDetector
from robotd.fusion.measurements import (
    FieldOdometrySample,
    GyroSample,
    HeadingModFix,
    LineFix,
    Measurement,
    OdometrySample,
    PoseFix,
    PositionFix,
    SetHeading,
    SetPose,
    SkidStart,
)
from robotd.fusion.odometry import OdometryUpdate
from robotd.fusion.resets import Resets
from robotd.fusion.slip import SlipMonitor, SlipParams
from robotd.fusion.state import (
    GYRO_STALE_NS,
    Bookkeeping,
    Snapshot,
    accel_input,
    rate_input,
)
from robotd.fusion.traction import TractionCheck
from robotd.fusion.types import FloatArray, FusionStats, PoseEstimate
from robotd.fusion.vision import CellFixer
from robotd.fusion.vision_fix import VisionFixes
from robotd.fusion.vouch import VouchParams, WheelVouch
from robotd.kinematics import OmniDrive

log = logging.getLogger("robotd.fusion.ekf")

MAX_PREDICT_STEP_S = 0.05  # sub-step longer gaps so the mid-point heading stays accurate


class EkfEngine:
    """Parts, prediction, dispatch and history; see the module docstring.

    Args: as :class:`robotd.fusion.ekf.PoseEkf`.
    """

    def __init__(
        self,
        params: FusionSection,
        drive: OmniDrive,
        *,
        x0: float = 3.375,
        y0: float = 4.5,
        theta0: float = math.pi / 2,
        gyro_range_dps: float = 2000.0,
    ) -> None:
        self.params = params
        self.drive = drive
        self.stats = FusionStats()
        self._kalman = Kalman(params, x0, y0, theta0)
        self._book = Bookkeeping()
        self._t_ns: int | None = None
        self._slip = SlipMonitor(
            SlipParams(
                chi2=params.slip_chi2, start_samples=params.slip_start_samples,
                agree_m_s=params.slip_agree_m_s, end_samples=params.slip_end_samples,
                max_s=params.slip_max_s, bump_dv_m_s=params.bump_dv_m_s,
            )
        )  # fmt: skip
        # Fixes that vouch for the wheels end an episode whose velocity went wrong.
        self._vouch = WheelVouch(VouchParams(agree_m_s=params.slip_vouch_m_s or 1.0))  # 0: unused
        self._accel_zero = AccelZero()  # the accelerometer's zero, learned against the wheels
        # Skids without a hit (arrival order, not replayed); None when switched off.
        self._traction = (
            TractionCheck(params.traction_window_s, params.traction_threshold_m_s)
            if params.traction_threshold_m_s > 0 else None
        )  # fmt: skip
        self._kidnap = KidnapDetector(
            window_s=params.kidnap_window_s,
            min_rejects=params.kidnap_min_rejects,
            reject_frac=params.kidnap_reject_frac,
            spread_m=params.kidnap_spread_m,
            min_offset_m=params.push_min_offset_m,
            shift_m=params.kidnap_shift_m,
            mirror_center=(Grid().width_m / 2, Grid().height_m / 2),
            slip_factor=params.kidnap_slip_factor,
        )
        self._fixer = CellFixer()
        k, book, stats = self._kalman, self._book, self.stats
        self._resets = Resets(params, k, book, self._kidnap)
        self._gyro = GyroUpdate(
            params, gyro_range_dps, k, book, slip=self._slip, accel_zero=self._accel_zero,
            traction=self._traction, resets=self._resets, stats=stats,
        )  # fmt: skip
        self._odometry = OdometryUpdate(
            params, drive.l, k, book, slip=self._slip, vouch=self._vouch,
            accel_zero=self._accel_zero, traction=self._traction, stats=stats,
        )  # fmt: skip
        self._fixes = VisionFixes(
            params, k, book, slip=self._slip, vouch=self._vouch, kidnap=self._kidnap,
            resets=self._resets, stats=stats,
        )  # fmt: skip
        self._history = History(int(params.history_s * 1e9), self._snapshot(0))

    @property
    def t_ns(self) -> int | None:
        """Time of the live state (None before the first input)."""
        return self._t_ns

    @property
    def state(self) -> FloatArray:
        """A copy of the full state vector (see :mod:`robotd.fusion.model`)."""
        return np.array(self._kalman.x, dtype=np.float64)

    @property
    def covariance(self) -> FloatArray:
        """A copy of the full covariance."""
        return np.array(self._kalman.P, dtype=np.float64)

    def predict_to(self, t_ns: int) -> None:
        """Advance the live state to ``t_ns`` by the motion model alone (no-op if not later)."""
        if self._t_ns is None:
            self._t_ns = t_ns
            self._history.base = self._snapshot(t_ns)
        self._predict(t_ns)

    def estimate(self, t_ns: int | None = None) -> PoseEstimate:
        """The pose at ``t_ns`` (default: the live state's time), without changing the filter."""
        live = self._t_ns if self._t_ns is not None else 0
        k, book = self._kalman, self._book
        if t_ns is None or t_ns == live:
            x, p, t = k.x, k.P, live
        else:
            snap = (
                self._snapshot(live) if t_ns > live else self._history.snapshot_at_or_before(t_ns)
            )
            x, p, t = snap.x.copy(), snap.p.copy(), t_ns
            f = np.eye(m.DIM_X)
            dt = max(0.0, (t_ns - snap.t_ns) / 1e9)
            rate, is_gyro = rate_input(snap.t_ns, snap.gyro_in, snap.wheel_in, x)
            acc = (
                accel_input(snap.t_ns, snap.accel_t_ns, snap.accel_m_s2)
                if snap.slip.active
                else None
            )
            m.propagate(x, dt, rate, is_gyro, f, acc)
            p = f @ p @ f.T + k.process_noise(snap.x, dt, acc is not None)
        vx, vy = m.field_velocity(x)
        rate, is_gyro = rate_input(t, book.gyro_in, book.wheel_in, x)
        om = rate - float(x[m.BIAS]) if is_gyro else rate
        return PoseEstimate(
            t_ns=t, x=float(x[m.X]), y=float(x[m.Y]), theta=float(x[m.TH]), vx=vx, vy=vy,
            omega=om, cov3=p[:3, :3].copy(), source=book.source, gyro_bias=float(x[m.BIAS]),
        )  # fmt: skip

    # ---------------------------------------------------------------- machinery

    def _snapshot(self, t_ns: int) -> Snapshot:
        b, k = self._book, self._kalman
        # Positional, in field order: keywords cost 0.7 µs an event, a few % of an update.
        return Snapshot(
            t_ns, k.x.copy(), k.P.copy(),
            b.gyro_in, b.wheel_in, b.accel_t_ns, b.accel_m_s2, b.still, b.odometer.copy(),
            b.gyro_offset, b.source, dict(b.vision),
            self._slip.state(), self._accel_zero.state(), self._vouch.state(),
        )  # fmt: skip

    def _restore(self, snap: Snapshot) -> None:
        k, b = self._kalman, self._book
        k.x = snap.x.copy()
        k.P = snap.p.copy()
        self._t_ns = snap.t_ns
        b.gyro_in, b.wheel_in, b.still = snap.gyro_in, snap.wheel_in, snap.still
        b.accel_t_ns, b.accel_m_s2 = snap.accel_t_ns, snap.accel_m_s2
        b.odometer = snap.odometer.copy()
        b.gyro_offset, b.source, b.vision = snap.gyro_offset, snap.source, dict(snap.vision)
        self._slip.restore(snap.slip)
        self._accel_zero.restore(snap.accel_zero)
        self._vouch.restore(snap.vouch)

    def _add(self, meas: Measurement) -> bool:
        """Apply ``meas`` at its capture time (history + replay); True when accepted."""
        t_ns = meas.t_ns
        hist = self._history
        if self._t_ns is None:
            self._t_ns = t_ns
            hist.base = self._snapshot(t_ns)
        if hist.too_old(t_ns):
            self.stats.too_old += 1
            return False
        event = Event(t_ns, hist.next_seq(), meas)
        i = hist.insert(event)
        last = len(hist) - 1
        if i < last or t_ns < self._t_ns:
            self._restore(hist.snapshot_before(i))
        if i < last:
            self.stats.replays += 1
            self.stats.replayed_events += last - i
        for j in range(i, last + 1):
            self._apply(hist.events[j], first=j == i)
            hist.record(self._snapshot(hist.events[j].t_ns))
        hist.prune()
        return event.accepted

    def _add_odometry(self, sample: OdometrySample | FieldOdometrySample) -> bool:
        """:meth:`_add` an odometry sample, then a skid the traction check found on it
        (a slip episode from the skid's start: history + replay)."""
        ok = self._add(sample)
        start = self._odometry.take_skid()
        if start is not None:
            self._add(SkidStart(start))
        return ok

    def _apply(self, ev: Event, *, first: bool) -> None:
        meas = ev.measurement
        self._predict(ev.t_ns, self._gyro_segment_rate(meas))
        match meas:
            case GyroSample():
                accepted = self._gyro.apply(meas, first)
            case OdometrySample():
                accepted = self._odometry.apply_wheels(meas, first)
            case FieldOdometrySample():
                accepted = self._odometry.apply_field(meas, first)
            case PositionFix():
                accepted = self._fixes.apply_position(meas, ev, first)
            case LineFix():
                accepted = self._fixes.apply_line(meas)
            case HeadingModFix():
                accepted = self._fixes.apply_heading_mod(meas)
            case PoseFix():
                accepted = self._resets.apply_pose(meas)
            case SetPose():
                accepted = self._resets.set_pose(meas, first)
            case SetHeading():
                accepted = self._resets.set_heading(meas)
            case SkidStart():
                accepted = self._odometry.apply_skid(meas, first)
            case _:
                assert_never(meas)
        if first:
            ev.accepted = accepted
            self.stats.count(meas.stats_key, accepted)

    def _gyro_segment_rate(self, meas: Measurement) -> float | None:
        """For a gyro sample, the mean raw rate over the segment since the last event.

        Samples are instants; holding each one until the next lags the heading by half a
        sample period while turning harder. The segment (a, t_k+1] ending at the new
        sample gets the mean of the straight line between the two samples instead.
        """
        prev = self._book.gyro_in
        if not isinstance(meas, GyroSample) or prev is None or self._t_ns is None:
            return None
        rate = meas.rate_rad_s
        span = meas.t_ns - prev.t_ns
        if not self._gyro.usable(rate) or not (0 < span <= GYRO_STALE_NS):
            return None
        a = max(self._t_ns, prev.t_ns)
        f = ((a - prev.t_ns) + span) / (2.0 * span)
        return prev.rate_rad_s + (rate - prev.rate_rad_s) * f

    def _predict(self, t_ns: int, gyro_rate: float | None = None) -> None:
        """Advance to ``t_ns``; ``gyro_rate`` overrides the held raw-gyro input if given."""
        assert self._t_ns is not None
        remaining = (t_ns - self._t_ns) / 1e9
        k, book = self._kalman, self._book
        if gyro_rate is not None:
            rate, is_gyro = gyro_rate, True
        else:
            rate, is_gyro = rate_input(self._t_ns, book.gyro_in, book.wheel_in, k.x)
        # The accelerometer drives the velocity only while the wheels are not trusted
        # (a bump or slip episode); otherwise odometry measures it far better.
        accel = (
            accel_input(self._t_ns, book.accel_t_ns, book.accel_m_s2) if self._slip.active else None
        )
        while remaining > 0.0:
            dt = min(remaining, MAX_PREDICT_STEP_S)
            vx, vy = m.field_velocity(k.x)
            book.odometer += (abs(vx) * dt, abs(vy) * dt)
            k.predict_step(dt, rate, is_gyro, accel)
            remaining -= dt
        if t_ns > self._t_ns:
            self._t_ns = t_ns
