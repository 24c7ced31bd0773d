"""ZeroMQ: the pose/health/cnn PUB socket, the command socket (a ROUTER for REQ clients), the message schema.

See ``messages.schema.json`` for the contract (topics, commands, replies, ``"v": 1``).
"""

from robotd.net.commands import CommandServer, request
from robotd.net.publisher import Publisher
from robotd.net.schema import SCHEMA_VERSION, Command, CommandLimits, parse_command

__all__ = [
    "SCHEMA_VERSION",
    "Command",
    "CommandLimits",
    "CommandServer",
    "Publisher",
    "parse_command",
    "request",
]
