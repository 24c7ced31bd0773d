"""The gyro of the fast match evaluation: the register-level fake MPU6050 behind the real
driver, bias calibrated at rest, eq. 7's heading, all in simulated time.

The chip senses the world's true turn rate and the body's acceleration at its own sample
instants (the caller's ``rate_of_t`` and ``accel_of_t``); the driver
(:class:`robotd.sensors.imu.Mpu6050`, FIFO mode) reads it on the evaluation's
:class:`~robotd.sensors.clock.ManualClock`, and what comes out is the daemon's
:class:`~robotd.sensors.imu.source.GyroSample`.
"""

from __future__ import annotations

import math
from typing import Any

from robotd.config.schema import Config
from robotd.const import STANDARD_GRAVITY_M_S2
from robotd.sensors.imu.source import GyroSample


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

    def poll(self) -> list[GyroSample]:
        """New calibrated samples (empty until the bias calibration is done)."""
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
            rate = self.heading.rate_of(r.gyro_rad_s[2])
            out.append(GyroSample(r.t_ns, rate, theta, r.temp_c, acc))
        return out
