"""The behaviour of the robot's microcontroller, as a deterministic model with explicit time.

:class:`McuModel` is what :class:`firmware_iface.sim_mcu.SimulatedMcu` runs behind its pty,
and what the C reference firmware implements: the same watchdog, the same telemetry
schedule, the same answers. Time is passed in (seconds, any monotonic origin), so tests
can drive it step by step without threads or sleeps.

Modelled: first-order motors (time constant ``motor_tau_s``, solved exactly between
events), quadrature encoders (``ticks_per_rev``, int32 wrapping), the command watchdog
and link timeout, stall detection, a kicker that needs ``kicker_recharge_s`` between
kicks, the ball-catcher roller, the heading-offset button, the ball sensor, the battery
and an optional IMU source relayed as raw counts. NOT modelled: PWM quantisation, motor
current limits, encoder noise or missed edges, UART timing (bytes arrive when written).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any, Protocol

from firmware_iface import messages as m

BATTERY_LOW_V = 13.2  # 4S LiPo at 3.3 V per cell: time to stop and charge
STALL_DETECT_S = 0.3  # commanded but not turning for this long -> MOTORn_STALL
STALL_MIN_CMD_RAD_S = 1.0  # below this a motor may legitimately not overcome friction
STALL_RATIO = 0.1  # "not turning" = below this fraction of the command
BUTTONS_PERIOD_S = 0.5  # also sent on every change
BALL_PERIOD_S = 0.2  # also sent on every change
BALL_THRESHOLD_RAW = 512  # IR break-beam ADC: above = ball present
FW_VERSION = (1, 0, 0)
HISTORY_LEN = 4096


class ImuSource(Protocol):
    """Anything with the fake MPU6050's ``read_raw()`` (robotd/sim/fake_mpu6050.py)."""

    def read_raw(self) -> tuple[Any, Any, int]:
        """(accel xyz counts, gyro xyz counts, temperature counts)."""
        ...


@dataclass(frozen=True)
class Event:
    """One entry of the model's history: ``t_s`` (model clock), what, and details."""

    t_s: float
    kind: str
    detail: Any = None


def _int16(v: Any) -> int:
    return max(-0x8000, min(0x7FFF, int(v)))


def _wrap_i32(v: int) -> int:
    return ((v + 0x8000_0000) & 0xFFFF_FFFF) - 0x8000_0000


