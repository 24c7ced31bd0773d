"""Turn the ways a /dev node fails to open into errors that say what to do.

The three device families of the robot each have their group on Debian/Ubuntu: cameras
``video``, I2C buses ``i2c``, serial ports ``dialout``. A missing node and a permission
problem are the two failures every first-time user meets; both messages name the node, the
group the node actually belongs to (read from the node, falling back to the usual one) and
the command that fixes it.
"""

from __future__ import annotations

import errno
import grp
import os
import stat

from robotd.errors import DeviceNotFoundError, DevicePermissionError, HardwareError

# What each kind of device is called in messages, its usual group, and how to find it.
KINDS: dict[str, tuple[str, str, str]] = {
    "camera": (
        "camera",
        "video",
        "plug the camera in and check `ls -l /dev/video* /dev/v4l/by-id/` and the udev rule "
        "in systemd/ (or set camera.device to the node)",
    ),
    "i2c": (
        "I2C bus",
        "i2c",
        "load the driver (`sudo modprobe i2c-dev`, and list it in /etc/modules-load.d/) and "
        "check `i2cdetect -l` for the bus the MPU6050 is on (imu.i2c_bus)",
    ),
    "serial": (
        "serial port",
        "dialout",
        "plug the microcontroller in and check `ls -l /dev/serial/by-id/` and the udev rule "
        "in systemd/ (or set mcu.port)",
    ),
}


def _group_of(path: str, fallback: str) -> str:
    try:
        gid = os.stat(path).st_gid
        return grp.getgrgid(gid).gr_name
    except (OSError, KeyError):
        return fallback


def missing_error(path: str, kind: str) -> DeviceNotFoundError:
    """The error for a node that does not exist."""
    what, _, hint = KINDS[kind]
    return DeviceNotFoundError(f"{what} {path} does not exist: {hint}")


def permission_error(path: str, kind: str) -> DevicePermissionError:
    """The error for a node this user may not open, naming its group and the fix."""
    what, usual_group, _ = KINDS[kind]
    group = _group_of(path, usual_group)
    try:
        mode = stat.filemode(os.stat(path).st_mode)
    except OSError:
        mode = "?"
    return DevicePermissionError(
        f"permission denied opening {what} {path} (mode {mode}, group {group!r}): add this "
        f"user to the group with `sudo usermod -aG {group} $USER` and log out and back in "
        f"(under systemd: SupplementaryGroups={group} in the unit)"
    )


def error_from_oserror(path: str, kind: str, err: OSError) -> HardwareError:
    """Map an OSError from opening ``path`` to the matching robotd error (caller raises from)."""
    if err.errno in (errno.ENOENT, errno.ENODEV, errno.ENXIO):
        return missing_error(path, kind)
    if err.errno in (errno.EACCES, errno.EPERM):
        return permission_error(path, kind)
    what = KINDS[kind][0]
    return HardwareError(f"cannot open {what} {path}: {err.strerror or err}")


def check_node(path: str, kind: str) -> None:
    """Raise a clear error unless ``path`` exists and this user may read and write it.

    Raises:
        DeviceNotFoundError: no such node (or a dangling udev symlink).
        DevicePermissionError: it exists but this user lacks read/write access.
    """
    if not os.path.exists(path):
        raise missing_error(path, kind)
    if not os.access(path, os.R_OK | os.W_OK):
        raise permission_error(path, kind)
