"""The machinery under :class:`robotd.fusion.ekf.PoseEkf`: filterpy's EKF, prediction with
the turn-rate input, gated and damped updates, and the history + replay of late inputs.

:class:`EkfEngine` owns the state and the event loop; the subclass supplies one
``_apply_<kind>`` handler per input kind. Synchronous and deterministic: no clock reads.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

import robotd.fusion.model as m
from robotd.angles import wrap_angle
from robotd.config.schema import FusionSection
from robotd.field import Grid
from robotd.fusion.accel_zero import AccelZero
from robotd.fusion.history import Event, History, Snapshot
from robotd.fusion.kidnap import KidnapDetector
from robotd.fusion.slip import SlipMonitor, SlipParams
from robotd.fusion.traction import TractionCheck
from robotd.fusion.types import FloatArray, FusionStats
from robotd.fusion.vision import CellFixer
from robotd.fusion.vouch import VouchParams, WheelVouch
from robotd.kinematics import OmniDrive

log = logging.getLogger("robotd.fusion.ekf")

MAX_PREDICT_STEP_S = 0.05  # sub-step longer gaps so the mid-point heading stays accurate
GYRO_STALE_NS = 100_000_000  # no gyro for 0.1 s: the wheels' turn rate turns the heading
ACCEL_STALE_NS = 100_000_000  # no accelerometer for 0.1 s: constant-velocity prediction
GYRO_SATURATION = 0.98  # a rate this close to the full-scale range is clipped: not a reading
# Odometry samples (100 Hz) with not one tick moved before the robot counts as standing:
# the motors take ~0.1 s to spin down, and a wheel creeping under a tick per sample
# still turns the robot slowly. The gyro must agree: within its noise of the bias.
ZUPT_MIN_SAMPLES = 10
ZUPT_MAX_RATE_RAD_S = 0.003  # ~4 sigma of the MPU6050's noise: a slow spin-down is not rest
ZUPT_SIGMA_M_S = 0.005  # at rest: velocity noise (a push while the wheels stand)
ZUPT_SIGMA_RAD_S = 0.0005  # at rest: turn rate noise (0.03 deg/s; motors holding, vibration)
THETA_NOISE_RAD2_PER_S = 1e-8  # keeps P positive definite along θ with a perfect gyro


class _Kf(ExtendedKalmanFilter):  # filterpy ships no type hints: a subclass of Any
    """filterpy's EKF with our nonlinear motion model (``predict_x`` overridden)."""

    def __init__(self) -> None:
        super().__init__(dim_x=m.DIM_X, dim_z=1)
        self.x = np.zeros(m.DIM_X)
        self.dt = 0.0
        self.rate = 0.0  # turn-rate input (rad/s) for the next predict
        self.rate_is_gyro = False  # True: raw gyro, the bias state is subtracted
        self.accel: tuple[float, float] | None = None  # velocity input (m/s², robot frame)

    def predict_x(self, u: Any = 0) -> None:
        m.propagate(self.x, self.dt, self.rate, self.rate_is_gyro, self.F, self.accel)


def _mahalanobis2(y: FloatArray, s: FloatArray) -> float:
    """yᵀ S⁻¹ y; closed forms for 1 and 2 dimensions (the hot paths), NaN if S is singular."""
    if y.size == 1:
        return float(y[0] * y[0] / s[0, 0])
    if y.size == 2:
        a, b, c = float(s[0, 0]), float(s[0, 1]), float(s[1, 1])
        det = a * c - b * b
        y0, y1 = float(y[0]), float(y[1])
        return (c * y0 * y0 - 2.0 * b * y0 * y1 + a * y1 * y1) / det if det > 0 else math.nan
    try:
        return float(y @ np.linalg.solve(s, y))
    except np.linalg.LinAlgError:
        return math.nan


_STAT_NAMES = {
    "odo_f": "odometry", "odo_b": "odometry", "gyro": "gyro", "set": "set_pose", "heading": "set_heading",
    "skid": "traction",
}  # fmt: skip


