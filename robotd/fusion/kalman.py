"""filterpy's EKF with the motion model of :mod:`robotd.fusion.model`: prediction steps
with their process noise, and gated and damped updates (:class:`Kalman`). No history, no
bookkeeping: :class:`robotd.fusion.engine.EkfEngine` owns one and decides what to predict
and update with.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

import robotd.fusion.model as m
from robotd.angles import wrap_angle
from robotd.config.schema import FusionSection
from robotd.fusion.types import FloatArray

THETA_NOISE_RAD2_PER_S = 1e-8  # keeps P positive definite along θ with a perfect gyro

Residual = Callable[[FloatArray, FloatArray], FloatArray]


def mahalanobis2(y: FloatArray, s: FloatArray) -> float:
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


class Kalman(ExtendedKalmanFilter):  # filterpy ships no type hints: a subclass of Any
    """filterpy's EKF with our nonlinear motion model: the state ``x`` (8,) and covariance
    ``P`` (8, 8), prediction steps and gated, damped updates.

    Args:
        params: the ``[fusion]`` config section (initial and process noise).
        x0, y0, theta0: initial pose (m, m, rad), uncertain by ``init_sigma_*``.

    ``x`` and ``P`` are the live arrays: an update may replace them, so read them again
    after one instead of keeping a reference. Use :meth:`predict_step` and
    :meth:`gated_update`, not filterpy's ``predict`` and ``update``.
    """

    x: FloatArray
    P: FloatArray

    def __init__(self, params: FusionSection, x0: float, y0: float, theta0: float) -> None:
        super().__init__(dim_x=m.DIM_X, dim_z=1)
        self.params = params
        self.x = np.array([x0, y0, wrap_angle(theta0), 0.0, 0.0, 0.0, 1.0, 1.0])
        sig = params.init_sigma_m
        self.P = np.diag(
            [sig**2, sig**2, math.radians(params.init_sigma_deg) ** 2, 1.0, 1.0,
             params.gyro_bias_sigma_rad_s**2, params.odo_scale_sigma**2,
             params.odo_scale_sigma**2]
        )  # fmt: skip
        self.dt = 0.0
        self.rate = 0.0  # turn-rate input (rad/s) for the next predict
        self.rate_is_gyro = False  # True: raw gyro, the bias state is subtracted
        self.accel: tuple[float, float] | None = None  # velocity input (m/s², robot frame)
        self._q = np.zeros((m.DIM_X, m.DIM_X))

    def predict_x(self, u: Any = 0) -> None:
        """filterpy's hook: the motion model, in place (the Jacobian into ``F``)."""
        m.propagate(self.x, self.dt, self.rate, self.rate_is_gyro, self.F, self.accel)

    def process_noise(self, x: FloatArray, dt: float, accel_input: bool = False) -> FloatArray:
        """Q for a step of ``dt`` s from ``x`` (one array, rewritten by each call)."""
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

    def predict_step(
        self, dt: float, rate: float, rate_is_gyro: bool, accel: tuple[float, float] | None
    ) -> None:
        """One step of ``dt`` s with the turn-rate input ``rate`` (rad/s; a raw gyro rate if
        ``rate_is_gyro``) and the velocity input ``accel`` (m/s², robot frame; None: the
        velocity stays)."""
        self.rate, self.rate_is_gyro, self.accel = rate, rate_is_gyro, accel
        self.Q = self.process_noise(self.x, dt, accel is not None)
        self.dt = dt
        self.predict()

    def gated_update(
        self, h: FloatArray, hx: FloatArray, z: FloatArray, r: FloatArray, residual: Residual,
        gate: float | None, r_gate: FloatArray | None = None, damp: FloatArray | None = None,
    ) -> tuple[bool, FloatArray]:  # fmt: skip
        """Gate on ``r_gate`` (default ``r``), then update with ``r``; returns (accepted, y).

        ``h`` is the measurement Jacobian at the current state and ``hx`` the predicted
        measurement (filterpy calls them back through the two lambdas). ``gate``: the
        chi² bound on the innovation's Mahalanobis distance², None for no gate.
        ``damp``: per-state factors on the Kalman gain (see :meth:`_damped_update`).
        """
        y = residual(z, hx)
        if gate is not None:
            s = h @ self.P @ h.T + (r if r_gate is None else r_gate)
            d2 = mahalanobis2(y, s)
            if not d2 <= gate:  # also refuses NaN
                return False, y
        if damp is None:
            self.update(z, lambda _x: h, lambda _x: hx, R=r, residual=residual)
        else:
            self._damped_update(h, y, r, damp)
        self.x[m.TH] = wrap_angle(self.x[m.TH])
        self.P = 0.5 * (self.P + self.P.T)
        return True, y

    def _damped_update(self, h: FloatArray, y: FloatArray, r: FloatArray, damp: FloatArray) -> None:
        """A Kalman update whose gain rows are scaled by ``damp`` (0: the state is only
        *considered*, as in a Schmidt-Kalman filter, 1: a full update).

        The Joseph form keeps P right for any gain, so the damped states keep their
        (honest) uncertainty instead of being shrunk by an update they did not take.
        """
        pht = self.P @ h.T
        s = h @ pht + r
        k = pht @ np.linalg.inv(s) * damp[:, None]
        self.x = self.x + k @ y
        i_kh = np.eye(m.DIM_X) - k @ h
        self.P = i_kh @ self.P @ i_kh.T + k @ r @ k.T
        self.K, self.S, self.y = k, s, y

    def widen_velocity_to(self, miss: FloatArray) -> None:
        """Let the wheels take the velocity over at once: its variance per robot axis at
        least the square of their miss ``miss`` (u, v, m/s) — a slip episode ended."""
        p = self.P
        for i, yi in ((m.U, miss[0]), (m.V, miss[1])):
            p[i, i] = max(p[i, i], yi * yi)
