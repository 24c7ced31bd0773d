"""The match log's channels: what the daemon writes, each with its JSON Schema.

Every message the daemon publishes (pose, health, cnn, markers, truth) is logged on a
channel of the same name whose schema is that message's definition in
robotd/net/messages.schema.json, made self-contained; ``commands`` holds each request the
command socket received (as text: it may be anything a peer sent) with the reply it got.
Times: log time = when the daemon wrote it, publish time = when the message was made
(both wall-clock ns).
"""

from __future__ import annotations

import json
from typing import Any, Final

from robotd.matchlog.writer import Channel

PUBLISHED_TOPICS: Final = ("pose", "health", "cnn", "markers", "truth")
COMMANDS_TOPIC: Final = "commands"
SCHEMA_PREFIX: Final = "robotd."

COMMANDS_SCHEMA: Final = {
    "type": "object",
    "description": "one request to the command socket and the reply it got",
    "required": ["request", "reply"],
    "properties": {
        "request": {"type": "string", "description": "the request's bytes as UTF-8 text"},
        "reply": {"type": "object", "description": "the reply (messages.schema.json: reply)"},
    },
}


def daemon_channels(schema: dict[str, Any]) -> list[Channel]:
    """The channels of a daemon's match log, from the message contract ``schema``
    (:func:`robotd.net.schema.load_schema`)."""
    defs = schema["$defs"]
    out = [
        Channel(
            topic,
            SCHEMA_PREFIX + topic,
            "jsonschema",
            json.dumps({"$ref": f"#/$defs/{topic}", "$defs": defs}).encode(),
        )
        for topic in PUBLISHED_TOPICS
    ]
    out.append(
        Channel(
            COMMANDS_TOPIC,
            SCHEMA_PREFIX + COMMANDS_TOPIC,
            "jsonschema",
            json.dumps({**COMMANDS_SCHEMA, "$defs": defs}).encode(),
        )
    )
    return out
