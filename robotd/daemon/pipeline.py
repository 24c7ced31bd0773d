"""The pipeline: the rules by which every input reaches the filter and every wheel command
leaves, in one place, on an injected clock.

One :class:`Pipeline` per robot. It is synchronous and owns no thread, socket or device:
the daemon's tasks (robotd.daemon.imu, .mcu_bridge, .vision, .motion) call it as their
inputs arrive in real time, and the fast match evaluation (robotd.evaluation.match) calls
the same methods in simulated time, as fast as the CPU allows. What it decides:

- **odometry**: cumulative encoder ticks from the MCU -> the mean wheel speeds (rad/s)
  over the MCU's own interval, stamped at the interval's middle (:class:`OdometryDecoder`);
- **gyro and odometry order**: both wait in :class:`~robotd.daemon.feed.MeasurementFeed`
  and reach the EKF in time order; the safety gate is told each sensor is fresh;
- **which frame gets what**: every frame the CNN; the line compass at most
  ``vision.line_compass_hz`` and the line fit at most ``vision.line_fit_hz`` (by capture
  time, :meth:`Pipeline.plan_frame`);
- **the order of a frame's fixes**: the feed is flushed up to the frame's capture time,
  then the compass heading, then the CNN fix (:meth:`Pipeline.vision_result`); the line
  fit comes last (:meth:`Pipeline.line_fix`), after the CNN fix it is checked against;
  every fix is applied at its capture time (the filter replays what came after);
- **pose fixes** (the markers), at their capture time after the feed up to it
  (:meth:`Pipeline.pose_fix`); **the operator's word**: a placement restarts the filter
  (:meth:`Pipeline.set_pose`), the heading button is a heading-only fix that wins over a
  confident filter (:meth:`Pipeline.heading_button`);
- **motion**: each control tick flushes the feed, tells the gate how sure the pose is and
  steps :class:`~robotd.control.motion.MotionController` (velocity / goto, limiter, safety
  gate) from the estimate at that tick (:meth:`Pipeline.control`).

Time: every method takes the times it needs as arguments (acquisition times on the
clock's scale); the clock itself is read for "now" only (the feed's wait, the estimate
published now).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Final

import numpy as np

from robotd.config import Config
from robotd.control.motion import MotionController, MotionStep
from robotd.daemon.feed import MeasurementFeed
from robotd.fusion.ekf import PoseEkf
from robotd.sensors.clock import MONOTONIC, Clock

if TYPE_CHECKING:
    from robotd.fusion.types import PoseEstimate
    from robotd.sensors.imu.source import GyroSample
    from robotd.vision.cnn import CnnResult
    from robotd.vision.compass import CompassReading
    from robotd.vision.linefit import FieldLines, LineFix

# An odometry interval outside (0, this] s is a reset or a lost stretch, not a speed sample.
ODOMETRY_MAX_GAP_S: Final = 0.5
# The heading button says nothing about position: a variance this wide leaves x, y alone.
HEADING_ONLY_XY_VAR_M2: Final = 1e4
HEADING_BUTTON_VAR_RAD2: Final = math.radians(1.0) ** 2  # the robot is placed by eye
# The line fit's pacing uses 0.9 of its period: frame times jitter, and a 30 fps camera at
# 15 Hz would otherwise miss every other due frame by a hair and run at 10 Hz.
FIT_PERIOD_SLACK: Final = 0.9


def _wrap_u32(d: int) -> int:
    return d & 0xFFFF_FFFF


def _wrap_i32(d: int) -> int:
    return ((d + 0x8000_0000) & 0xFFFF_FFFF) - 0x8000_0000


@dataclass(frozen=True)
class WheelInterval:
    """The wheels' mean angular speeds (rad/s) over one MCU odometry interval of ``dt_s``."""

    wheel_rad_s: np.ndarray
    dt_s: float


class OdometryDecoder:
    """Cumulative encoder ticks (ODOMETRY telemetry, MCU clock in µs) -> wheel speeds.

    The counters and the MCU clock are 32-bit and wrap; the first message after a
    (re)connect or an MCU reset is a baseline. :attr:`gaps` counts intervals outside
    (0, ODOMETRY_MAX_GAP_S] s, which give no speed.
    """

    def __init__(self, ticks_per_rev: int) -> None:
        self.ticks_per_rev = ticks_per_rev
        self._prev: tuple[int, tuple[int, ...]] | None = None
        self.gaps = 0

    def reset(self) -> None:
        """The next message is a new baseline (link reconnected, MCU reset)."""
        self._prev = None

    def feed(
        self, mcu_time_us: int, ticks: tuple[int, ...], ticks_per_rev: int | None = None
    ) -> WheelInterval | None:
        """The speeds since the previous message; None for a baseline or a gap."""
        prev, self._prev = self._prev, (mcu_time_us, tuple(ticks))
        if prev is None:
            return None
        dt = _wrap_u32(mcu_time_us - prev[0]) / 1e6
        if not 0 < dt <= ODOMETRY_MAX_GAP_S:
            self.gaps += 1
            return None
        tpr = ticks_per_rev or self.ticks_per_rev
        dticks = np.array([_wrap_i32(b - a) for a, b in zip(prev[1], ticks, strict=True)])
        return WheelInterval(dticks * (2.0 * math.pi / tpr) / dt, dt)


