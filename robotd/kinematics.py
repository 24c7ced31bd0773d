"""Four-wheel omni drive kinematics, Dikairono et al. 2020, section 2.5, eq. 3-5, and their inverse.

Frames (the whole package uses them): field F (x_f, y_f); robot R with y_r forward and x_r to
the right; θ = θ_fR the heading from +x_f to the robot's forward axis, CCW positive.

- eq. 3 (as printed): [ẋ_r, ẏ_r, θ̇] = [[sin θ, -cos θ, 0], [cos θ, sin θ, 0], [0, 0, 1]] · [ẋ_f, ẏ_f, θ̇].
  At θ = 90° it is the identity: the robot frame coincides with the field frame.
- eq. 4: v_i = -sin α_i · ẋ_r + cos α_i · ẏ_r + l · θ̇  (α_i: angle of motor i's axis from x_r).
- eq. 5: φ̇_i = v_i / r_i.

Odometry inverts eq. 4-5 by least squares (four wheels, three degrees of freedom) and
eq. 3 by its transpose (it is a rotation).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def field_to_robot(x_f: float, y_f: float, theta: float) -> tuple[float, float]:
    """Eq. 3's planar part for one vector: field frame -> robot frame (x_r, y_r) at heading θ
    (rad). Any planar vector: a velocity (m/s), an acceleration (m/s²)."""
    s, c = math.sin(theta), math.cos(theta)
    return (s * x_f - c * y_f, c * x_f + s * y_f)


def field_to_robot_matrix(theta: float) -> FloatArray:
    """Eq. 3's 3x3 matrix for heading θ (rad): robot-frame velocity = M · field-frame velocity."""
    s, c = np.sin(theta), np.cos(theta)
    return np.array([[s, -c, 0.0], [c, s, 0.0], [0.0, 0.0, 1.0]])


class OmniDrive:
    """The robot's omni-wheel drive: wheel geometry and the eq. 3-5 maps.

    Args:
        alpha_deg: angle of each motor's axis from the robot's x_r axis, degrees (4 values,
            or at least 3 for other wheel counts).
        l: distance from the robot centre to each wheel centre, metres (> 0).
        r: wheel radius in metres, one value for all wheels or one per wheel (> 0).

    Raises:
        ValueError: for a wheel layout that is not usable (wrong counts, non-positive
            sizes, or wheel axes that cannot produce every body motion).
    """

    def __init__(self, alpha_deg: Sequence[float], l: float, r: float | Sequence[float]) -> None:  # noqa: E741
        alpha = np.asarray(alpha_deg, dtype=np.float64).reshape(-1)
        if alpha.size < 3 or not np.all(np.isfinite(alpha)):
            raise ValueError(f"alpha_deg needs at least 3 finite angles, got {list(alpha_deg)}")
        if not (math.isfinite(l) and l > 0):
            raise ValueError(f"l (centre to wheel, m) must be > 0, got {l}")
        if np.asarray(r).size not in (1, alpha.size):
            raise ValueError(f"r must be one radius or {alpha.size}, got {r}")
        radii = np.broadcast_to(np.asarray(r, dtype=np.float64).reshape(-1), alpha.shape).copy()
        if not np.all(np.isfinite(radii) & (radii > 0)):
            raise ValueError(f"wheel radii (m) must be > 0, got {r}")
        self.alpha_rad: FloatArray = np.deg2rad(alpha)
        self.l = float(l)
        self.r: FloatArray = radii
        # Eq. 4: wheel tangential speeds from robot-frame velocity.
        self._eq4 = np.stack(
            [-np.sin(self.alpha_rad), np.cos(self.alpha_rad), np.full(alpha.size, self.l)], axis=1
        )
        # Eq. 4-5 together: wheel angular speeds from robot-frame velocity.
        self._robot_to_wheels = self._eq4 / self.r[:, None]
        if np.linalg.matrix_rank(self._robot_to_wheels) < 3:
            raise ValueError(
                f"wheel axes {list(alpha_deg)} deg cannot drive all three body motions"
            )
        self._wheels_to_robot = np.linalg.pinv(self._robot_to_wheels)

    @property
    def n_wheels(self) -> int:
        """Number of wheels."""
        return int(self.alpha_rad.size)

    def robot_velocity(self, vx_f: float, vy_f: float, omega: float, theta: float) -> FloatArray:
        """Eq. 3: field-frame velocity (m/s, m/s, rad/s) -> robot-frame (ẋ_r, ẏ_r, θ̇)."""
        return field_to_robot_matrix(theta) @ np.array([vx_f, vy_f, omega], dtype=np.float64)

    def wheel_speeds(self, vx_f: float, vy_f: float, omega: float, theta: float) -> FloatArray:
        """Eq. 3-5: field-frame velocity at heading θ (rad) -> wheel angular speeds φ̇_i (rad/s)."""
        return self._robot_to_wheels @ self.robot_velocity(vx_f, vy_f, omega, theta)

    def wheel_linear_speeds(self, vx_r: float, vy_r: float, omega: float) -> FloatArray:
        """Eq. 4 alone: robot-frame velocity -> tangential wheel speeds v_i (m/s)."""
        return self._eq4 @ np.array([vx_r, vy_r, omega], dtype=np.float64)

    def body_velocity_robot(self, wheel_speeds: npt.ArrayLike) -> FloatArray:
        """Least-squares inverse of eq. 4-5: wheel speeds (rad/s) -> (ẋ_r, ẏ_r, θ̇) robot frame."""
        w = np.asarray(wheel_speeds, dtype=np.float64).reshape(-1)
        if w.size != self.n_wheels:
            raise ValueError(f"expected {self.n_wheels} wheel speeds, got {w.size}")
        return self._wheels_to_robot @ w

    def body_velocity(
        self, wheel_speeds: npt.ArrayLike, theta: float
    ) -> tuple[float, float, float]:
        """Least-squares inverse of eq. 3-5: wheel speeds (rad/s) at heading θ (rad) -> (ẋ_f, ẏ_f, θ̇).

        Returns field-frame velocity in m/s, m/s and rad/s. With slipping wheels the
        four speeds disagree; the least-squares fit spreads that disagreement evenly.
        """
        robot = self.body_velocity_robot(wheel_speeds)
        vx, vy, om = field_to_robot_matrix(theta).T @ robot
        return (float(vx), float(vy), float(om))

    def residual(self, wheel_speeds: npt.ArrayLike) -> float:
        """RMS disagreement (rad/s) between the wheels and the best rigid-body motion (slip cue)."""
        w = np.asarray(wheel_speeds, dtype=np.float64).reshape(-1)
        fit = self._robot_to_wheels @ self.body_velocity_robot(w)
        return float(np.sqrt(np.mean((w - fit) ** 2)))