class EkfEngine:
    """State, prediction, updates and history; see the module docstring.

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
        self.gyro_limit_rad_s = GYRO_SATURATION * math.radians(gyro_range_dps)
        self.stats = FusionStats()
        self._kf = _Kf()
        self._kf.x[:] = (x0, y0, wrap_angle(theta0), 0.0, 0.0, 0.0, 1.0, 1.0)
        sig = params.init_sigma_m
        self._kf.P = np.diag(
            [sig**2, sig**2, math.radians(params.init_sigma_deg) ** 2, 1.0, 1.0,
             params.gyro_bias_sigma_rad_s**2, params.odo_scale_sigma**2,
             params.odo_scale_sigma**2]
        )  # fmt: skip
        self._h_odo3 = np.zeros((3, m.DIM_X))
        self._h_odo2 = np.zeros((2, m.DIM_X))
        # Turn-rate inputs: latest raw gyro and latest wheel turn rate, as (t_ns, rad/s).
        self._gyro_in: tuple[int, float] | None = None
        self._wheel_in: tuple[int, float] | None = None
        self._accel_in: tuple[int, float, float] | None = None  # (t_ns, a_x, a_y m/s²)
        self._still = 0  # consecutive odometry samples without a tick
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
        self._skid_at: int | None = None  # a skid's start found by the last odometry sample
        self._q = np.zeros((m.DIM_X, m.DIM_X))
        self._t_ns: int | None = None
        # Bookkeeping carried in snapshots: distance driven (m), last gyro-heading use,
        # last source, and per vision source (time, distance) of its last accepted fix.
        self._odometer = np.zeros(2)  # |Δx_f|, |Δy_f| driven, per axis
        self._gyro_offset: float | None = None  # wrap_angle(gyro heading − θ) at the last sample
        self._source = "init"
        self._vision: dict[str, tuple[int, FloatArray]] = {}
        # The newest CNN fix's capture time and position (m), accepted or not: a line fix
        # taken while the filter is unsure must agree with it (vision_fix._apply_line_fix).
        self._last_cnn: tuple[int, FloatArray] | None = None
        self._fixer = CellFixer()
        # Cell-level fixes have errors that repeat along rows and columns; through the
        # position-heading correlation they would steer the heading (and the gyro bias and
        # turn scale) that the gyro knows far better: those gain rows are zero.
        self._vision_damp = np.ones(m.DIM_X)
        self._vision_damp[[m.TH, m.BIAS, m.CW]] = 0.0
        # While slipping, cell-level fixes leave the velocity alone (vision_fix._apply_pos).
        self._vision_damp_slip = self._vision_damp.copy()
        self._vision_damp_slip[[m.U, m.V]] = 0.0
        # Line fixes (robotd.vision.linefit) are precise enough to measure the velocity a
        # clipped hit left wrong, while slipping (the vision damping: full velocity rows);
        # with grip the wheels measure it better, and a 5 cm fix taken while the velocity is
        # uncertain (odometry late on a loaded machine) would kick it by tenths of a m/s
        # (coupled always, the markers HIL test failed 3 times in 9: docs/FUSION.md).
        self._line_damp_slip = self._vision_damp
        self._line_damp_grip = self._vision_damp_slip
        # Odometry's turn row re-estimates the gyro bias (above all at rest); through the
        # bias-heading correlation it also rewrites the heading as if the new bias had held
        # since the last correction. ``odo_heading_coupling`` < 1 damps that rewrite.
        self._odo_damp = np.ones(m.DIM_X)
        self._odo_damp[m.TH] = params.odo_heading_coupling
        self._history = History(int(params.history_s * 1e9), self._snapshot(0))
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

    @property
    def t_ns(self) -> int | None:
        """Time of the live state (None before the first input)."""
        return self._t_ns

    @property
    def state(self) -> FloatArray:
        """A copy of the full state vector (see :mod:`robotd.fusion.model`)."""
        return np.array(self._kf.x, dtype=np.float64)

    @property
    def covariance(self) -> FloatArray:
        """A copy of the full 7x7 covariance."""
        return np.array(self._kf.P, dtype=np.float64)

    # ---------------------------------------------------------------- machinery

    def _snapshot(self, t_ns: int) -> Snapshot:
        aux = (
            self._odometer.copy(), self._gyro_offset, self._source, tuple(self._vision.items()),
            self._gyro_in, self._wheel_in, self._still, self._accel_in, self._slip.state(),
            self._accel_zero.state(), self._vouch.state(),
        )  # fmt: skip
        return Snapshot(t_ns, self._kf.x.copy(), self._kf.P.copy(), aux)

    def _restore(self, snap: Snapshot) -> None:
        self._kf.x = snap.x.copy()
        self._kf.P = snap.p.copy()
        self._t_ns = snap.t_ns
        (odo, self._gyro_offset, self._source, vis, self._gyro_in, self._wheel_in, self._still,
         self._accel_in, slip, zero, vouch) = snap.aux  # fmt: skip
        self._slip.restore(slip)
        self._vouch.restore(vouch)
        self._accel_zero.restore(zero)
        self._odometer = odo.copy()
        self._vision = dict(vis)

    def _add(self, kind: str, t_ns: int, data: tuple[Any, ...]) -> bool:
        t_ns = int(t_ns)
        hist = self._history
        if self._t_ns is None:
            self._t_ns = t_ns
            hist.base = self._snapshot(t_ns)
        if hist.too_old(t_ns):
            self.stats.too_old += 1
            return False
        event = Event(t_ns, hist.next_seq(), kind, data)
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

    def _process_noise(self, x: FloatArray, dt: float, accel_input: bool = False) -> FloatArray:
        p = self.params
        q = self._q
        travelled = math.hypot(x[m.U], x[m.V]) * dt
        q[m.X, m.X] = q[m.Y, m.Y] = (
            p.drift_floor_m_per_sqrt_s**2 * dt + p.drift_sigma_m_per_sqrt_m**2 * travelled
        )
        # Gyro white noise integrated over the step, as noise on the heading input.
        q[m.TH, m.TH] = THETA_NOISE_RAD2_PER_S * dt + (p.gyro_sigma_rad_s * dt) ** 2
        # With the accelerometer as the input only its errors (noise, offset, tilt) are
        # unknown; without it, every acceleration the robot makes is.
        sa = p.accel_input_sigma_m_s2 if accel_input else p.accel_sigma_m_s2
        q[m.U, m.U] = q[m.V, m.V] = sa * sa * dt
        q[m.BIAS, m.BIAS] = p.gyro_bias_walk_rad_s_per_sqrt_s**2 * dt
        q[m.CV, m.CV] = q[m.CW, m.CW] = p.odo_scale_walk_per_sqrt_s**2 * dt
        return q

    def _gyro_segment_rate(self, ev: Event) -> float | None:
        """For a gyro sample, the mean raw rate over the segment since the last event.

        Samples are instants; holding each one until the next lags the heading by half a
        sample period while turning harder. The segment (a, t_k+1] ending at the new
        sample gets the mean of the straight line between the two samples instead.
        """
        prev = self._gyro_in
        if ev.kind != "gyro" or prev is None or self._t_ns is None:
            return None
        rate = ev.data[0]
        span = ev.t_ns - prev[0]
        if not (math.isfinite(rate) and abs(rate) < self.gyro_limit_rad_s) or not (
            0 < span <= GYRO_STALE_NS
        ):
            return None
        a = max(self._t_ns, prev[0])
        f = ((a - prev[0]) + span) / (2.0 * span)
        return prev[1] + (rate - prev[1]) * f

    def _predict(self, t_ns: int, gyro_rate: float | None = None) -> None:
        """Advance to ``t_ns``; ``gyro_rate`` overrides the held raw-gyro input if given."""
        assert self._t_ns is not None
        remaining = (t_ns - self._t_ns) / 1e9
        kf = self._kf
        if gyro_rate is not None:
            kf.rate, kf.rate_is_gyro = gyro_rate, True
        else:
            kf.rate, kf.rate_is_gyro = self._rate_input(
                self._t_ns, self._gyro_in, self._wheel_in, kf.x
            )
        # The accelerometer drives the velocity only while the wheels are not trusted
        # (a bump or slip episode); otherwise odometry measures it far better.
        kf.accel = self._accel_input(self._t_ns, self._accel_in) if self._slip.active else None
        while remaining > 0.0:
            dt = min(remaining, MAX_PREDICT_STEP_S)
            vx, vy = m.field_velocity(kf.x)
            self._odometer += (abs(vx) * dt, abs(vy) * dt)
            kf.Q = self._process_noise(kf.x, dt, kf.accel is not None)
            kf.dt = dt
            kf.predict()
            remaining -= dt
        if t_ns > self._t_ns:
            self._t_ns = t_ns

    @staticmethod
    def _accel_input(
        t_ns: int, accel_in: tuple[int, float, float] | None
    ) -> tuple[float, float] | None:
        """The accelerometer velocity input at ``t_ns`` if fresh (m/s², robot frame), else None."""
        if accel_in is not None and t_ns - accel_in[0] <= ACCEL_STALE_NS:
            return (accel_in[1], accel_in[2])
        return None

    @staticmethod
    def _rate_input(
        t_ns: int, gyro_in: tuple[int, float] | None, wheel_in: tuple[int, float] | None,
        x: FloatArray,
    ) -> tuple[float, bool]:  # fmt: skip
        """The turn-rate input at ``t_ns``: (raw gyro, True) if fresh, else (wheels / c_w, False)."""
        if gyro_in is not None and t_ns - gyro_in[0] <= GYRO_STALE_NS:
            return gyro_in[1], True
        if wheel_in is not None:
            return wheel_in[1] / max(float(x[m.CW]), 0.5), False
        return 0.0, False

    def _update(
        self, h: FloatArray, hx: FloatArray, z: FloatArray, r: FloatArray, residual: Any,
        gate: float | None, r_gate: FloatArray | None = None, damp: FloatArray | None = None,
    ) -> tuple[bool, FloatArray]:  # fmt: skip
        """Gate on ``r_gate`` (default ``r``), then update with ``r``; returns (accepted, y).

        ``h`` is the measurement Jacobian at the current state and ``hx`` the predicted
        measurement (filterpy calls them back through the two lambdas). ``damp``: per-state
        factors on the Kalman gain (see :meth:`_damped_update`).
        """
        kf = self._kf
        y = residual(z, hx)
        if gate is not None:
            s = h @ kf.P @ h.T + (r if r_gate is None else r_gate)
            d2 = _mahalanobis2(y, s)
            if not d2 <= gate:  # also refuses NaN
                return False, y
        if damp is None:
            kf.update(z, lambda _x: h, lambda _x: hx, R=r, residual=residual)
        else:
            self._damped_update(h, y, r, damp)
        kf.x[m.TH] = wrap_angle(kf.x[m.TH])
        kf.P = 0.5 * (kf.P + kf.P.T)
        return True, y

    def _damped_update(self, h: FloatArray, y: FloatArray, r: FloatArray, damp: FloatArray) -> None:
        """A Kalman update whose gain rows are scaled by ``damp`` (0: the state is only
        *considered*, as in a Schmidt-Kalman filter, 1: a full update).

        The Joseph form keeps P right for any gain, so the damped states keep their
        (honest) uncertainty instead of being shrunk by an update they did not take.
        """
        kf = self._kf
        pht = kf.P @ h.T
        s = h @ pht + r
        k = pht @ np.linalg.inv(s) * damp[:, None]
        kf.x = kf.x + k @ y
        i_kh = np.eye(m.DIM_X) - k @ h
        kf.P = i_kh @ kf.P @ i_kh.T + k @ r @ k.T
        kf.K, kf.S, kf.y = k, s, y

    def _widen_velocity_to(self, miss: FloatArray) -> None:
        """Let the wheels take the velocity over at once: its variance per robot axis at
        least the square of their miss ``miss`` (u, v, m/s) — a slip episode ended."""
        p = self._kf.P
        for i, yi in ((m.U, miss[0]), (m.V, miss[1])):
            p[i, i] = max(p[i, i], yi * yi)

    def _apply(self, ev: Event, *, first: bool) -> None:
        self._predict(ev.t_ns, self._gyro_segment_rate(ev))
        handler = getattr(self, "_apply_" + ev.kind)
        accepted = handler(ev, first)
        if first:
            ev.accepted = accepted
            self.stats.count(_STAT_NAMES.get(ev.kind) or ev.data[-1], accepted)
