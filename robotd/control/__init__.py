"""Motion: go-to-point navigation (paper 2.4), limits, eq. 3-5 wheel speeds and safety."""

from robotd.control.motion import MotionController, MotionStep
from robotd.control.navigation import FieldVelocity, Goal, GoToPoint, MotionLimits, VelocityLimiter
from robotd.control.safety import GateOutput, SafetyGate, VelocityCommand

__all__ = [
    "FieldVelocity",
    "GateOutput",
    "GoToPoint",
    "Goal",
    "MotionController",
    "MotionLimits",
    "MotionStep",
    "SafetyGate",
    "VelocityCommand",
    "VelocityLimiter",
]