@dataclass(frozen=True)
class FramePlan:
    """What one frame gets besides the CNN: the line compass, the line fit."""

    compass: bool
    fit: bool


@dataclass
class VisionCounts:
    """How many frames got each look, and how many of each fix the EKF accepted."""

    cnn_results: int = 0
    cnn_usable: int = 0
    cnn_accepted: int = 0
    compass_runs: int = 0  # frames given to the line compass
    line_headings: int = 0  # compass headings accepted
    compass_readings: int = 0  # frames whose compass gave a heading
    fit_runs: int = 0  # frames given to the line fit
    line_fits: int = 0  # frames whose line fit gave a position
    line_fixes: int = 0  # line-fit positions accepted


class Pipeline:
    """See the module docstring. ``clock``: where "now" comes from (real or simulated)."""

    def __init__(self, cfg: Config, clock: Clock = MONOTONIC) -> None:
        self.cfg = cfg
        self.clock = clock
        self.ekf = PoseEkf.from_config(cfg)
        self.feed = MeasurementFeed(clock_ns=clock.now_ns)
        self.motion = MotionController(cfg)
        self.gate = self.motion.gate
        self.odometry = OdometryDecoder(cfg.drive.ticks_per_rev)
        self.lines: FieldLines | None = None
        if cfg.vision.method in ("cnn", "both"):
            from robotd.vision.linefit import FieldLines

            self.lines = FieldLines.from_config(cfg)
        self.counts = VisionCounts()
        self.last_cell: tuple[int, float] | None = None
        self._next_compass_ns = 0  # capture time from which the next frame gets the compass
        self._next_fit_ns = 0  # ... and the line fit

    # --- gyro and odometry --------------------------------------------------------------

    def gyro(self, sample: GyroSample) -> None:
        """One calibrated gyro sample, to the filter in time order."""
        self.feed.push(
            sample.t_ns, self.ekf.update_gyro, sample.rate_rad_s, sample.heading_rad, sample.accel
        )

    def gyro_seen(self, t_ns: int) -> None:
        """The gyro delivered a sample at ``t_ns`` (the safety gate's liveness)."""
        self.gate.sensor_seen("gyro", t_ns)

    def mcu_seen(self, t_ns: int) -> None:
        """A message came from the MCU at ``t_ns`` (the link is alive)."""
        self.gate.mcu_seen(t_ns)

    def odometry_message(
        self,
        mcu_time_us: int,
        ticks: tuple[int, ...],
        *,
        t_end_ns: int,
        received_ns: int,
        ticks_per_rev: int | None = None,
    ) -> WheelInterval | None:
        """One ODOMETRY message: the interval's speeds to the filter, stamped at its middle.

        ``t_end_ns``: the message's MCU time on the clock's scale (never after
        ``received_ns``, when it arrived). Returns the interval (None: baseline or gap).
        """
        interval = self.odometry.feed(mcu_time_us, ticks, ticks_per_rev)
        if interval is None:
            return None
        t_mid = min(t_end_ns, received_ns) - int(interval.dt_s * 0.5e9)
        self.feed.push(t_mid, self.ekf.update_wheels, interval.wheel_rad_s)
        self.gate.sensor_seen("odometry", received_ns)
        return interval

    def odometry_reset(self) -> None:
        """The next ODOMETRY message is a new baseline (the link reconnected, the MCU reset)."""
        self.odometry.reset()

    # --- vision -------------------------------------------------------------------------

    def frame_prior(self, t_ns: int) -> PoseEstimate:
        """The filter's estimate at a frame's capture time (its θ_f draws the line mark)."""
        return self.ekf.estimate(t_ns)

    def plan_frame(self, t_ns: int) -> FramePlan:
        """Whether the frame captured at ``t_ns`` gets the line compass and the line fit.

        The heading drifts by hundredths of a degree a second: ~10 compass readings a
        second bound it, and the other frames reach the pose without the ~1 ms it costs.
        The line fit (position, ~2.5 ms) at its own rate: on every frame of a 30 fps
        camera it would triple its cost for fixes 33 ms apart.
        """
        lines, v = self.lines, self.cfg.vision
        compass = fit = False
        if lines is not None and lines.use_compass and t_ns >= self._next_compass_ns:
            compass = True
            self.counts.compass_runs += 1
            self._next_compass_ns = t_ns + round(1e9 / v.line_compass_hz)
        if lines is not None and lines.fit is not None and t_ns >= self._next_fit_ns:
            fit = True
            self.counts.fit_runs += 1
            self._next_fit_ns = t_ns + round(FIT_PERIOD_SLACK * 1e9 / v.line_fit_hz)
        return FramePlan(compass, fit)

    def vision_result(
        self, t_ns: int, result: CnnResult, reading: CompassReading | None
    ) -> tuple[bool, bool | None]:
        """A frame's CNN result and compass reading, applied at its capture time ``t_ns``.

        Returns (CNN fix accepted, compass heading accepted or None without a reading).
        """
        c = self.counts
        c.cnn_results += 1
        if reading is not None or result.usable:
            self.feed.flush(until_ns=t_ns)  # the fixes land in time order, no replay
        heading_ok: bool | None = None
        if reading is not None:  # θ ≡ -ψ (mod 90°): robotd.vision.compass
            c.compass_readings += 1
            heading_ok = self.ekf.update_heading_mod(t_ns, -reading.psi_rad, reading.sigma_rad)
            c.line_headings += int(heading_ok)
        accepted = False
        if result.usable:
            c.cnn_usable += 1
            # update_cnn fuses the local mode with its local covariance; the whole-field
            # spread of result.cov is too wide to gate a wrong cell (robotd/fusion/vision.py).
            accepted = self.ekf.update_cnn(t_ns, result.probs, "cnn")
            self.last_cell = (int(result.cell), float(result.p))
        c.cnn_accepted += int(accepted)
        return accepted, heading_ok

    def line_fix(self, t_ns: int, fix: LineFix) -> bool:
        """A line-fit position of the frame captured at ``t_ns`` (after its CNN fix)."""
        self.counts.line_fits += 1
        ok = self.ekf.update_line_position(t_ns, fix.xy, fix.cov)
        self.counts.line_fixes += int(ok)
        return ok

    def pose_fix(
        self, t_ns: int, x: float, y: float, theta: float, cov: np.ndarray, source: str
    ) -> bool:
        """A full pose fix (x, y m, θ rad; 3x3 covariance) captured at ``t_ns`` (markers)."""
        self.feed.flush(until_ns=t_ns)
        return self.ekf.update_pose(t_ns, x, y, theta, cov, source)

    # --- the operator's word ------------------------------------------------------------

    def set_pose(self, t_ns: int, x: float, y: float, theta: float) -> None:
        """The robot was placed at (x, y, θ) at ``t_ns``: what was measured before goes in
        first, then the filter restarts there."""
        self.feed.flush_all()
        self.ekf.set_pose(t_ns, x, y, theta)

    def heading_button(self, t_ns: int, theta: float) -> bool:
        """The paper's button at ``t_ns``: the robot stands along ``theta`` (rad).

        The filter is told the heading with a tight variance and no position information.
        If its gate refuses that (it was confident of a very different heading), the
        operator's word wins: the pose is reset at the current position with the new
        heading. Returns whether the filter took it as a measurement.
        """
        self.feed.flush_all()  # what was measured before the press goes in first
        est = self.ekf.estimate(max(t_ns, self.ekf.t_ns or 0))
        cov = np.diag([HEADING_ONLY_XY_VAR_M2, HEADING_ONLY_XY_VAR_M2, HEADING_BUTTON_VAR_RAD2])
        if self.ekf.update_pose(t_ns, est.x, est.y, theta, cov, "heading_button"):
            return True
        self.ekf.set_pose(t_ns, est.x, est.y, theta)
        return False

    # --- the pose and motion ------------------------------------------------------------

    def estimate_at(self, t_ns: int) -> PoseEstimate:
        """The estimate at ``t_ns`` (about now): what is due from the feed applied first."""
        self.feed.flush()
        return self.ekf.estimate(max(t_ns, self.ekf.t_ns or 0))

    def estimate_now(self) -> PoseEstimate:
        """The estimate at the clock's now."""
        return self.estimate_at(self.clock.now_ns())

    def control(self, t_ns: int) -> tuple[MotionStep, PoseEstimate]:
        """One control tick at ``t_ns``: the gated wheel command and the pose it used."""
        est = self.estimate_at(t_ns)
        self.gate.pose_seen(t_ns, sigma_xy(est.cov3))
        return self.motion.step(t_ns, est.x, est.y, est.theta), est


def sigma_xy(cov3: np.ndarray) -> float:
    """Largest position std (m) of a 3x3 pose covariance; inf when it is not finite."""
    c = np.asarray(cov3, dtype=np.float64)[:2, :2]
    if not np.all(np.isfinite(c)):
        return math.inf
    return float(math.sqrt(max(0.0, float(np.linalg.eigvalsh(0.5 * (c + c.T))[-1]))))
