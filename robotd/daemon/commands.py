"""What each command on the command socket does (validation happened in robotd.net.schema).

A handler either changes state and returns the reply's fields, or raises CommandError
with the reason and changes nothing.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from robotd.errors import CommandError
from robotd.net.schema import Command

if TYPE_CHECKING:
    from robotd.daemon.service import Daemon


HISTORY_MAX = 10_000


class CommandHandler:
    """Dispatches validated commands to the daemon's parts."""

    def __init__(self, daemon: Daemon) -> None:
        self.daemon = daemon
        # Names of the commands carried out (for tests and post-mortems), the newest
        # HISTORY_MAX: a flood of valid commands must not grow memory without bound.
        self.history: list[str] = []

    async def handle(self, command: Command) -> dict[str, Any]:
        """Carry out ``command``; returns the reply's extra fields."""
        method = getattr(self, f"_cmd_{command.name}", None)
        if method is None:  # the schema and this class disagree: a bug, say so
            raise CommandError(f"no handler for {command.name}")
        fields: dict[str, Any] = method(**command.args)
        self.history.append(command.name)
        if len(self.history) > 2 * HISTORY_MAX:
            del self.history[:-HISTORY_MAX]
        return fields

    def _cmd_status(self) -> dict[str, Any]:
        d = self.daemon
        est = d.pipeline.estimate_now()
        pose = {
            "x": est.x, "y": est.y, "theta": est.theta, "vx": est.vx, "vy": est.vy,
            "omega": est.omega, "source": est.source,
            "cov": [float(c) if math.isfinite(c) else 0.0 for c in est.cov3.reshape(-1)],
        }  # fmt: skip
        return {"pose": pose, "health": d.health_message()}

    def _cmd_start(self) -> dict[str, Any]:
        self.daemon.motion.start()
        return {"motion": self.daemon.motion.snapshot()}

    def _cmd_stop(self) -> dict[str, Any]:
        self.daemon.motion.stop("stop command")
        return {"motion": self.daemon.motion.snapshot()}

    def _cmd_goto(self, x: float, y: float, theta: float | None = None) -> dict[str, Any]:
        return self.daemon.motion.goto(x, y, theta)

    def _cmd_velocity(
        self, vx: float, vy: float, omega: float, timeout: float | None = None
    ) -> dict[str, Any]:
        self.daemon.motion.velocity(vx, vy, omega, timeout)
        return {"timeout": timeout or self.daemon.cfg.control.velocity_timeout_s}

    def _cmd_set_heading_offset(self, theta: float = math.pi / 2) -> dict[str, Any]:
        return {"theta": self.daemon.set_heading(theta)}

    def _cmd_set_pose(self, x: float, y: float, theta: float) -> dict[str, Any]:
        d = self.daemon
        d.pipeline.set_pose(d.clock.now_ns(), x, y, theta)
        d.heading_offset_for(theta)
        d.publish_pose()
        return {"pose": {"x": x, "y": y, "theta": theta}}

    def _cmd_set_rate(self, hz: float) -> dict[str, Any]:
        self.daemon.pose_loop.set_rate(hz)  # bounds: robotd.net.schema (0.1-1000 Hz)
        return {"hz": hz}
