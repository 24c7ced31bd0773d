"""Sensor fusion: the pose EKF over odometry, gyro and vision."""

from robotd.fusion.ekf import PoseEkf
from robotd.fusion.types import FusionStats, PoseEstimate

__all__ = ["FusionStats", "PoseEkf", "PoseEstimate"]
