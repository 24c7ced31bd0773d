"""What a sensing task (vision, markers) may do with a result besides handing it to the
pipeline: the narrow interface the daemon gives those tasks instead of itself."""

from __future__ import annotations

from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Outlet:
    """``publish(topic, msg)``: a message on the PUB socket (dropped while none is bound);
    ``publish_pose()``: the pose now, at once, so a fix is out one inference after capture;
    ``clear_ahead(budget_s)``: wait for a control tick due within ``budget_s`` s, so the
    loop work that follows does not delay it (robotd.daemon.loops.RateLoop.clear_ahead)."""

    publish: Callable[[bytes, dict[str, Any]], None]
    publish_pose: Callable[[], object]
    clear_ahead: Callable[[float], Awaitable[None]]
