"""The 100 Hz control task: command state -> field velocity -> safety gate -> wheel command.

Modes (robotd.control.MotionController): ``idle``, ``velocity`` (a field-frame command
that lapses after its timeout), ``goto`` (GoToPoint from the fused pose). Every tick
passes the safety gate (robotd.control.safety.SafetyGate: start/stop, e-stop, stale
sensors, lost pose, lost MCU link) and sends WHEEL_SPEEDS to the MCU, zeros included:
that stream is the MCU watchdog's proof of life (firmware_iface PROTOCOL.md).

:meth:`Motion.stop_now` is synchronous: it zeroes the command state and queues a zero
wheel command at once, so a signal handler or a task failure stops the motors before it
awaits anything.
"""

from __future__ import annotations

import logging
from collections.abc import Awaitable, Callable
from typing import TYPE_CHECKING, Any, Final, Protocol

import numpy as np

from robotd.config import Config
from robotd.daemon.loops import RateLoop
from robotd.errors import CommandError

if TYPE_CHECKING:
    from robotd.daemon.health import Component
    from robotd.daemon.pipeline import Pipeline
    from robotd.sensors.clock import Clock

log = logging.getLogger(__name__)

# epoll wakes asyncio up to 1 ms late (whole-ms timeouts): the control loop spins out
# the last 1.1 ms of each period instead (robotd.daemon.loops), for its 2 ms jitter budget.
CONTROL_SPIN_S: Final = 0.0011


class WheelSink(Protocol):
    """Where wheel commands go (the MCU bridge)."""

    def send_wheels_soon(self, wheels: np.ndarray) -> None:
        """Queue the four wheel speeds (rad/s) now, synchronously."""

    def send_wheels(self, wheels: np.ndarray) -> Awaitable[None]:
        """The control loop's send."""


