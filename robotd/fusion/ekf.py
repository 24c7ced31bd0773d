"""PoseEkf: filterpy's ExtendedKalmanFilter over odometry, gyro and vision (issue 7).

State and frames are in :mod:`robotd.fusion.model`. Sources:

- wheel odometry -> body velocities (u, v, ω) through the least-squares inverse of
  eq. 4-5 (:meth:`PoseEkf.update_wheels`) or as field-frame velocity
  (:meth:`PoseEkf.update_odometry`, turned into the body frame with eq. 3). The
  position follows by integrating the body velocity; its process noise grows with the
  distance driven (slip), which is what lets vision correct drift honestly;
- gyro rate (reads ω + bias; the bias is a state) and, now and then, an integrated
  gyro heading;
- CNN position fixes with their reported covariance, floored, and inflated for the
  errors that repeat while the robot stays in one cell (see :meth:`update_position`);
  Mahalanobis-gated so that a wrong cell is refused;
- marker poses (x, y, yaw) with their covariance, gated, the yaw wrapped;
- ``set_pose``.

Every input carries its capture time; late inputs are applied at that time by
history + replay (:mod:`robotd.fusion.history`). Persistent, self-consistent vision
disagreement re-initialises the position (:mod:`robotd.fusion.kidnap`). The class is
synchronous and deterministic: it never reads a clock.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from robotd.config.schema import Config, FusionSection
from robotd.fusion import model as m
from robotd.fusion.history import Event, History, Snapshot
from robotd.fusion.kidnap import KidnapDetector
from robotd.fusion.types import FloatArray, FusionStats, PoseEstimate
from robotd.fusion.vision import CellFixer
from robotd.kinematics import OmniDrive

log = logging.getLogger(__name__)

MAX_PREDICT_STEP_S = 0.05  # sub-step longer gaps so the mid-point heading stays accurate
GYRO_STALE_NS = 100_000_000  # no gyro for 0.1 s: the wheels' turn rate turns the heading
GYRO_SATURATION = 0.98  # a rate this close to the full-scale range is clipped: not a reading
# Odometry samples (100 Hz) with not one tick moved before the robot counts as standing:
# the motors take ~0.1 s to spin down, and a wheel creeping under a tick per sample
# still turns the robot slowly. The gyro must agree (well under a degree per second).
ZUPT_MIN_SAMPLES = 10
ZUPT_MAX_RATE_RAD_S = 0.01
ZUPT_SIGMA_M_S = 0.005  # at rest: velocity noise (a push while the wheels stand)
ZUPT_SIGMA_RAD_S = 0.001  # at rest: turn rate noise (0.06 deg/s; motors holding, vibration)
THETA_NOISE_RAD2_PER_S = 1e-8  # keeps P positive definite along θ with a perfect gyro


class _Kf(ExtendedKalmanFilter):  # filterpy ships no type hints: a subclass of Any
    """filterpy's EKF with our nonlinear motion model (DESIGN.md section 8)."""

    def __init__(self) -> None:
        super().__init__(dim_x=m.DIM_X, dim_z=1)
        self.x = np.zeros(m.DIM_X)
        self.dt = 0.0
        self.rate = 0.0  # turn-rate input (rad/s) for the next predict
        self.rate_is_gyro = False  # True: raw gyro, the bias state is subtracted

    def predict_x(self, u: Any = 0) -> None:
        m.propagate(self.x, self.dt, self.rate, self.rate_is_gyro, self.F)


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
}  # fmt: skip


