"""Benchmark stages: the eq. 3-5 kinematics, forward and least-squares inverse."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from robotd.bench.core import Stage
from robotd.config import Config
from robotd.kinematics import OmniDrive


def _drive() -> OmniDrive:
    d = Config().drive
    return OmniDrive(d.alpha_deg, d.center_to_wheel_m, d.wheel_radius_m)


def _forward() -> Callable[[], Any]:
    drive = _drive()
    return lambda: drive.wheel_speeds(0.7, -0.3, 1.2, 0.4)


def _inverse() -> Callable[[], Any]:
    drive = _drive()
    wheels = drive.wheel_speeds(0.7, -0.3, 1.2, 0.4)
    return lambda: drive.body_velocity(wheels, 0.4)


def stages() -> list[Stage]:
    """Forward (eq. 3-5) and inverse (odometry) kinematics, one call each."""
    return [
        Stage("kinematics.wheel_speeds", _forward, n=2000, warmup=100),
        Stage("kinematics.body_velocity", _inverse, n=2000, warmup=100),
    ]
