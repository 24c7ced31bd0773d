"""The gyrocompass heading of Dikairono et al. 2020, eq. 7: θ_f = θ_o − θ_sz.

θ_sz is the paper's integrated gyro z angle, clockwise positive. Which way the chip's z
axis points on a given robot is config (``imu.z_sign``): θ_sz rate = z_sign · (g_z − b_z),
with g_z the chip's z rate and b_z its bias (rad/s). With the chip mounted z-up (the
default, z_sign = −1) a counter-clockwise turn gives g_z > 0 and θ_sz decreases, so θ_f
grows: counter-clockwise positive, the heading of robotd.kinematics.

θ_o is the offset the heading button sets: the robot is placed along +y_f and the button
makes θ_f = π/2 there (:meth:`HeadingEstimator.set_offset_for`). Before any press θ_o is
π/2, i.e. the robot is assumed to start facing +y_f.
"""

from __future__ import annotations

import math
import threading

from robotd.angles import wrap_angle

# A gap longer than this between two samples is counted (the integral bridges it with the
# trapezoid of the two rates, which is the best guess but no longer a measurement).
GAP_S = 0.05


class HeadingEstimator:
    """Integrates the gyro z rate into θ_sz and gives θ_f (eq. 7). Thread-safe.

    Args:
        z_sign: +1 or −1, from chip z to the paper's clockwise θ_sz (config ``imu.z_sign``).
        bias_z_rad_s: the chip z bias removed before integration (rad/s).
        theta_o_rad: the initial offset θ_o (rad); π/2 means "started facing +y_f".
    """

    def __init__(
        self, z_sign: int, *, bias_z_rad_s: float = 0.0, theta_o_rad: float = math.pi / 2
    ) -> None:
        if z_sign not in (-1, 1):
            raise ValueError(f"z_sign must be +1 or -1, got {z_sign!r}")
        self.z_sign = z_sign
        self._bias = float(bias_z_rad_s)
        self._theta_o = float(theta_o_rad)
        self._theta_sz = 0.0  # unwrapped, rad, clockwise positive
        self._last: tuple[int, float] | None = None  # (t_ns, θ_sz rate)
        self._lock = threading.Lock()
        self.gaps = 0
        self.samples = 0

    # --- eq. 7 -----------------------------------------------------------------------------
    def update(self, t_ns: int, gz_chip_rad_s: float) -> float:
        """Add one chip-z sample taken at ``t_ns``; returns θ_f (rad, wrapped).

        Trapezoidal integration between consecutive samples; a sample not newer than the
        previous one is ignored for the integral (a repeated timestamp adds nothing).
        """
        with self._lock:
            rate_sz = self.z_sign * (gz_chip_rad_s - self._bias)
            if self._last is not None:
                t_prev, rate_prev = self._last
                dt = (t_ns - t_prev) / 1e9
                if dt <= 0:
                    return wrap_angle(self._theta_o - self._theta_sz)
                if dt > GAP_S:
                    self.gaps += 1
                self._theta_sz += 0.5 * (rate_prev + rate_sz) * dt
            self._last = (t_ns, rate_sz)
            self.samples += 1
            return wrap_angle(self._theta_o - self._theta_sz)

    def rate_of(self, gz_chip_rad_s: float) -> float:
        """dθ_f/dt for a chip-z rate: CCW positive, bias removed (rad/s)."""
        return -self.z_sign * (gz_chip_rad_s - self._bias)

    @property
    def heading_rad(self) -> float:
        """θ_f = θ_o − θ_sz, wrapped to (−π, π]."""
        with self._lock:
            return wrap_angle(self._theta_o - self._theta_sz)

    @property
    def theta_sz_rad(self) -> float:
        """The integrated clockwise gyro angle θ_sz (unwrapped, rad)."""
        with self._lock:
            return self._theta_sz

    @property
    def theta_o_rad(self) -> float:
        """The offset θ_o (rad)."""
        with self._lock:
            return self._theta_o

    # --- the button and the bias -------------------------------------------------------------
    def set_offset_for(self, theta_f_rad: float = math.pi / 2) -> None:
        """Choose θ_o so that θ_f equals ``theta_f_rad`` now (the button: π/2, along +y_f)."""
        with self._lock:
            self._theta_o = wrap_angle(theta_f_rad + self._theta_sz)

    @property
    def bias_z_rad_s(self) -> float:
        """The chip-z bias being removed (rad/s)."""
        return self._bias

    def set_bias(self, bias_z_rad_s: float) -> None:
        """Replace the z bias (start-up calibration, or the EKF's running estimate)."""
        with self._lock:
            if self._last is not None:  # keep the trapezoid consistent across the change
                t_prev, rate_prev = self._last
                raw = rate_prev / self.z_sign + self._bias
                self._last = (t_prev, self.z_sign * (raw - bias_z_rad_s))
            self._bias = float(bias_z_rad_s)

    def reset_integration(self) -> None:
        """Forget the previous sample (after a data gap the next one starts a new segment)."""
        with self._lock:
            self._last = None