class PoseEkf:
    """Pose filter; see the module docstring. All ``t_ns`` are ``time.monotonic_ns()`` ints.

    Args:
        params: the ``[fusion]`` config section.
        drive: wheel geometry, for :meth:`update_wheels`.
        gyro_range_dps: the gyro's full-scale range; samples at the rail are refused.
        x0, y0, theta0: initial pose (m, m, rad), uncertain by ``init_sigma_*``.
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
        self._kf.x[:] = (x0, y0, m.wrap(theta0), 0.0, 0.0, 0.0, 1.0, 1.0)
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
        self._still = 0  # consecutive odometry samples without a tick
        self._q = np.zeros((m.DIM_X, m.DIM_X))
        self._t_ns: int | None = None
        # Bookkeeping carried in snapshots: distance driven (m), last gyro-heading use,
        # last source, and per vision source (time, distance) of its last accepted fix.
        self._odometer = np.zeros(2)  # |Δx_f|, |Δy_f| driven, per axis
        self._gyro_offset: float | None = None  # wrap(gyro heading − θ) at the last sample
        self._source = "init"
        self._vision: dict[str, tuple[int, FloatArray]] = {}
        self._fixer = CellFixer()
        # Cell-level fixes have errors that repeat along rows and columns; through the
        # position-heading correlation they would steer the heading (and the gyro bias and
        # turn scale) that the gyro knows far better. Those gain rows are damped.
        self._vision_damp = np.ones(m.DIM_X)
        self._vision_damp[[m.TH, m.BIAS, m.CW]] = params.vision_heading_coupling
        self._history = History(int(params.history_s * 1e9), self._snapshot(0))
        self._kidnap = KidnapDetector(
            window_s=params.kidnap_window_s,
            min_rejects=params.kidnap_min_rejects,
            reject_frac=params.kidnap_reject_frac,
            spread_m=params.kidnap_spread_m,
            min_offset_m=params.push_min_offset_m,
            shift_m=params.kidnap_shift_m,
        )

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
        return self._add("odo_f", t_ns, (float(vx_f), float(vy_f), float(omega)))

    def update_wheels(self, t_ns: int, wheel_rad_s: FloatArray) -> bool:
        """Wheel angular speeds (rad/s, one per wheel) measured at ``t_ns``.

        Uses the least-squares inverse of eq. 4-5; the wheels' disagreement with a rigid
        motion (a slip cue) widens the measurement noise. Raises ValueError for a wrong
        number of wheels.
        """
        w = np.asarray(wheel_rad_s, dtype=np.float64).reshape(-1)
        body = self.drive.body_velocity_robot(w)
        slip = self.drive.residual(w) * float(np.mean(self.drive.r))
        return self._add("odo_b", t_ns, (float(body[0]), float(body[1]), float(body[2]), slip))

    def update_gyro(self, t_ns: int, rate_rad_s: float, heading_rad: float | None = None) -> bool:
        """A gyro sample: turn rate dθ/dt (rad/s, CCW positive, bias included) at ``t_ns``.

        ``heading_rad`` (eq. 7's θ_f from the heading estimator) is the same gyro
        integrated, so between button presses it carries no information the rate does
        not; it is used (a) while the filter's own heading is less certain than
        ``gyro_heading_sigma_deg`` (start-up), and (b) when it jumps against the filter by
        more than ``gyro_heading_jump_deg`` between two samples — the heading-offset
        button (θ_o changed): the filter's heading is then re-referenced to it. Returns
        True when applied (False for a gated garbage rate or a too-old sample).
        """
        h = None if heading_rad is None else float(heading_rad)
        return self._add("gyro", t_ns, (float(rate_rad_s), h))

    def update_position(self, t_ns: int, xy: Any, cov2: Any, source: str = "cnn") -> bool:
        """A vision position fix (m, field frame) with its 2x2 covariance (m²), captured at ``t_ns``.

        Returns True when accepted, False when the Mahalanobis gate refused it (or it is
        older than the history). Raises ValueError for a malformed ``xy``/``cov2``.
        """
        z = np.asarray(xy, dtype=np.float64).reshape(-1)
        r = np.asarray(cov2, dtype=np.float64)
        if (
            z.shape != (2,)
            or r.shape != (2, 2)
            or not (np.all(np.isfinite(z)) and np.all(np.isfinite(r)))
        ):
            raise ValueError(
                f"position fix needs finite xy (2,) and cov2 (2, 2); got {xy!r}, {cov2!r}"
            )
        return self._add("pos", t_ns, (z, 0.5 * (r + r.T), source))

    def update_cnn(self, t_ns: int, probs: Any, source: str = "cnn") -> bool:
        """A CNN result (class probabilities over the grid) for a frame captured at ``t_ns``.

        Fuses the local mode with its local covariance (:mod:`robotd.fusion.vision`);
        a result whose 3 x 3 neighbourhood holds less than ``vision_min_p_local`` of the
        probability is not used (counted as rejected). Returns True when accepted.
        """
        fix = self._fixer(probs)
        if fix.p_local < self.params.vision_min_p_local:
            self.stats.count(source, False)
            self.stats.unsure += 1
            return False
        return self.update_position(t_ns, fix.xy, fix.cov, source)

    def update_pose(
        self, t_ns: int, x: float, y: float, theta: float, cov3: Any, source: str = "markers"
    ) -> bool:
        """A pose fix (m, m, rad) with its 3x3 covariance (x, y, yaw), captured at ``t_ns``.

        Returns True when accepted (gated with ``gate_chi2_pose``). Raises ValueError for a
        malformed covariance.
        """
        r = np.asarray(cov3, dtype=np.float64)
        z = np.array([x, y, m.wrap(theta)], dtype=np.float64)
        if r.shape != (3, 3) or not (np.all(np.isfinite(r)) and np.all(np.isfinite(z))):
            raise ValueError(f"pose fix needs finite x, y, theta and cov3 (3, 3); got {cov3!r}")
        return self._add("pose", t_ns, (z, 0.5 * (r + r.T), source))

    def set_pose(self, t_ns: int, x: float, y: float, theta: float) -> bool:
        """Force the pose (m, m, rad) at ``t_ns``, e.g. the robot placed on a known spot."""
        return self._add("set", t_ns, (float(x), float(y), m.wrap(theta)))

    def set_heading(self, t_ns: int, theta: float) -> bool:
        """Force the heading (rad) at ``t_ns`` and keep the position: the paper's button
        (robot placed along +y_f: θ = π/2)."""
        return self._add("heading", t_ns, (m.wrap(theta),))

    # ---------------------------------------------------------------- outputs

    @property
    def t_ns(self) -> int | None:
        """Time of the live state (None before the first input)."""
        return self._t_ns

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
            gyro_in, wheel_in = snap.aux[4], snap.aux[5]
            rate, is_gyro = self._rate_input(snap.t_ns, gyro_in, wheel_in, x)
            m.propagate(x, dt, rate, is_gyro, f)
            p = f @ p @ f.T + self._process_noise(snap.x, dt)
        vx, vy = m.field_velocity(x)
        rate, is_gyro = self._rate_input(t, self._gyro_in, self._wheel_in, x)
        om = rate - float(x[m.BIAS]) if is_gyro else rate
        return PoseEstimate(
            t_ns=t, x=float(x[m.X]), y=float(x[m.Y]), theta=float(x[m.TH]), vx=vx, vy=vy,
            omega=om, cov3=p[:3, :3].copy(), source=self._source, gyro_bias=float(x[m.BIAS]),
        )  # fmt: skip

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
            self._gyro_in, self._wheel_in, self._still,
        )  # fmt: skip
        return Snapshot(t_ns, self._kf.x.copy(), self._kf.P.copy(), aux)

    def _restore(self, snap: Snapshot) -> None:
        self._kf.x = snap.x.copy()
        self._kf.P = snap.p.copy()
        self._t_ns = snap.t_ns
        odo, self._gyro_offset, self._source, vis, self._gyro_in, self._wheel_in, self._still = (
            snap.aux
        )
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

    def _process_noise(self, x: FloatArray, dt: float) -> FloatArray:
        p = self.params
        q = self._q
        travelled = math.hypot(x[m.U], x[m.V]) * dt
        q[m.X, m.X] = q[m.Y, m.Y] = (
            p.drift_floor_m_per_sqrt_s**2 * dt + p.drift_sigma_m_per_sqrt_m**2 * travelled
        )
        # Gyro white noise integrated over the step, as noise on the heading input.
        q[m.TH, m.TH] = THETA_NOISE_RAD2_PER_S * dt + (p.gyro_sigma_rad_s * dt) ** 2
        q[m.U, m.U] = q[m.V, m.V] = p.accel_sigma_m_s2**2 * dt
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
        while remaining > 0.0:
            dt = min(remaining, MAX_PREDICT_STEP_S)
            vx, vy = m.field_velocity(kf.x)
            self._odometer += (abs(vx) * dt, abs(vy) * dt)
            kf.Q = self._process_noise(kf.x, dt)
            kf.dt = dt
            kf.predict()
            remaining -= dt
        if t_ns > self._t_ns:
            self._t_ns = t_ns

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
        kf.x[m.TH] = m.wrap(kf.x[m.TH])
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

    def _apply(self, ev: Event, *, first: bool) -> None:
        self._predict(ev.t_ns, self._gyro_segment_rate(ev))
        handler = getattr(self, "_apply_" + ev.kind)
        accepted = handler(ev, first)
        if first:
            ev.accepted = accepted
            self.stats.count(_STAT_NAMES.get(ev.kind) or ev.data[2], accepted)

    def _apply_odo_f(self, ev: Event, first: bool) -> bool:
        vx_f, vy_f, om = ev.data
        u, v = m.body_from_field(vx_f, vy_f, float(self._kf.x[m.TH]))
        return self._apply_odo(ev.t_ns, u, v, om, 0.0)

    def _apply_odo_b(self, ev: Event, first: bool) -> bool:
        return self._apply_odo(ev.t_ns, *ev.data)

    def _apply_odo(self, t_ns: int, u: float, v: float, om: float, slip_m_s: float) -> bool:
        p = self.params
        x = self._kf.x
        sv = p.odo_sigma_m_s + p.odo_slip_frac * math.hypot(u, v) + slip_m_s
        sw = p.odo_sigma_rad_s + p.odo_turn_slip_frac * abs(om) + slip_m_s / self.drive.l
        # Zero-velocity update: wheels that have not moved a single encoder tick for a few
        # samples in a row mean a robot at rest, far more surely than the noise floor that
        # covers tick quantisation while driving. At rest the gyro reads its bias alone.
        self._still = self._still + 1 if u == v == om == 0.0 else 0
        gyro = self._gyro_in
        calm = gyro is None or abs(gyro[1] - x[m.BIAS]) < ZUPT_MAX_RATE_RAD_S
        if self._still >= ZUPT_MIN_SAMPLES and calm:
            sv, sw = min(sv, ZUPT_SIGMA_M_S), min(sw, ZUPT_SIGMA_RAD_S)
            self.stats.still_updates += 1
        self._wheel_in = (t_ns, om)
        gyro = self._gyro_in
        if gyro is not None and t_ns - gyro[0] <= GYRO_STALE_NS:
            r = np.zeros((3, 3))
            r[0, 0] = r[1, 1] = sv * sv
            r[2, 2] = sw * sw + (x[m.CW] * p.gyro_sigma_rad_s) ** 2
            hx = m.odometry_model(x, gyro[1], self._h_odo3)
            self._update(self._h_odo3, hx, np.array([u, v, om]), r, m.residual_plain, None)
        else:  # no gyro: the wheels' turn rate is the heading input instead
            r = np.eye(2) * sv * sv
            hx = m.odometry_model(x, None, self._h_odo2)
            self._update(self._h_odo2, hx, np.array([u, v]), r, m.residual_plain, None)
        return True

    def _apply_gyro(self, ev: Event, first: bool) -> bool:
        rate, heading = ev.data
        p = self.params
        if not (math.isfinite(rate) and abs(rate) < self.gyro_limit_rad_s):
            return False  # saturated or garbage: the previous input keeps turning the heading
        self._gyro_in = (ev.t_ns, rate)
        ok = True
        if heading is None:
            return ok
        kf = self._kf
        sigma = math.radians(p.gyro_heading_sigma_deg)
        offset = m.wrap(heading - float(kf.x[m.TH]))
        last = self._gyro_offset
        if last is not None and abs(m.wrap(offset - last)) > math.radians(p.gyro_heading_jump_deg):
            kf.x[m.TH] = heading
            kf.P[m.TH, :] = 0.0
            kf.P[:, m.TH] = 0.0
            kf.P[m.TH, m.TH] = sigma * sigma
            if first:
                self.stats.heading_resets += 1
                log.info("gyro heading re-referenced (heading button?): jump of %.1f deg",
                         math.degrees(m.wrap(offset - last)))  # fmt: skip
        elif kf.P[m.TH, m.TH] > sigma * sigma:
            rh = np.array([[sigma * sigma]])
            hx = np.array([kf.x[m.TH]])
            self._update(m.H_HEADING, hx, np.array([heading]), rh, m.residual_heading, None)
        self._gyro_offset = m.wrap(heading - float(kf.x[m.TH]))
        return ok

    def _apply_pos(self, ev: Event, first: bool) -> bool:
        z, r_rep, source = ev.data
        p = self.params
        floor = p.vision_min_sigma_m**2
        r_rep = r_rep.copy()
        r_rep[0, 0] = max(r_rep[0, 0], floor)
        r_rep[1, 1] = max(r_rep[1, 1], floor)
        d = np.sqrt(self._inflation(source, ev.t_ns))
        r_use = r_rep * (d[:, None] * d[None, :])
        hx = self._kf.x[:2].copy()
        ok, y = self._update(
            m.H_POS, hx, z, r_use, m.residual_plain, p.gate_chi2, r_gate=r_rep,
            damp=self._vision_damp,
        )  # fmt: skip
        if ok:
            self._vision[source] = (ev.t_ns, self._odometer.copy())
            self._source = source
        if ev.shift is not None:
            self._shift(ev.shift)
        elif first:
            verdict = self._kidnap.observe(ev.t_ns, y, ok, z)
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