class Motion:
    """Command state and the control loop of one daemon (robotd.control.MotionController).

    ``pipeline``: the rules (its control tick makes the wheel command); ``wheels``: where
    the commands go; ``recovered(name)``: whether a failed task works again (its hold
    ends); ``pose_rate_hz()``: the pose stream's rate now (for health); ``comp``: the
    ``control`` health component.
    """

    def __init__(
        self,
        cfg: Config,
        pipeline: Pipeline,
        clock: Clock,
        *,
        wheels: WheelSink,
        recovered: Callable[[str], bool],
        pose_rate_hz: Callable[[], float],
        comp: Component,
    ) -> None:
        self.cfg = cfg
        self.pipeline = pipeline
        self.clock = clock
        self.wheels = wheels
        self.recovered = recovered
        self.comp = comp
        self.pose_rate_hz = pose_rate_hz
        self.ctl = self.pipeline.motion
        self.gate = self.ctl.gate
        self.loop = RateLoop(
            cfg.control.rate_hz,
            spin_s=min(CONTROL_SPIN_S, 0.5 / cfg.control.rate_hz),
            clock_ns=self.clock.now_ns,
        )
        self.stop_reason: str | None = "not_started"
        self.last_wheels = np.zeros(self.ctl.drive.n_wheels)
        self.goals_reached = 0
        self.last_gate_reason: str | None = None
        self.holds: dict[str, str] = {}  # failed task -> why the wheels are held at zero

    @property
    def mode(self) -> str:
        """idle, velocity or goto."""
        return self.ctl.mode

    # --- commands (called on the loop by the command handler) ---------------------------

    def start(self) -> None:
        """Allow motion (the gate still checks sensors, pose and link each tick)."""
        now = self.clock.now_ns()
        if self.gate.estop_reason is not None:
            self.gate.clear_estop(now)
        self.gate.start(now)
        self.stop_reason = None
        self.last_gate_reason = None

    def stop(self, reason: str = "stop command") -> None:
        """Stop now and refuse motion until the next start."""
        self.gate.stop(self.clock.now_ns())
        self.stop_now(reason)

    def goto(self, x: float, y: float, theta: float | None) -> dict[str, Any]:
        """Drive to (x, y) m, ending at ``theta`` rad (None: the heading now)."""
        self._require_started("goto")
        now = self.clock.now_ns()
        goal_theta = self.pipeline.ekf.estimate().theta if theta is None else theta
        self.ctl.goto(now, x, y, goal_theta)
        return {"goal": {"x": x, "y": y, "theta": goal_theta}}

    def velocity(self, vx: float, vy: float, omega: float, timeout_s: float | None) -> None:
        """Drive at this field-frame velocity (m/s, m/s, rad/s) for ``timeout_s`` s."""
        self._require_started("velocity")
        self.ctl.command_velocity(self.clock.now_ns(), vx, vy, omega, timeout_s)

    def _require_started(self, what: str) -> None:
        if not self.gate.started:
            reason = self.gate.estop_reason or self.stop_reason or "not started"
            raise CommandError(f"motion is stopped ({reason}); send start first")

    def hold(self, name: str, reason: str) -> None:
        """Zero the wheels now and keep them at zero until ``release(name)`` (a task failed).

        Unlike :meth:`stop_now` the command is kept: a goto resumes (from rest) once the
        failed part works again, a velocity command resumes if it has not expired.
        """
        if name not in self.holds:
            log.warning("motors held: %s", reason)
        self.holds[name] = reason
        now = self.clock.now_ns()
        self.ctl.limiter.reset(now)
        self.ctl.nav.limiter.reset(now)
        self.last_wheels = np.zeros(self.ctl.drive.n_wheels)
        self.wheels.send_wheels_soon(self.last_wheels)

    def release(self, name: str) -> None:
        """End the hold of ``name`` (its task runs again)."""
        if self.holds.pop(name, None) is not None:
            log.info("motors released: %s works again", name)

    def stop_now(self, reason: str) -> None:
        """Drop the command and send zero wheels at once (sync; safe from a signal handler).

        The limiter is reset too: this is a stop, not a ramp-down.
        """
        if self.mode != "idle" or np.any(self.last_wheels != 0):
            log.info("motors stop: %s", reason)
        now = self.clock.now_ns()
        self.ctl.halt(now)
        self.ctl.limiter.reset(now)
        self.ctl.nav.limiter.reset(now)
        self.stop_reason = reason
        self.last_wheels = np.zeros(self.ctl.drive.n_wheels)
        self.wheels.send_wheels_soon(self.last_wheels)

    # --- the loop -------------------------------------------------------------------------

    def step(self, t_ns: int) -> np.ndarray:
        """One control tick at ``t_ns``: the wheel speeds (rad/s) to send."""
        was = self.mode
        out, est = self.pipeline.control(t_ns)
        if out.goal_reached and was == "goto" and self.mode == "idle":
            self.goals_reached += 1
            self.stop_reason = "goal reached"
            log.info("goal reached", extra={"fields": {"x": round(est.x, 3), "y": round(est.y, 3)}})
        elif was == "velocity" and self.mode == "idle":
            self.stop_reason = "velocity command expired"
        if out.output.reason != self.last_gate_reason:
            if out.output.reason is not None and self.gate.started:
                log.info("safety gate holds the motors: %s", out.output.reason)
            self.last_gate_reason = out.output.reason
        for name in [n for n in self.holds if self.recovered(n)]:
            self.release(name)
        if self.holds:
            self.ctl.limiter.reset(t_ns)  # start again from rest when released
            self.ctl.nav.limiter.reset(t_ns)
            return np.zeros(self.ctl.drive.n_wheels)
        return out.output.wheel_rad_s

    async def run(self) -> None:
        """The control task: :meth:`step` at ``[control] rate_hz`` on an absolute schedule."""
        comp = self.comp
        comp.latencies["jitter"] = self.loop.jitter
        comp.ok()
        async for _tick_ns in self.loop:
            # The actual time, not the scheduled tick: a command stamped between the two
            # would otherwise look like it came from the future and count as expired.
            wheels = self.step(self.clock.now_ns())
            self.last_wheels = wheels
            await self.wheels.send_wheels(wheels)
            comp.tick("ticks")

    def snapshot(self) -> dict[str, Any]:
        """The ``motion`` part of the health message."""
        reason: str | None
        if self.gate.started and self.holds:
            reason = "; ".join(self.holds.values())
        elif self.gate.started:
            reason = self.last_gate_reason
        else:
            reason = self.gate.estop_reason or self.stop_reason or "not_started"
        return {
            "enabled": bool(self.gate.started),
            "mode": self.mode,
            "stop_reason": reason,
            "pose_rate_hz": self.pose_rate_hz(),
        }
