"""The gyro of the fast match evaluation: the daemon's own IMU source on the fake chip, in
simulated time.

:func:`robotd.sensors.open_imu` (backend ``sim``) gives the source the daemon runs: the
real MPU6050 driver reading the register-level fake chip, the start-up bias calibration,
eq. 7's heading and the accelerometer's planar reading. The daemon starts its thread;
here :meth:`~robotd.sensors.imu.mpu6050_source.Mpu6050Source.step` is called once per
physics step on the evaluation's :class:`~robotd.sensors.clock.ManualClock`, and the
queued :class:`~robotd.sensors.imu.source.GyroSample` are drained. The chip senses the
world's true turn rate and the body's acceleration at its own sample instants (the
caller's ``rate_of_t`` and ``accel_of_t``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

from robotd.config.schema import Config
from robotd.sensors.clock import Clock
from robotd.sensors.imu.source import GyroSample


class Gyro:
    """The fake MPU6050 behind the daemon's IMU source, stepped in simulated time.

    ``rate_of_t(t_ns)``: the true turn rate (rad/s, CCW); ``accel_of_t(t_ns)``: the true
    planar acceleration (m/s², robot frame).
    """

    def __init__(
        self,
        cfg: Config,
        seed: int,
        clock: Clock,
        rate_of_t: Callable[[int], float],
        accel_of_t: Callable[[int], tuple[float, float]],
    ) -> None:
        from robotd.sensors import open_imu
        from robotd.sensors.imu.accel import chip_specific_force
        from robotd.sensors.imu.mpu6050_source import Mpu6050Source
        from robotd.sim.fake_mpu6050 import FakeMPU6050

        self.chip = FakeMPU6050(seed=seed, address=cfg.imu.address, clock=clock.now_ns)
        z = cfg.imu.z_sign

        # Chip z reads −z_sign·ω for a CCW turn ω (see robotd.sensors.imu.heading); the
        # accelerometer the body's true planar acceleration (contacts included) and gravity.
        def motion(t_ns: int) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
            ax, ay = accel_of_t(t_ns)
            return ((0.0, 0.0, -z * rate_of_t(t_ns)), chip_specific_force(ax, ay, z))

        self.chip.set_motion_fn(motion)
        imu = dataclasses.replace(cfg.imu, backend="sim")
        source = open_imu(imu, bus=self.chip, clock=clock, seed=seed)
        assert isinstance(source, Mpu6050Source)  # backend sim: the driver on the chip
        self.source = source
        self.source.step()  # configure the chip now: its samples start here
        self.heading = self.source.heading

    @property
    def calibrated(self) -> bool:
        """The start-up bias calibration is done (samples flow)."""
        return self.source.calibration is not None

    @property
    def bias_error_rad_s(self) -> float:
        """The calibrated z bias less the chip's true one (rad/s); NaN before calibration."""
        cal = self.source.calibration
        if cal is None:
            return math.nan
        return float(cal.bias_rad_s[2]) - math.radians(float(self.chip.true_gyro_bias_dps[2]))

    def poll(self) -> list[GyroSample]:
        """One poll of the chip: the new calibrated samples (none until calibrated)."""
        self.source.step()
        return self.source.drain()
