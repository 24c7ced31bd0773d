"""The gyro: MPU6050 over smbus2 (``mpu6050``), relayed by the MCU (``mcu``), or the fake
chip (``sim``), all delivering :class:`GyroSample` and the eq. 7 heading.

Build one from config with :func:`robotd.sensors.open_imu`.
"""

from robotd.sensors.imu.calibration import BiasCalibrator, CalibrationResult
from robotd.sensors.imu.heading import HeadingEstimator
from robotd.sensors.imu.mcu import McuClockMapper, McuImuSource
from robotd.sensors.imu.mpu6050 import ChipResetError, I2cTransientError, ImuReading, Mpu6050
from robotd.sensors.imu.mpu6050_source import Mpu6050Source
from robotd.sensors.imu.source import GyroSample, ImuSource

__all__ = [
    "BiasCalibrator",
    "CalibrationResult",
    "ChipResetError",
    "GyroSample",
    "HeadingEstimator",
    "I2cTransientError",
    "ImuReading",
    "ImuSource",
    "McuClockMapper",
    "McuImuSource",
    "Mpu6050",
    "Mpu6050Source",
]
