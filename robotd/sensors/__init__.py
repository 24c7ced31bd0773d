"""Sensors: the gyro (robotd.sensors.imu) and the omni camera (robotd.sensors.camera).

Backends by name, imported lazily (python-can's ``BACKENDS``; a missing driver is a clear
error, not an import crash): config picks one with ``imu.backend`` / ``camera.backend``; the
hardware transport can be injected (``bus=``, ``capture_factory=``; gpiozero's
``pin_factory``).

- IMU: ``mpu6050`` (smbus2 on /dev/i2c-N), ``mcu`` (samples relayed by the microcontroller;
  feed them with ``McuImuSource.feed``), ``sim`` (the same MPU6050 driver against
  :class:`robotd.sim.fake_mpu6050.FakeMPU6050`).
- Camera: ``v4l2`` (OpenCV CAP_V4L2), ``file`` (a recording), ``sim`` (a render callable).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from robotd.errors import ConfigError, HardwareError
from robotd.sensors.clock import MONOTONIC, Clock

if TYPE_CHECKING:
    import numpy as np

    from robotd.config.schema import CameraSection, ImuSection
    from robotd.sensors.camera.base import FrameSource
    from robotd.sensors.imu.source import ImuSource

IMU_BACKENDS = {
    "mpu6050": "robotd.sensors.imu.mpu6050_source:Mpu6050Source",
    "sim": "robotd.sensors.imu.mpu6050_source:Mpu6050Source",
    "mcu": "robotd.sensors.imu.mcu:McuImuSource",
}
CAMERA_BACKENDS = {
    "v4l2": "robotd.sensors.camera.v4l2:V4l2FrameSource",
    "file": "robotd.sensors.camera.file:FileFrameSource",
    "sim": "robotd.sensors.camera.sim:SimFrameSource",
}


def _load(kind: str, table: dict[str, str], name: str) -> Any:
    if name not in table:
        raise ConfigError(f"{kind}.backend = {name!r}: must be one of {', '.join(sorted(table))}")
    module_name, _, attr = table[name].partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as err:
        raise HardwareError(
            f"{kind} backend {name!r} needs the Python package {err.name!r}, which is not "
            "installed: `pip install -e .` installs the daemon's dependencies"
        ) from err
    return getattr(module, attr)


def open_imu(
    cfg: ImuSection, *, bus: Any = None, clock: Clock = MONOTONIC, seed: int = 0
) -> ImuSource:
    """The IMU source that ``cfg.backend`` names (not started).

    ``bus`` replaces the smbus2 bus (``mpu6050``) or the fake chip (``sim``; default a new
    ``FakeMPU6050(seed)`` on ``clock``, at rest). For ``mcu`` the returned source is fed by
    the MCU link. Raises DeviceNotFoundError / DevicePermissionError for /dev/i2c-N.
    """
    cls = _load("imu", IMU_BACKENDS, cfg.backend)
    if cfg.backend == "mcu":
        return cls(
            gyro_range_dps=cfg.gyro_range_dps,
            accel_range_g=cfg.accel_range_g,
            z_sign=cfg.z_sign,
            rate_hz=cfg.rate_hz,
            bias_calibration_s=cfg.bias_calibration_s,
            dlpf_cfg=cfg.dlpf_cfg,
            clock=clock,
        )
    from robotd.sensors.imu.mpu6050 import Mpu6050, open_smbus

    if bus is None and cfg.backend == "sim":
        from robotd.sim.fake_mpu6050 import FakeMPU6050

        bus = FakeMPU6050(seed, address=cfg.address, clock=clock.now_ns)
    elif bus is None:
        bus = open_smbus(cfg.i2c_bus)
    driver = Mpu6050(
        bus,
        address=cfg.address,
        rate_hz=cfg.rate_hz,
        gyro_range_dps=cfg.gyro_range_dps,
        accel_range_g=cfg.accel_range_g,
        dlpf_cfg=cfg.dlpf_cfg,
        use_fifo=cfg.read_mode == "fifo",
        clock=clock,
    )
    return cls(driver, z_sign=cfg.z_sign, bias_calibration_s=cfg.bias_calibration_s)


def open_camera(
    cfg: CameraSection,
    *,
    render: Callable[[int], np.ndarray] | None = None,
    capture_factory: Any = None,
    realtime: bool = True,
    clock: Clock = MONOTONIC,
    render_ahead: bool = False,
    delivery_s: float = 0.0,
) -> FrameSource:
    """The frame source that ``cfg.backend`` names (not started).

    ``sim`` needs ``render(t_ns) -> image`` and takes ``render_ahead`` / ``delivery_s``
    (robotd.sensors.camera.sim); ``v4l2`` takes an optional ``capture_factory``.
    """
    cls = _load("camera", CAMERA_BACKENDS, cfg.backend)
    if cfg.backend == "sim":
        if render is None:
            raise ConfigError("camera.backend = 'sim' needs a render callable (the simulator's)")
        return cls(
            render,
            cfg.fps,
            realtime=realtime,
            max_frame_age_s=cfg.max_frame_age_s,
            clock=clock,
            render_ahead=render_ahead,
            delivery_s=delivery_s,
        )
    if cfg.backend == "file":
        if not cfg.path:
            raise ConfigError("camera.backend = 'file' needs camera.path (a video or a folder)")
        return cls(
            cfg.path,
            speed=cfg.file_speed,
            loop=cfg.file_loop,
            fps=cfg.fps,
            max_frame_age_s=cfg.max_frame_age_s,
            clock=clock,
        )
    return cls(
        cfg.device,
        width=cfg.width,
        height=cfg.height,
        fps=cfg.fps,
        fourcc=cfg.fourcc,
        max_frame_age_s=cfg.max_frame_age_s,
        capture_factory=capture_factory,
        clock=clock,
    )
