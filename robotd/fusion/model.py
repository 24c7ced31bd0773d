"""The EKF's state, motion model and measurement models (pure functions, no history).

State vector (8,), frames as in robotd.field and robotd.kinematics:

====  =========  ===============================================================
 idx   name       meaning
====  =========  ===============================================================
 0     x          position on the field, x_f (m)
 1     y          position on the field, y_f (m)
 2     theta      heading θ_fR, CCW from +x_f (rad, wrapped to (-π, π])
 3     u          body velocity along x_r (robot right), m/s
 4     v          body velocity along y_r (robot forward), m/s
 5     bias       gyro bias: the gyro reads θ̇ + bias (rad/s)
 6     c_v        odometry scale, translation: the wheels report c_v·(u, v) (≈ 1/(1 − slip))
 7     c_w        odometry scale, rotation: the wheels report c_w·θ̇
====  =========  ===============================================================

Body velocities are kept in the robot frame because that is where wheel odometry
measures them (the least-squares inverse of eq. 4-5); eq. 3's transpose turns them
into field velocities: ẋ_f = sin θ·u + cos θ·v, ẏ_f = −cos θ·u + sin θ·v.

The turn rate is an *input*, not a state: the heading integrates the latest gyro sample
minus the bias (θ̇ = g − bias). A turn-rate state fed by both gyro and wheels would let
the wheels' slipping turn rate steer the heading between gyro samples; as an input the
gyro alone turns the heading, and the wheels' turn rate only calibrates (bias, c_w)
through the odometry measurement c_w·(g − bias). Without a fresh gyro the wheels' turn
rate (over c_w) is the input instead.

The two scales are the odometry calibration: omni rollers creep and the carpet gives,
so the body moves a few per cent slower than the wheels say, more when turning. Left
out, that systematic error becomes position drift and a wrong gyro bias; kept in,
vision fixes calibrate c_v and the gyro calibrates c_w.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from robotd.angles import wrap_angle
from robotd.kinematics import field_to_robot

FloatArray = npt.NDArray[np.float64]

X, Y, TH, U, V, BIAS, CV, CW = range(8)
DIM_X = 8

# Measurement matrices are constant for every source we fuse (all linear in the state
# except through the angle wrap, which the residual handles).
H_POS: FloatArray = np.zeros((2, DIM_X))
H_POS[0, X] = H_POS[1, Y] = 1.0
H_POSE: FloatArray = np.zeros((3, DIM_X))
H_POSE[0, X] = H_POSE[1, Y] = H_POSE[2, TH] = 1.0
H_HEADING: FloatArray = np.zeros((1, DIM_X))
H_HEADING[0, TH] = 1.0


def residual_plain(z: FloatArray, hx: FloatArray) -> FloatArray:
    """z − h(x) for measurements without angles."""
    return z - hx


def residual_pose(z: FloatArray, hx: FloatArray) -> FloatArray:
    """z − h(x) for (x, y, θ) with the heading difference wrapped (filterpy ``residual``)."""
    y = z - hx
    y[2] = wrap_angle(float(y[2]))
    return y


def residual_heading(z: FloatArray, hx: FloatArray) -> FloatArray:
    """z − h(x) for a lone heading, wrapped."""
    y = z - hx
    y[0] = wrap_angle(float(y[0]))
    return y


def odometry_model(state: FloatArray, gyro: float | None, h_out: FloatArray) -> FloatArray:
    """Expected wheel odometry (c_v·u, c_v·v[, c_w·(g − bias)]) and its Jacobian in ``h_out``.

    With ``gyro`` (the latest raw gyro rate, rad/s) the third row compares the wheels'
    turn rate with the gyro's; without it only the two translation rows are returned
    (``h_out`` must then be (2, 8), else (3, 8)).
    """
    cv = state[CV]
    h_out[0, U] = h_out[1, V] = cv
    h_out[0, CV] = state[U]
    h_out[1, CV] = state[V]
    if gyro is None:
        return np.array([cv * state[U], cv * state[V]])
    cw, w = state[CW], gyro - state[BIAS]
    h_out[2, BIAS] = -cw
    h_out[2, CW] = w
    return np.array([cv * state[U], cv * state[V], cw * w])


def field_velocity(state: FloatArray) -> tuple[float, float]:
    """Field-frame velocity (ẋ_f, ẏ_f) in m/s from the state (eq. 3 transposed)."""
    s, c = math.sin(state[TH]), math.cos(state[TH])
    u, v = state[U], state[V]
    return (s * u + c * v, -c * u + s * v)


def body_from_field(vx_f: float, vy_f: float, theta: float) -> tuple[float, float]:
    """Eq. 3: field-frame velocity (m/s) at heading θ (rad) -> robot-frame (u = ẋ_r, v = ẏ_r)."""
    return field_to_robot(vx_f, vy_f, theta)


def propagate(
    state: FloatArray, dt: float, rate: float, rate_is_gyro: bool, f_out: FloatArray,
    accel: tuple[float, float] | None = None,
) -> None:  # fmt: skip
    """Body velocity and turn rate over ``dt`` seconds, in place; Jacobian in ``f_out``.

    ``rate``: the turn-rate input (rad/s) — a raw gyro rate (``rate_is_gyro``: the bias
    state is subtracted) or an already corrected one. ``accel``: the accelerometer's
    robot-frame planar acceleration (m/s²) as the velocity input (u̇ = a_x + ω·v,
    v̇ = a_y − ω·u: the body frame turns under the velocity); None keeps the velocity
    constant. The translation uses the mid-interval heading (second-order accurate while
    turning). ``f_out`` must start as the identity; only the entries the model touches
    are written, so one array is reused.
    """
    th, u, v = state[TH], state[U], state[V]
    om = rate - state[BIAS] if rate_is_gyro else rate
    db = -1.0 if rate_is_gyro else 0.0  # d(om)/d(bias)
    thm = th + 0.5 * om * dt
    s, c = math.sin(thm), math.cos(thm)
    dx = s * u + c * v
    dy = -c * u + s * v
    # d(dx)/dθ and d(dy)/dθ at the midpoint heading
    ddx = c * u - s * v
    ddy = s * u + c * v
    state[X] += dt * dx
    state[Y] += dt * dy
    state[TH] = wrap_angle(th + om * dt)
    if accel is not None:
        state[U] = u + (accel[0] + om * v) * dt
        state[V] = v + (accel[1] - om * u) * dt
        f_out[U, V] = om * dt
        f_out[V, U] = -om * dt
    else:
        f_out[U, V] = f_out[V, U] = 0.0
    f_out[X, TH] = dt * ddx
    f_out[X, U] = dt * s
    f_out[X, V] = dt * c
    f_out[X, BIAS] = 0.5 * dt * dt * ddx * db
    f_out[Y, TH] = dt * ddy
    f_out[Y, U] = -dt * c
    f_out[Y, V] = dt * s
    f_out[Y, BIAS] = 0.5 * dt * dt * ddy * db
    f_out[TH, BIAS] = dt * db
