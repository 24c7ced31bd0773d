"""The base-station map UI (the angle-of-arrival report, section 3.1.5): `robotd monitor`.

An aiohttp server subscribes to each robot's pose and health stream (ZeroMQ SUB) and
pushes them over a WebSocket to a small plain page (static/) that draws the field or
the marker room to scale; the page's controls reach each robot's command socket.
See docs/MONITOR.md.
"""

from robotd.monitor.links import RobotLink
from robotd.monitor.maps import MAP_PRESETS, map_for
from robotd.monitor.server import MonitorServer

__all__ = [
    "MAP_PRESETS",
    "MonitorServer",
    "RobotLink",
    "map_for",
]
