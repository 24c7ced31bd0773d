"""MotionController: commands (velocity, goto, stop) -> limited field velocity -> gated wheels.

The daemon calls :meth:`MotionController.step` at ``control.rate_hz`` with the fused
pose; the result's wheel speeds go to the MCU. Modes:

- ``idle``: no motion wanted;
- ``velocity``: a field-frame velocity command, which expires after its timeout
  (``control.velocity_timeout_s`` unless the command says otherwise); an expired
  command ramps down to rest;
- ``goto``: :class:`~robotd.control.navigation.GoToPoint` towards a goal; back to
  ``idle`` once reached.

Whatever the mode, :class:`~robotd.control.safety.SafetyGate` decides whether the
wheels turn; while it says no, the limiter is reset so that motion resumes from rest.
"""

from __future__ import annotations

from dataclasses import dataclass

from robotd.config.schema import Config
from robotd.control.navigation import STOP, FieldVelocity, Goal, GoToPoint, VelocityLimiter
from robotd.control.safety import GateOutput, SafetyGate, VelocityCommand
from robotd.kinematics import OmniDrive


@dataclass(frozen=True)
class MotionStep:
    """One control step: the gate's output plus the mode and the commanded field velocity."""

    output: GateOutput
    mode: str
    velocity: FieldVelocity
    goal_reached: bool = False


class MotionController:
    """See the module docstring. ``gate`` is exposed for start/stop/e-stop and liveness feeds."""

    def __init__(self, cfg: Config, drive: OmniDrive | None = None) -> None:
        d = cfg.drive
        self.drive = drive or OmniDrive(d.alpha_deg, l=d.center_to_wheel_m, r=d.wheel_radius_m)
        self.gate = SafetyGate.from_config(cfg, self.drive)
        self.nav = GoToPoint.from_config(cfg.control)
        self.limiter = VelocityLimiter(self.nav.limits)
        self.velocity_timeout_s = cfg.control.velocity_timeout_s
        self.mode = "idle"
        self._command: VelocityCommand | None = None

    def command_velocity(
        self, t_ns: int, vx: float, vy: float, omega: float, timeout_s: float | None = None
    ) -> None:
        """Drive at a field-frame velocity (m/s, m/s, rad/s) until ``timeout_s`` passes."""
        timeout = self.velocity_timeout_s if timeout_s is None else timeout_s
        if not timeout > 0:
            raise ValueError(f"velocity timeout must be > 0 s, got {timeout_s}")
        self._command = VelocityCommand(FieldVelocity(vx, vy, omega), t_ns, timeout)
        if self.mode == "goto":  # take over from where navigation left the command
            self.limiter.continue_from(t_ns, self.nav.limiter.last)
        self.mode = "velocity"

    def goto(self, t_ns: int, x: float, y: float, theta: float) -> None:
        """Drive to (x, y) m and heading θ rad in the field frame."""
        self.nav.set_goal(Goal(x, y, theta))
        if self.mode == "velocity":
            self.nav.limiter.continue_from(t_ns, self.limiter.last)
        self.mode = "goto"

    def halt(self, t_ns: int) -> None:
        """Drop any command: ramp down to rest (use the gate's stop/estop to cut motion)."""
        if self.mode == "goto":
            self.limiter.continue_from(t_ns, self.nav.limiter.last)
        self.nav.goal = None
        self._command = None
        self.mode = "idle"

    def step(self, t_ns: int, x: float, y: float, theta: float) -> MotionStep:
        """One control step at ``t_ns`` from the fused pose (m, m, rad)."""
        reached = False
        if self.mode == "goto":
            nav = self.nav.update(t_ns, x, y, theta)
            velocity, reached = nav.velocity, nav.reached
            if reached and nav.velocity == STOP:
                self.halt(t_ns)
        else:
            want = STOP
            if self.mode == "velocity" and self._command is not None:
                if self._command.active(t_ns):
                    want = self._command.velocity
                else:
                    self._command = None
                    self.mode = "idle"
            velocity = self.limiter.limit(t_ns, want)
        out = self.gate.apply(t_ns, velocity, theta)
        if out.reason is not None:
            # Stopped by the gate: forget the ramp so motion resumes from rest.
            self.limiter.reset(t_ns)
            self.nav.limiter.reset(t_ns)
            velocity = STOP
        return MotionStep(out, self.mode, velocity, reached)