class McuModel:
    """The MCU's state machine. Not thread-safe: the owner serialises calls.

    ``handle(msg, t_s)`` applies one host message and returns the direct replies;
    ``advance(t_s)`` moves the physics to ``t_s`` and returns the telemetry due by then.
    Both take a non-decreasing ``t_s``.
    """

    def __init__(
        self,
        *,
        ticks_per_rev: int = 2048,
        motor_tau_s: float = 0.05,
        max_wheel_speed_rad_s: float = 60.0,
        imu: ImuSource | None = None,
        battery_v: float = 16.0,
        board: m.Board = m.Board.PYTHON_SIM,
        t_s: float = 0.0,
    ) -> None:
        if ticks_per_rev < 1 or motor_tau_s <= 0 or max_wheel_speed_rad_s <= 0:
            raise ValueError("ticks_per_rev >= 1, motor_tau_s > 0 and max speed > 0 required")
        self.ticks_per_rev = ticks_per_rev
        self.motor_tau_s = motor_tau_s
        self.max_wheel_speed_rad_s = max_wheel_speed_rad_s
        self.imu = imu
        self.board = board
        self.battery_v = battery_v
        self.kicker_recharge_s = 1.0
        self.history: deque[Event] = deque(maxlen=HISTORY_LEN)
        self.stalled = [False] * 4  # injected: the wheel is blocked
        self.heading_button = False
        self.heading_presses = 0
        self.ball_raw = 100
        self.boot(t_s, m.ResetCause.POWER_ON)

    # --- lifecycle ----------------------------------------------------------------------

    def boot(self, t_s: float, cause: m.ResetCause = m.ResetCause.EXTERNAL) -> list[m.Message]:
        """Power-on / reset: all state back to defaults; returns the unsolicited IDENTITY."""
        self.boot_t_s = t_s
        self.t_s = t_s
        self.reset_cause = cause
        self.config = m.SetConfig()
        self.cmd = [0.0] * 4
        self.omega = [0.0] * 4
        self.pos_ticks = [0.0] * 4
        self.last_cmd_t_s: float | None = None
        self.last_rx_t_s: float | None = None
        self.watchdog_tripped = False
        self.watchdog_trips = 0
        self.link_lost = False
        self.catcher_duty = 0
        self.kicks = 0
        self.last_kick_t_s = t_s - self.kicker_recharge_s
        self.rx_errors = 0
        self.faults = 0
        self.stall_time_s = [0.0] * 4
        self._next = {"odo": t_s, "imu": t_s, "status": t_s, "buttons": t_s, "ball": t_s}
        self._last_buttons: tuple[int, int] | None = None
        self._last_ball: int | None = None
        self._last_flags_faults: tuple[int, int] | None = None
        self._log("boot", cause.name)
        return [self.identity(nonce=0)]

    # --- inputs from tests / the world --------------------------------------------------

    def press_heading_button(self, pressed: bool = True) -> None:
        """Set the heading-offset button; a press (False -> True) counts once."""
        if pressed and not self.heading_button:
            self.heading_presses = (self.heading_presses + 1) & 0xFFFF
            self._log("button", "heading_offset")
        self.heading_button = pressed

    def set_ball(self, present: bool, raw: int | None = None) -> None:
        """Put a ball in (or take it out of) the catcher; ``raw`` overrides the ADC value."""
        self.ball_raw = raw if raw is not None else (900 if present else 100)

    @property
    def mcu_time_us(self) -> int:
        """The MCU's clock: microseconds since boot, wrapping at 2**32."""
        return round((self.t_s - self.boot_t_s) * 1e6) & 0xFFFF_FFFF

    @property
    def ticks(self) -> tuple[int, int, int, int]:
        """Cumulative encoder counts (int32, wrapping) as ODOMETRY reports them."""
        t = tuple(_wrap_i32(math.floor(p)) for p in self.pos_ticks)
        return (t[0], t[1], t[2], t[3])

    @property
    def flags(self) -> int:
        """STATUS.flags now."""
        f = 0
        if self.watchdog_tripped:
            f |= m.StatusFlag.WATCHDOG_TRIPPED
        if self.last_cmd_t_s is not None and not self.watchdog_tripped:
            f |= m.StatusFlag.MOTORS_ENABLED
        if self.t_s - self.last_kick_t_s >= self.kicker_recharge_s:
            f |= m.StatusFlag.KICKER_READY
        if self.catcher_duty:
            f |= m.StatusFlag.CATCHER_ON
        if self.link_lost:
            f |= m.StatusFlag.LINK_LOST
        return int(f)

    # --- host messages --------------------------------------------------------------

    def note_rx_error(self) -> None:
        """A malformed frame reached the MCU (counted in STATUS.rx_errors)."""
        self.rx_errors = (self.rx_errors + 1) & 0xFFFF

    def handle(self, msg: m.Message, t_s: float) -> list[m.Message]:
        """Apply one host message at ``t_s``; returns the replies it causes."""
        out = self.advance(t_s)
        self.last_rx_t_s = t_s
        self.link_lost = False
        if isinstance(msg, m.WheelSpeeds):
            lim = self.max_wheel_speed_rad_s
            self.cmd = [max(-lim, min(lim, w)) for w in msg.wheel_rad_s]
            self.last_cmd_t_s = t_s
            if self.watchdog_tripped:
                self.watchdog_tripped = False
                self._log("watchdog_clear")
        elif isinstance(msg, m.Heartbeat):
            out.append(m.HeartbeatAck(token=msg.token, mcu_time_us=self.mcu_time_us))
        elif isinstance(msg, m.IdentityRequest):
            out.append(self.identity(nonce=msg.nonce))
            # A (re)connecting host gets the input state at once, as its baseline
            # (PROTOCOL.md section 5): forget what was sent, so the next step resends it.
            self._last_buttons = self._last_ball = self._last_flags_faults = None
            out += self._telemetry_changes()
        elif isinstance(msg, m.SetConfig):
            self.config = msg.clamped()
            self._log("config", self.config)
            out.append(m.ConfigAck(**vars(self.config)))
        elif isinstance(msg, m.Kick):
            if self.watchdog_tripped or not self.flags & m.StatusFlag.KICKER_READY:
                self._log("kick_refused", msg.pulse_ms)
            else:
                self.kicks = (self.kicks + 1) & 0xFF
                self.last_kick_t_s = t_s
                self._log("kick", msg.pulse_ms)
        elif isinstance(msg, m.Catcher):
            self.catcher_duty = msg.duty_permille
            self._log("catcher", msg.duty_permille)
        out += self._status_if_changed()
        return out

    def identity(self, nonce: int) -> m.Identity:
        """The IDENTITY this MCU answers with."""
        caps = m.Capability.KICKER | m.Capability.CATCHER | m.Capability.BALL_SENSOR
        caps |= m.Capability.BUTTONS | m.Capability.BATTERY
        if self.imu is not None:
            caps |= m.Capability.IMU
        return m.Identity(
            nonce=nonce,
            fw_major=FW_VERSION[0],
            fw_minor=FW_VERSION[1],
            fw_patch=FW_VERSION[2],
            board=int(self.board),
            ticks_per_rev=self.ticks_per_rev,
            watchdog_timeout_ms=self.config.watchdog_timeout_ms,
            capabilities=int(caps),
            reset_cause=int(self.reset_cause),
        )

    # --- time --------------------------------------------------------------------------

    def advance(self, t_s: float) -> list[m.Message]:
        """Run the MCU up to ``t_s``: watchdog, motors, encoders; returns due telemetry."""
        out: list[m.Message] = []
        if t_s <= self.t_s:
            return out
        # Split the interval at the watchdog / link deadlines so they act at the right time.
        for deadline in sorted(self._deadlines()):
            if self.t_s < deadline < t_s:
                self._integrate(deadline)
                out += self._check_timeouts()
        self._integrate(t_s)
        out += self._check_timeouts()
        out += self._telemetry()
        out += self._status_if_changed()  # stall / IMU / battery faults found just now
        return out

    def _deadlines(self) -> list[float]:
        d = []
        if self.last_cmd_t_s is not None and not self.watchdog_tripped:
            d.append(self.last_cmd_t_s + self.config.watchdog_timeout_ms / 1000)
        if self.last_rx_t_s is not None and not self.link_lost:
            d.append(self.last_rx_t_s + self.config.link_timeout_ms / 1000)
        return d

    def _check_timeouts(self) -> list[m.Message]:
        cfg = self.config
        if (
            self.last_cmd_t_s is not None
            and not self.watchdog_tripped
            and self.t_s - self.last_cmd_t_s >= cfg.watchdog_timeout_ms / 1000 - 1e-9
        ):
            self.watchdog_tripped = True
            self.watchdog_trips = (self.watchdog_trips + 1) & 0xFFFF
            self.cmd = [0.0] * 4
            self._log("watchdog_trip", self.watchdog_trips)
        if (
            self.last_rx_t_s is not None
            and not self.link_lost
            and self.t_s - self.last_rx_t_s >= cfg.link_timeout_ms / 1000 - 1e-9
        ):
            self.link_lost = True
            self.catcher_duty = 0  # nobody is in control of the ball any more
            self._log("link_lost")
        return self._status_if_changed()

    def _integrate(self, t_s: float) -> None:
        dt = t_s - self.t_s
        if dt <= 0:
            return
        decay = math.exp(-dt / self.motor_tau_s)
        k = self.ticks_per_rev / (2 * math.pi)
        for i in range(4):
            target = 0.0 if self.stalled[i] else self.cmd[i]
            w0 = 0.0 if self.stalled[i] else self.omega[i]
            # Exact solution of dω/dt = (c - ω)/τ and of its integral over dt.
            self.omega[i] = target + (w0 - target) * decay
            self.pos_ticks[i] += k * (target * dt + (w0 - target) * self.motor_tau_s * (1 - decay))
            turning = abs(self.omega[i]) >= STALL_RATIO * abs(self.cmd[i])
            bit = int(m.Fault.MOTOR0_STALL) << i
            if abs(self.cmd[i]) >= STALL_MIN_CMD_RAD_S and not turning:
                self.stall_time_s[i] += dt
                if self.stall_time_s[i] >= STALL_DETECT_S and not self.faults & bit:
                    self.faults |= bit
                    self._log("stall", i)
            else:
                self.stall_time_s[i] = 0.0
                self.faults &= ~bit
        if self.battery_v < BATTERY_LOW_V:
            self.faults |= m.Fault.BATTERY_LOW
        else:
            self.faults &= ~m.Fault.BATTERY_LOW
        self.t_s = t_s

    def _due(self, key: str, period_s: float) -> bool:
        if period_s <= 0 or self.t_s < self._next[key] - 1e-9:
            return False
        # Keep the phase (no drift), but skip missed slots instead of bursting them.
        n = max(1, math.floor((self.t_s - self._next[key]) / period_s) + 1)
        self._next[key] += n * period_s
        return True

    def next_due_s(self) -> float:
        """The model time of the next scheduled telemetry or deadline (for a server's sleep)."""
        keys = ["odo", "status", "buttons", "ball"]
        if self.imu is not None and self.config.imu_period_ms:
            keys.append("imu")
        return min([self._next[k] for k in keys] + self._deadlines())

    def _telemetry(self) -> list[m.Message]:
        out: list[m.Message] = []
        c = self.config
        t_us = self.mcu_time_us
        if self._due("odo", c.odometry_period_ms / 1000):
            out.append(m.Odometry(mcu_time_us=t_us, ticks=self.ticks))
        if self.imu is not None and self._due("imu", c.imu_period_ms / 1000):
            out += self._imu_sample(t_us)
        buttons = (int(self.heading_button), self.heading_presses)
        if self._due("buttons", BUTTONS_PERIOD_S) or buttons != self._last_buttons:
            self._last_buttons = buttons
            out.append(m.Buttons(mcu_time_us=t_us, state=buttons[0], heading_presses=buttons[1]))
        present = int(self.ball_raw > BALL_THRESHOLD_RAW)
        if self._due("ball", BALL_PERIOD_S) or present != self._last_ball:
            self._last_ball = present
            out.append(m.Ball(mcu_time_us=t_us, present=present, raw=self.ball_raw & 0x3FF))
        if self._due("status", c.status_period_ms / 1000):
            out.append(self.status())
        return out

    def _telemetry_changes(self) -> list[m.Message]:
        """BUTTONS, BALL and STATUS where they differ from what was last sent."""
        t_us = self.mcu_time_us
        out: list[m.Message] = []
        buttons = (int(self.heading_button), self.heading_presses)
        if buttons != self._last_buttons:
            self._last_buttons = buttons
            out.append(m.Buttons(mcu_time_us=t_us, state=buttons[0], heading_presses=buttons[1]))
        present = int(self.ball_raw > BALL_THRESHOLD_RAW)
        if present != self._last_ball:
            self._last_ball = present
            out.append(m.Ball(mcu_time_us=t_us, present=present, raw=self.ball_raw & 0x3FF))
        return out + self._status_if_changed()

    def _imu_sample(self, t_us: int) -> list[m.Message]:
        assert self.imu is not None
        try:
            accel, gyro, temp = self.imu.read_raw()
        except Exception as err:  # an I2C error on the MCU: report, keep running
            if not self.faults & m.Fault.IMU_FAIL:
                self._log("imu_fail", repr(err))
            self.faults |= m.Fault.IMU_FAIL
            return []
        self.faults &= ~m.Fault.IMU_FAIL
        a = tuple(_int16(v) for v in accel)
        g = tuple(_int16(v) for v in gyro)
        return [
            m.ImuRaw(
                mcu_time_us=t_us,
                accel=(a[0], a[1], a[2]),
                gyro=(g[0], g[1], g[2]),
                temp=_int16(temp),
            )
        ]

    def status(self) -> m.Status:
        """STATUS now."""
        if self.last_cmd_t_s is None:
            age_ms = 0xFFFF
        else:
            # +1e-6: a deadline computed in floats lands a hair before the exact ms.
            age_ms = min(0xFFFF, int((self.t_s - self.last_cmd_t_s) * 1000 + 1e-6))
        return m.Status(
            mcu_time_us=self.mcu_time_us,
            battery_mv=max(0, min(0xFFFF, int(self.battery_v * 1000))),
            faults=int(self.faults),
            flags=self.flags,
            kicks=self.kicks,
            watchdog_trips=self.watchdog_trips,
            rx_errors=self.rx_errors,
            cmd_age_ms=age_ms,
        )

    def _status_if_changed(self) -> list[m.Message]:
        """An immediate STATUS when the safety state changes (watchdog trip, fault, ...)."""
        now = (self.flags & ~m.StatusFlag.KICKER_READY, int(self.faults))
        if now == self._last_flags_faults:
            return []
        self._last_flags_faults = now
        return [self.status()]

    def _log(self, kind: str, detail: Any = None) -> None:
        self.history.append(Event(self.t_s, kind, detail))

    def events(self, kind: str) -> list[Event]:
        """The history entries of one kind (``watchdog_trip``, ``kick``, ``boot``, ...)."""
        return [e for e in self.history if e.kind == kind]
