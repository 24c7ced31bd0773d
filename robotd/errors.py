"""The one small exception tree of robotd.

Configuration errors (the user must change a file or a flag) are kept apart from
runtime faults (hardware, link, model): the daemon refuses to start on the first
and degrades, reports and retries on the second.
"""

from __future__ import annotations


class RobotdError(Exception):
    """Base of every error robotd raises on purpose."""


class ConfigError(RobotdError, ValueError):
    """A configuration value is missing, misspelt, of the wrong type or out of range.

    The message names the key, the bad value and what is allowed.
    """


class HardwareError(RobotdError):
    """A device (camera, IMU, serial port) is absent, refuses, or misbehaves."""


class DeviceNotFoundError(HardwareError):
    """The /dev node (or I2C bus, or serial port) does not exist."""


class DevicePermissionError(HardwareError):
    """The node exists but this user may not open it (group video / i2c / dialout)."""


class SensorTimeoutError(HardwareError):
    """A sensor stopped delivering data within its deadline."""


class ModelError(RobotdError):
    """An ONNX model is missing, unreadable, or does not match the config."""


class LocalizationError(RobotdError):
    """A localization method cannot produce an estimate (e.g. too few markers)."""


class CommandError(RobotdError):
    """A command on the command socket is malformed or not allowed now."""
