"""The EKF's state, motion model and measurement models (pure functions, no history).

State vector (7,), frames per DESIGN.md section 4:

====  =========  ===============================================================
 idx   name       meaning
====  =========  ===============================================================
 0     x          position on the field, x_f (m)
 1     y          position on the field, y_f (m)
 2     theta      heading θ_fR, CCW from +x_f (rad, wrapped to (-π, π])
 3     u          body velocity along x_r (robot right), m/s
 4     v          body velocity along y_r (robot forward), m/s
 5     omega      turn rate θ̇ (rad/s, CCW positive)
 6     bias       gyro bias: the gyro reads ω + bias (rad/s)
====  =========  ===============================================================

Body velocities are kept in the robot frame because that is where wheel odometry
measures them (the least-squares inverse of eq. 4-5); eq. 3's transpose turns them
into field velocities: ẋ_f = sin θ·u + cos θ·v, ẏ_f = −cos θ·u + sin θ·v.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

X, Y, TH, U, V, OM, BIAS = range(7)
DIM_X = 7
TWO_PI = 2.0 * math.pi

# Measurement matrices are constant for every source we fuse (all linear in the state
# except through the angle wrap, which the residual handles).
H_POS: FloatArray = np.zeros((2, DIM_X))
H_POS[0, X] = H_POS[1, Y] = 1.0
H_POSE: FloatArray = np.zeros((3, DIM_X))
H_POSE[0, X] = H_POSE[1, Y] = H_POSE[2, TH] = 1.0
H_ODO: FloatArray = np.zeros((3, DIM_X))
H_ODO[0, U] = H_ODO[1, V] = H_ODO[2, OM] = 1.0
H_GYRO: FloatArray = np.zeros((1, DIM_X))
H_GYRO[0, OM] = H_GYRO[0, BIAS] = 1.0
H_HEADING: FloatArray = np.zeros((1, DIM_X))
H_HEADING[0, TH] = 1.0


def wrap(angle: float) -> float:
    """Wrap an angle (rad) to (-π, π]."""
    a = math.fmod(angle + math.pi, TWO_PI)
    if a <= 0.0:
        a += TWO_PI
    return a - math.pi


def residual_plain(z: FloatArray, hx: FloatArray) -> FloatArray:
    """z − h(x) for measurements without angles."""
    return z - hx


def residual_pose(z: FloatArray, hx: FloatArray) -> FloatArray:
    """z − h(x) for (x, y, θ) with the heading difference wrapped (filterpy ``residual``)."""
    y = z - hx
    y[2] = wrap(float(y[2]))
    return y


def residual_heading(z: FloatArray, hx: FloatArray) -> FloatArray:
    """z − h(x) for a lone heading, wrapped."""
    y = z - hx
    y[0] = wrap(float(y[0]))
    return y


def field_velocity(state: FloatArray) -> tuple[float, float, float]:
    """Field-frame velocity (ẋ_f, ẏ_f, θ̇) in m/s and rad/s from the state (eq. 3 transposed)."""
    s, c = math.sin(state[TH]), math.cos(state[TH])
    u, v = state[U], state[V]
    return (s * u + c * v, -c * u + s * v, float(state[OM]))


def body_from_field(vx_f: float, vy_f: float, theta: float) -> tuple[float, float]:
    """Eq. 3: field-frame velocity (m/s) at heading θ (rad) -> robot-frame (u = ẋ_r, v = ẏ_r)."""
    s, c = math.sin(theta), math.cos(theta)
    return (s * vx_f - c * vy_f, c * vx_f + s * vy_f)


def propagate(state: FloatArray, dt: float, f_out: FloatArray) -> None:
    """Constant body velocity over ``dt`` seconds, in place; writes the Jacobian into ``f_out``.

    The heading used for the translation is the mid-interval heading (second-order
    accurate while turning). ``f_out`` must start as the identity; only the entries the
    model touches are written, so the caller can reuse one array.
    """
    th, u, v, om = state[TH], state[U], state[V], state[OM]
    thm = th + 0.5 * om * dt
    s, c = math.sin(thm), math.cos(thm)
    dx = s * u + c * v
    dy = -c * u + s * v
    # d(dx)/dθ and d(dy)/dθ at the midpoint heading
    ddx = c * u - s * v
    ddy = s * u + c * v
    state[X] += dt * dx
    state[Y] += dt * dy
    state[TH] = wrap(th + om * dt)
    f_out[X, TH] = dt * ddx
    f_out[X, U] = dt * s
    f_out[X, V] = dt * c
    f_out[X, OM] = 0.5 * dt * dt * ddx
    f_out[Y, TH] = dt * ddy
    f_out[Y, U] = -dt * c
    f_out[Y, V] = dt * s
    f_out[Y, OM] = 0.5 * dt * dt * ddy
    f_out[TH, OM] = dt
