"""The enumerations and bit fields of the MCU protocol (re-exported by messages.py)."""

from __future__ import annotations

import enum

__all__ = ["Board", "Button", "Capability", "Fault", "MsgType", "ResetCause", "StatusFlag"]


class Board(enum.IntEnum):
    """Who answers IDENTITY.board."""

    ATMEGA2560 = 1  # the reference firmware on real hardware
    PYTHON_SIM = 2  # firmware_iface.sim_mcu
    SIMAVR = 3  # the reference firmware built with the plant model, run in simavr


class Capability(enum.IntFlag):
    """IDENTITY.capabilities: what this MCU build has."""

    IMU = 0x01
    KICKER = 0x02
    CATCHER = 0x04
    BALL_SENSOR = 0x08
    BUTTONS = 0x10
    BATTERY = 0x20


class ResetCause(enum.IntEnum):
    """IDENTITY.reset_cause (the AVR's MCUSR, reduced)."""

    UNKNOWN = 0
    POWER_ON = 1
    EXTERNAL = 2
    BROWN_OUT = 3
    WATCHDOG = 4  # the MCU's own hardware watchdog: the firmware hung


class Fault(enum.IntFlag):
    """STATUS.faults: conditions the host should know about (latched while true)."""

    MOTOR0_STALL = 0x0001
    MOTOR1_STALL = 0x0002
    MOTOR2_STALL = 0x0004
    MOTOR3_STALL = 0x0008
    BATTERY_LOW = 0x0010
    IMU_FAIL = 0x0020
    RX_OVERFLOW = 0x0040  # the MCU's UART receive buffer overflowed: bytes were lost


class StatusFlag(enum.IntFlag):
    """STATUS.flags: the MCU's safety state."""

    WATCHDOG_TRIPPED = 0x01  # no WHEEL_SPEEDS within the timeout: motors forced to 0
    MOTORS_ENABLED = 0x02  # a fresh wheel command is being applied
    KICKER_READY = 0x04  # capacitor charged, a KICK would fire
    CATCHER_ON = 0x08
    LINK_LOST = 0x10  # no valid frame at all within link_timeout_ms


class Button(enum.IntFlag):
    """BUTTONS.state bits."""

    HEADING_OFFSET = 0x01  # the paper's button: robot placed along +y_f


class MsgType(enum.IntEnum):
    """The header's type byte."""

    IDENTITY_REQUEST = 0x01
    WHEEL_SPEEDS = 0x02
    HEARTBEAT = 0x03
    KICK = 0x04
    CATCHER = 0x05
    SET_CONFIG = 0x06
    IDENTITY = 0x81
    ODOMETRY = 0x82
    IMU_RAW = 0x83
    BUTTONS = 0x84
    BALL = 0x85
    STATUS = 0x86
    HEARTBEAT_ACK = 0x87
    CONFIG_ACK = 0x88
