"""The match rig's sensors (:mod:`robotd.sim.match`): encoder ticks to wheel speeds, and the
fake MPU6050 behind the real driver, gyro and accelerometer, in simulated time."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from robotd.config.schema import Config
from robotd.const import STANDARD_GRAVITY_M_S2
from robotd.kinematics import field_to_robot


@dataclass
class Odometer:
    """Encoder ticks from ``Odometry`` telemetry -> wheel angular speeds (rad/s)."""

    ticks_per_rev: int
    last: tuple[int, tuple[int, ...]] | None = None
    wheel_rad_s: list[float] = field(default_factory=lambda: [0.0] * 4)

    def feed(self, mcu_time_us: int, ticks: tuple[int, ...]) -> float | None:
        """Speeds over the interval since the last message; returns its mid time (s, MCU)."""
        prev, self.last = self.last, (mcu_time_us, ticks)
        if prev is None or mcu_time_us <= prev[0]:
            return None
        dt = (mcu_time_us - prev[0]) / 1e6
        k = 2 * math.pi / self.ticks_per_rev
        self.wheel_rad_s = [_wrap_i32(b - a) * k / dt for a, b in zip(prev[1], ticks, strict=True)]
        return (prev[0] + mcu_time_us) / 2e6


def _wrap_i32(d: int) -> int:
    return (d + (1 << 31)) % (1 << 32) - (1 << 31)


class Gyro:
    """The fake MPU6050 behind the real driver, in simulated time."""

    def __init__(self, cfg: Config, seed: int, clock: Any, rate_of_t: Any, accel_of_t: Any) -> None:
        from robotd.sensors.imu import BiasCalibrator, HeadingEstimator, Mpu6050
        from robotd.sensors.imu.accel import chip_specific_force
        from robotd.sim.fake_mpu6050 import FakeMPU6050

        self.chip = FakeMPU6050(seed=seed, clock=clock.now_ns)
        z = cfg.imu.z_sign

        # Chip z reads −z_sign·ω for a CCW turn ω (see robotd.sensors.imu.heading); the
        # accelerometer the body's true planar acceleration (contacts included) and gravity.
        def motion(t_ns: int) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
            ax, ay = accel_of_t(t_ns)
            return ((0.0, 0.0, -z * rate_of_t(t_ns)), chip_specific_force(ax, ay, z))

        self.chip.set_motion_fn(motion)
        self.driver = Mpu6050(
            self.chip, rate_hz=cfg.imu.rate_hz, gyro_range_dps=cfg.imu.gyro_range_dps,
            accel_range_g=cfg.imu.accel_range_g, dlpf_cfg=cfg.imu.dlpf_cfg, clock=clock,
        )  # fmt: skip
        self.driver.configure()
        self.calibrator = BiasCalibrator(cfg.imu.bias_calibration_s)
        self.heading = HeadingEstimator(z)
        self.calibrated = False
        self.bias_error_rad_s = math.nan
        self.z_sign = z
        self.accel_rest = (0.0, 0.0, STANDARD_GRAVITY_M_S2)

    def poll(self) -> list[tuple[int, float, float, Any]]:
        """New samples as (t_ns, dθ/dt rad/s, θ_f rad, PlanarAccel); empty until calibrated."""
        from robotd.sensors.imu.accel import planar_accel

        out = []
        for r in self.driver.poll():
            if not self.calibrated:
                res = self.calibrator.add(r.t_ns, r.gyro_rad_s, r.accel_m_s2, r.temp_c)
                if res is not None:
                    self.heading.set_bias(res.bias_rad_s[2])
                    self.accel_rest = res.accel_mean_m_s2
                    true_bias = math.radians(float(self.chip.true_gyro_bias_dps[2]))
                    self.bias_error_rad_s = res.bias_rad_s[2] - true_bias
                    self.calibrated = True
                continue
            theta = self.heading.update(r.t_ns, r.gyro_rad_s[2])
            acc = planar_accel(
                r.accel_m_s2, self.z_sign, rest_mean_m_s2=self.accel_rest,
                range_g=self.driver.accel_range_g,
            )  # fmt: skip
            out.append((r.t_ns, self.heading.rate_of(r.gyro_rad_s[2]), theta, acc))
        return out


def mean_body_accel(log: Any, t_ns: int, period_ns: int) -> tuple[float, float]:
    """The mean robot-frame planar acceleration (m/s²) over the sample period round ``t_ns``.

    ``log``: (step end ns, true heading rad, vx, vy m/s) per physics step, the velocity
    from the body's displacement (a stop or push at contact shows as the step it
    happened in). The mean over the period is the velocity change across it, which keeps
    every impulse's integral (what the chip's anti-alias filter passes on).
    """
    half = period_ns // 2
    v0, v1 = _step_at(log, t_ns - half), _step_at(log, t_ns + half)
    th = _step_at(log, t_ns)[2]
    span = 2 * half / 1e9
    return field_to_robot((v1[0] - v0[0]) / span, (v1[1] - v0[1]) / span, th)


class AccelSampler:
    """The accelerometer's planar reading for a simulator that runs in real time.

    Called at each sample time with the body's moved velocity (field frame, m/s, contacts
    included: :attr:`robotd.sim.world.World.moved_velocity`) and heading, it returns the
    mean robot-frame acceleration (m/s²) since the previous call: the velocity change
    across the sample period, so a contact's impulse keeps its integral whatever the
    physics step (what the chip's anti-alias filter passes on). Repeated or earlier times
    return the last reading.
    """

    def __init__(self) -> None:
        self._prev: tuple[int, float, float] | None = None
        self._last = (0.0, 0.0)

    def __call__(self, t_ns: int, vx: float, vy: float, theta: float) -> tuple[float, float]:
        prev = self._prev
        if prev is not None and t_ns <= prev[0]:
            return self._last
        self._prev = (t_ns, vx, vy)
        if prev is None:
            return self._last
        dt = (t_ns - prev[0]) / 1e9
        self._last = field_to_robot((vx - prev[1]) / dt, (vy - prev[2]) / dt, theta)
        return self._last


def _step_at(log: Any, t_ns: int) -> tuple[float, float, float]:
    """(vx, vy, θ) of the physics step covering ``t_ns`` (the newest after the log)."""
    hit = log[-1]
    for entry in reversed(log):  # samples are near the newest steps
        if entry[0] < t_ns:
            break
        hit = entry
    _, th, vx, vy = hit
    return (vx, vy, th)
