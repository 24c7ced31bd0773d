"""robotd's client library for base-station code: a robot's pose, health and truth streams
as typed messages, and its command socket with a deadline (and CURVE keys where the
robot needs them). ``robotd monitor`` and ``robotd echo`` use it; docs/CLIENT.md shows
how.
"""

from robotd.client.commands import COMMAND_TIMEOUT_S, CommandClient, RobotUnreachableError
from robotd.client.messages import BadMessageError
from robotd.client.robot import Health, Message, Pose, RobotClient, Truth, parse_message

__all__ = [
    "COMMAND_TIMEOUT_S",
    "BadMessageError",
    "CommandClient",
    "Health",
    "Message",
    "Pose",
    "RobotClient",
    "RobotUnreachableError",
    "Truth",
    "parse_message",
]
