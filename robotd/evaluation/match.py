"""The fast match evaluation: ``run_match(cfg, duration_s, seed, plot=None)``.

The daemon's own pipeline (:class:`robotd.daemon.pipeline.Pipeline`: the measurement feed,
the EKF, the frame plan, the order of a frame's fixes, the motion controller and the
safety gate) against a simulated robot, in simulated time on a
:class:`~robotd.sensors.clock.ManualClock`, as fast as the CPU allows (no threads, no
sockets). What stands in for the hardware and the match:

- the world (:class:`robotd.sim.world.World`): a rigid body driven by four wheels with
  slip, other robots on the field, the ball;
- the microcontroller (:class:`firmware_iface.mcu_model.McuModel`, the model behind the
  simulated MCU): first-order motors, encoders, watchdog; it receives the real
  ``WheelSpeeds`` messages and sends the real ``Odometry`` telemetry, which reach the
  pipeline as the MCU bridge hands them over (:meth:`Pipeline.odometry_message`);
- the gyro (:mod:`robotd.evaluation.gyro`): the register-level fake MPU6050 read by the
  real driver, bias calibrated at rest, eq. 7's heading;
- the camera: :class:`robotd.sim.omni.OmniRenderer` frames at the true pose, at
  ``camera.fps``; each frame goes through what the vision task runs
  (:class:`robotd.vision.cnn.CnnLocalizer` with the line mark from the filter's heading,
  and the line compass and line fit when the pipeline's frame plan says so). The CNN's
  answer (and the compass's) reaches the pipeline ``CNN_LATENCY_S`` after capture, the
  line fit ``LINE_FIT_LATENCY_S`` after that, each applied at the capture time. One
  inference at a time: a frame captured while one is in flight is dropped, as the grab
  thread drops it;
- the player: match-like reference motion (:func:`robotd.sim.trajectories.match_random`)
  tracked from the *estimate*, sent to the pipeline's motion controller as a short
  velocity command every control tick, as a behaviour layer would; the controller's
  limiter and the safety gate make the wheel command. So estimation errors move the
  robot, as in a match;
- one kidnapping: at a seeded time the robot is picked up and put down 2.5-5 m from
  where it is (heading kept: the gyro is carried with it); the report's ``kidnap_m`` says
  how far.

The robot first stands still for the gyro calibration, is then placed on its start spot
(``set_pose``, as at kick-off; never inside or against another robot: the kick-off waits
until the spot is ``KICKOFF_CLEARANCE_M`` clear) and the match clock starts. Metrics: see
:mod:`robotd.evaluation.report`.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from robotd.angles import wrap_angle
from robotd.config.schema import Config
from robotd.control import FieldVelocity
from robotd.daemon.pipeline import Pipeline
from robotd.evaluation.gyro import Gyro
from robotd.evaluation.report import MatchTrace, summarize, write_plot
from robotd.field import Grid, field_preset
from robotd.sensors.imu.calibration import MAX_WINDOWS as CAL_MAX_WINDOWS
from robotd.sim.body_accel import mean_body_accel

log = logging.getLogger(__name__)

PHYSICS_DT_S = 0.005  # world, motors and gyro polling step (the 200 Hz gyro rate)
CONTROL_EVERY = 2  # control at 100 Hz (const.CONTROL_RATE_HZ)
TRACE_EVERY = 2  # errors sampled at 100 Hz
# Capture -> the CNN's (and the compass's) answer reaching the pipeline: one inference of
# the shipped model and the daemon's hand-over. The daemon's own share measures 13-17 ms
# p99 from a frame's arrival to its pose (docs/STATUS.md); the camera's transfer is less
# than a frame period on the robot.
CNN_LATENCY_S = 0.015
LINE_FIT_LATENCY_S = 0.003  # ... and the line fit's, after the CNN's pose is out
# The player's velocity command lapses this soon unless renewed: it is renewed every tick.
PLAYER_COMMAND_TIMEOUT_S = 0.05
CALIBRATION_MARGIN_S = 0.3  # still time beyond imu.bias_calibration_s before kick-off
KICKOFF_CLEARANCE_M = 0.2  # the referee puts the robot down this far (rim to rim) from others
KICKOFF_MAX_WAIT_S = 10.0  # ...waiting for a robot on the spot to drive off, at most this long
TRACK_GAIN_1_S = 2.0  # reference tracking: field velocity per metre of error
TRACK_HEADING_GAIN_1_S = 3.0
AVOID_RANGE_M = 0.8  # clearance (m, rim to rim) at which the driver starts to steer away
AVOID_PUSH_M_S = 2.0  # speed away from another robot at contact
AVOID_LOOKAHEAD_S = 0.4  # steer away from where the other robot will be
FIELD_PUSH_GAIN_1_S = 2.0  # back into the playing area: m/s per metre outside it
HOLD_TOLERANCE_M = 0.05  # at a standing reference the driver stops within this...
HOLD_TOLERANCE_DEG = 2.0  # ...and this, and moves again beyond twice as much
KIDNAP_MIN_M, KIDNAP_MAX_M = 2.5, 5.0
MATCH_AREA = (0.75, 0.75, 6.0, 8.25)  # x0, y0, x1, y1 (m): inside the 6.75 x 9 m grid
T0_NS = 1_000_000_000


@dataclass
class _InFlight:
    """A frame's answers on their way: the CNN's (and the compass's) due at ``cnn_due_ns``,
    then the line fit's (computed then, from ``white``) at ``fit_due_ns``."""

    t_capture_ns: int
    cnn_due_ns: int
    fit_due_ns: int
    result: Any
    true_xy: tuple[float, float]
    prior: tuple[float, float, float]  # the filter's pose at capture (the line fit's start)
    compass: Any = None  # the line compass's reading of the same frame (or None)
    white: Any = None  # the frame's whiteness grid for the line fit (None: no fit)
    cnn_done: bool = False


@dataclass
class _Kidnap:
    t_s: float
    to: tuple[float, float]
    before: Any  # the reference up to the kidnapping (a Trajectory)
    done: bool = False


def _kidnap_spot(
    rng: np.random.Generator, x: float, y: float,
    clear: Callable[[float, float], bool] | None = None,
) -> tuple[float, float]:  # fmt: skip
    """A spot in MATCH_AREA KIDNAP_MIN_M..KIDNAP_MAX_M from (x, y) m (and ``clear(tx, ty)``
    when given); the last one drawn if 1000 draws found none."""
    x0, y0, x1, y1 = MATCH_AREA
    for _ in range(1000):
        tx, ty = float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1))
        if KIDNAP_MIN_M <= math.hypot(tx - x, ty - y) <= KIDNAP_MAX_M and (
            clear is None or clear(tx, ty)
        ):
            break
    return tx, ty


def _after_kidnap(seed: int, duration_s: float, kidnap: _Kidnap, heading: float) -> Any:
    """The reference: ``kidnap.before``, then match motion from ``kidnap.to``."""
    from robotd.sim.trajectories import kidnapping, match_random

    tx, ty = kidnap.to
    after = match_random(
        seed + 1, duration_s - kidnap.t_s + 1.0, area=MATCH_AREA, start=(tx, ty, heading)
    )
    return kidnapping(kidnap.before, after, t_jump_s=kidnap.t_s)


def _reference(seed: int, duration_s: float, rng: np.random.Generator) -> tuple[Any, _Kidnap]:
    """Match-like motion with one kidnapping between 35 % and 65 % of the match."""
    from robotd.sim.trajectories import match_random

    t_k = float(rng.uniform(0.35, 0.65)) * duration_s
    before = match_random(seed, t_k + 1.0, area=MATCH_AREA)
    x, y, th = before.pose_at(t_k)
    kidnap = _Kidnap(t_k, _kidnap_spot(rng, x, y), before)
    return _after_kidnap(seed, duration_s, kidnap, th), kidnap


def run_match(cfg: Config, duration_s: float, seed: int, plot: str | None = None) -> dict[str, Any]:
    """Run one simulated match of ``duration_s`` seconds; the metrics as a JSON-ready dict.

    Keys (at least): ``rmse_m``, ``max_err_m`` (outside the kidnapping window),
    ``heading_rmse_deg``, ``recover_s``, ``vision_reject_frac``; see
    :func:`robotd.evaluation.report.summarize`. ``plot``: PNG path for the paths and the
    error over time. Raises ModelError when the CNN model is missing, ValueError for a
    non-positive duration.
    """
    if not duration_s > 0:
        raise ValueError(f"duration_s must be > 0, got {duration_s}")
    wall0 = time.perf_counter()
    trace = MatchRig(cfg, duration_s, seed).run()
    trace.wall_s = time.perf_counter() - wall0
    result = summarize(trace)
    if plot:
        write_plot(plot, trace, result)
        result["plot"] = str(plot)
    return result


def run_goto(
    cfg: Config, duration_s: float, seed: int, goal: tuple[float, float, float]
) -> dict[str, Any]:
    """Stand at the world's start pose (the grid's centre, facing +y_f) for the gyro
    calibration, then ``goto`` ``goal`` (x, y m, θ rad) for ``duration_s`` s: no player, no
    kidnapping, what `robotd sim` does when a base station sends ``set_pose``, ``start``
    and ``goto``. Returns the pipeline's counts, the final estimate and truth (x, y, θ),
    and the motion mode at the end.
    """
    if not duration_s > 0:
        raise ValueError(f"duration_s must be > 0, got {duration_s}")
    rig = MatchRig(cfg, duration_s, seed, goal=goal)
    rig.run()
    est = rig.pipeline.estimate_now()
    return {
        "duration_s": duration_s,
        "counts": dict(rig.trace.pipeline_counts),
        "est": (est.x, est.y, est.theta),
        "truth": rig.world.pose,
        "mode": rig.pipeline.motion.mode,
    }


class MatchRig:
    """One match: the simulated robot and the pipeline it runs (see the module docstring).

    ``goal``: instead of a player and a kidnapping, stand at the world's start pose and
    drive to this goal (x, y m, θ rad) with the motion controller's ``goto``.
    """

    def __init__(
        self,
        cfg: Config,
        duration_s: float,
        seed: int,
        *,
        goal: tuple[float, float, float] | None = None,
    ) -> None:
        from firmware_iface.mcu_model import McuModel
        from robotd.sensors.clock import ManualClock
        from robotd.sim.omni import OmniRenderer
        from robotd.sim.world import World
        from robotd.vision.cnn import CnnLocalizer

        self.cfg, self.duration_s, self.seed = cfg, duration_s, seed
        rng = np.random.default_rng([seed, 0x3A7C])
        self.goal = goal
        if goal is None:
            self.ref, self.kidnap = _reference(seed, duration_s, rng)
        else:  # no player: the world's start pose, no kidnapping
            from robotd.sim.trajectories import Hold

            g = Grid()
            self.ref = Hold(g.width_m / 2, g.height_m / 2, math.pi / 2, duration_s + 1.0)
            self.kidnap = _Kidnap(math.inf, (math.nan, math.nan), self.ref, done=True)
        self.cnn = CnnLocalizer.from_config(cfg)
        self.renderer = OmniRenderer(cfg, seed)
        self.world = World(cfg, seed)
        self.clock = ManualClock(T0_NS)
        self.mcu = McuModel(
            ticks_per_rev=cfg.drive.ticks_per_rev,
            max_wheel_speed_rad_s=cfg.drive.max_wheel_speed_rad_s, t_s=0.0,
        )  # fmt: skip
        # The true heading, unwrapped, at each physics step end (ns, rad): the chip senses
        # the world at its own sample instants (less its filter delay), not at our poll.
        self.heading_log: deque[tuple[int, float]] = deque([(T0_NS, 0.0)], maxlen=64)
        # (step end ns, true heading rad, field velocity of that step from the displacement):
        # the accelerometer senses how the body actually moved, contacts included.
        self.motion_log: deque[tuple[int, float, float, float]] = deque(
            [(T0_NS, 0.0, 0.0, 0.0)], maxlen=64
        )
        self.gyro_period_ns = round(1e9 / cfg.imu.rate_hz)
        self.gyro = Gyro(cfg, seed, self.clock, self._true_rate_at, self._true_accel_at)
        self.pipeline = Pipeline(cfg, self.clock)
        self.ekf = self.pipeline.ekf
        self.lines = self.pipeline.lines
        self.frame_period_ns = round(1e9 / cfg.camera.fps)
        self.frames_dropped = 0  # captured while an inference was in flight
        self.grid = Grid()
        self.in_flight: _InFlight | None = None
        self.holding = False
        px0, py0, px1, py1 = field_preset(cfg.field.preset).playing_area
        inset = cfg.sim.robot_radius_m
        self.keep_in = (px0 + inset, py0 + inset, px1 - inset, py1 - inset)
        self.t_start_ns = T0_NS
        self.trace = MatchTrace(duration_s=duration_s, seed=seed, kidnap_t_s=self.kidnap.t_s)

    # --- time ------------------------------------------------------------------------

    def _mcu_s(self, t_ns: int) -> float:
        return (t_ns - T0_NS) / 1e9

    def _step_world(self, t_ns: int) -> None:
        """Advance MCU, world and gyro by one physics step ending at ``t_ns``."""
        from firmware_iface import messages as m

        pipeline = self.pipeline
        for msg in self.mcu.advance(self._mcu_s(t_ns)):
            pipeline.mcu_seen(t_ns)
            if isinstance(msg, m.Odometry):  # the MCU clock is the match clock from T0_NS
                t_end = T0_NS + msg.mcu_time_us * 1000
                pipeline.odometry_message(
                    msg.mcu_time_us, msg.ticks, t_end_ns=t_end, received_ns=t_ns
                )
        contacts = getattr(self.world, "contacts", 0)
        self.world.step(PHYSICS_DT_S, np.asarray(self.mcu.omega, dtype=np.float64))
        if getattr(self.world, "contacts", 0) != contacts:
            self.trace.contact_t_s.append((t_ns - self.t_start_ns) / 1e9)
        last = self.heading_log[-1][1]
        self.heading_log.append((t_ns, last + self.world.velocity[2] * PHYSICS_DT_S))
        self.motion_log.append((t_ns, self.world.pose[2], *self.world.moved_velocity))
        self.clock.advance(PHYSICS_DT_S)
        samples = self.gyro.poll()
        for sample in samples:
            pipeline.gyro(sample)
        if samples:
            pipeline.gyro_seen(samples[-1].t_ns)

    def _true_heading_at(self, t_ns: int) -> float:
        """The unwrapped true heading (rad) at ``t_ns``, linear between physics steps."""
        log = self.heading_log
        if t_ns <= log[0][0]:
            return log[0][1]
        prev = log[0]
        for entry in log:
            if t_ns <= entry[0]:
                f = (t_ns - prev[0]) / max(entry[0] - prev[0], 1)
                return prev[1] + f * (entry[1] - prev[1])
            prev = entry
        return log[-1][1]

    def _true_rate_at(self, t_ns: int) -> float:
        """The mean turn rate (rad/s) over the gyro sample period centred on ``t_ns``.

        The world's rate is constant per 5 ms physics step, as long as a gyro sample period;
        sampling that staircase at instants would alias (a step counted twice or skipped
        as the chip's clock slips against ours). The average over the sample period is
        what a real gyro's anti-alias filter delivers for a smooth motion.
        """
        half = self.gyro_period_ns // 2
        a = self._true_heading_at(t_ns - half)
        return (self._true_heading_at(t_ns + half) - a) / (2 * half / 1e9)

    def _true_accel_at(self, t_ns: int) -> tuple[float, float]:
        """The body's true planar acceleration (m/s², robot frame) round ``t_ns``."""
        return mean_body_accel(self.motion_log, t_ns, self.gyro_period_ns)

    def run(self) -> MatchTrace:
        # Stand still for the gyro calibration, then kick-off at the reference start.
        start = self.ref.pose_at(0.0)
        self.world.kidnap(*start)
        n_cal = math.ceil((self.cfg.imu.bias_calibration_s + CALIBRATION_MARGIN_S) / PHYSICS_DT_S)
        # A robot bumped while it stands (another robot drives into it) fails the
        # calibration's stillness test: stand on until a still window (or the last allowed).
        n_max = n_cal + (CAL_MAX_WINDOWS + 1) * math.ceil(
            self.cfg.imu.bias_calibration_s / PHYSICS_DT_S
        )
        for k in range(n_max):
            if k >= n_cal and self.gyro.calibrated:
                break
            self._stand_one_step()
        if not self.gyro.calibrated:
            raise RuntimeError("gyro calibration did not finish while the robot stood still")
        # A robot shoved off its spot while it stood is put back for the kick-off (the
        # referee's placement): set_pose below must tell the truth. The referee never puts
        # it down inside or against another robot (the world would resolve that overlap as
        # a jump of centimetres in one step, a push no robot can make): while another
        # robot is on the spot, ours stands and the kick-off waits.
        for _ in range(math.ceil(KICKOFF_MAX_WAIT_S / PHYSICS_DT_S)):
            if self._spot_clear(start[0], start[1]):
                break
            self._stand_one_step()
        self.world.kidnap(*start)
        t_start = self.t_start_ns = self.clock.now_ns()
        self.gyro.heading.set_offset_for(start[2])  # the heading button at kick-off
        self.pipeline.set_pose(t_start, *start)
        self.pipeline.gate.start(t_start)
        if self.goal is not None:
            self.pipeline.motion.goto(t_start, *self.goal)
        self.trace.gyro_bias_error_dps = math.degrees(self.gyro.bias_error_rad_s)
        next_capture = t_start
        n = round(self.duration_s / PHYSICS_DT_S)
        for k in range(n):
            t_ns = self.clock.now_ns()
            t_match = (t_ns - t_start) / 1e9
            if not self.kidnap.done and t_match >= self.kidnap.t_s:
                self._kidnap_now()
            if k % CONTROL_EVERY == 0:
                self._control(t_ns, t_match)
            self._deliver_due(t_ns)
            if t_ns >= next_capture:
                self._capture(t_ns)
                next_capture += self.frame_period_ns
            if k % TRACE_EVERY == 0:
                self._record(t_ns, t_match)
            self._step_world(t_ns + round(PHYSICS_DT_S * 1e9))
        self.trace.ekf_stats = self.ekf.stats.as_dict()
        self.trace.detections_s = [(t - t_start) / 1e9 for t in self.ekf.stats.kidnap_times_ns]
        self.trace.contacts = int(getattr(self.world, "contacts", 0))
        self.trace.pipeline_counts = {
            **vars(self.pipeline.counts), "frames_dropped": self.frames_dropped,
            "feed_dropped": self.pipeline.feed.dropped,
        }  # fmt: skip
        return self.trace

    # --- pieces ----------------------------------------------------------------------

    def _stand_one_step(self) -> None:
        """One physics step with the wheels commanded to stand (before the kick-off)."""
        from firmware_iface import messages as m

        self.mcu.handle(
            m.WheelSpeeds(wheel_rad_s=(0.0, 0.0, 0.0, 0.0)), self._mcu_s(self.clock.now_ns())
        )
        self._step_world(self.clock.now_ns() + round(PHYSICS_DT_S * 1e9))

    def _kidnap_now(self) -> None:
        """Pick the robot up and put it down KIDNAP_MIN_M..KIDNAP_MAX_M from where it is.

        The spot was drawn from the reference's pose, and the driver can lag that by
        metres (seed 10606: the spot was 0.36 m from the robot, no kidnapping at all);
        then a spot is drawn again from the robot's own position, clear of the others,
        and the reference after the jump starts there.
        """
        x, y, th = self.world.pose

        def carried() -> float:
            return math.hypot(self.kidnap.to[0] - x, self.kidnap.to[1] - y)

        drawn_m = carried()
        if not KIDNAP_MIN_M <= drawn_m <= KIDNAP_MAX_M:
            rng = np.random.default_rng([self.seed, 0x4B1D])
            self.kidnap.to = _kidnap_spot(rng, x, y, self._spot_clear)
            heading = self.kidnap.before.pose_at(self.kidnap.t_s)[2]
            self.ref = _after_kidnap(self.seed, self.duration_s, self.kidnap, heading)
            log.info("kidnap spot re-drawn %.2f m from the robot (the reference's was %.2f m)",
                     carried(), drawn_m)  # fmt: skip
        self.world.kidnap(*self.kidnap.to, th)
        self.kidnap.done = True
        self.trace.kidnap_m = carried()

    def _spot_clear(self, x: float, y: float) -> bool:
        """No other robot within KICKOFF_CLEARANCE_M (rim to rim) of our body at (x, y)."""
        r = self.cfg.sim.robot_radius_m
        return all(
            math.hypot(ox - x, oy - y) - orad - r >= KICKOFF_CLEARANCE_M
            for ox, oy, orad in getattr(self.world, "obstacles", ())
        )

    def _control(self, t_ns: int, t_match: float) -> None:
        """One control tick: the player's velocity from the estimate, then the pipeline's
        motion controller and safety gate make the wheel command the MCU gets."""
        from firmware_iface import messages as m

        pipeline = self.pipeline
        if self.goal is None:
            self._play(t_ns, t_match)
        step, _ = pipeline.control(t_ns)
        if step.output.reason is not None:
            self.trace.gate_stops += 1
        w = step.output.wheel_rad_s
        self.mcu.handle(
            m.WheelSpeeds(wheel_rad_s=(float(w[0]), float(w[1]), float(w[2]), float(w[3]))),
            self._mcu_s(t_ns),
        )

    def _play(self, t_ns: int, t_match: float) -> None:
        """The player: track the reference from the estimate, as a short velocity command."""
        pipeline = self.pipeline
        est = pipeline.estimate_at(t_ns)
        rx, ry, rth = self.ref.pose_at(t_match)
        vx, vy, om = self.ref.velocity_at(t_match)
        dth = wrap_angle(rth - est.theta)
        want = FieldVelocity(
            vx + TRACK_GAIN_1_S * (rx - est.x),
            vy + TRACK_GAIN_1_S * (ry - est.y),
            om + TRACK_HEADING_GAIN_1_S * dth,
        )
        # At a standing reference, stand still once close enough (with hysteresis), as a
        # robot at its goal does, instead of chasing every few-cm move of the estimate.
        err = math.hypot(rx - est.x, ry - est.y)
        resting = math.hypot(vx, vy) < 1e-3 and abs(om) < 1e-3
        tol, tol_th = HOLD_TOLERANCE_M, math.radians(HOLD_TOLERANCE_DEG)
        if not resting or err > 2 * tol or abs(dth) > 2 * tol_th:
            self.holding = False
        elif err < tol and abs(dth) < tol_th:
            self.holding = True
        if self.holding:
            want = FieldVelocity()
        want = self._keep_on_field(self._avoid(want), est.x, est.y)
        pipeline.motion.command_velocity(
            t_ns, want.vx, want.vy, want.omega, PLAYER_COMMAND_TIMEOUT_S
        )

    def _avoid(self, want: FieldVelocity) -> FieldVelocity:
        """Steer around the other robots, as a match robot does with its obstacle detection.

        The robot's own obstacle perception is not part of this project; the rig stands in
        for it with the true relative positions (the estimator never sees them). Within
        ``AVOID_RANGE_M`` of another robot the velocity component towards it is removed
        and a push away is added, stronger the closer it is.
        """
        x, y, _ = self.world.pose
        vx, vy = want.vx, want.vy
        t = self.world.t_s
        for opp in getattr(self.world, "opponents", ()):
            ox, oy, _ = opp.pose_at(t + AVOID_LOOKAHEAD_S)
            r = opp.radius_m
            dx, dy = x - ox, y - oy
            d = math.hypot(dx, dy)
            clear = d - r - self.cfg.sim.robot_radius_m
            if d < 1e-6 or clear > AVOID_RANGE_M:
                continue
            nx, ny = dx / d, dy / d  # away from the other robot
            towards = -(vx * nx + vy * ny)
            if towards > 0:
                vx, vy = vx + towards * nx, vy + towards * ny
            push = AVOID_PUSH_M_S * (1.0 - max(clear, 0.0) / AVOID_RANGE_M)
            vx, vy = vx + push * nx, vy + push * ny
        return FieldVelocity(vx, vy, want.omega)

    def _keep_on_field(self, want: FieldVelocity, x: float, y: float) -> FieldVelocity:
        """Stay inside the playing area (by the robot's own estimate), as a player does."""
        x0, y0, x1, y1 = self.keep_in
        vx, vy = want.vx, want.vy
        if x < x0:
            vx = max(vx, FIELD_PUSH_GAIN_1_S * (x0 - x))
        elif x > x1:
            vx = min(vx, -FIELD_PUSH_GAIN_1_S * (x - x1))
        if y < y0:
            vy = max(vy, FIELD_PUSH_GAIN_1_S * (y0 - y))
        elif y > y1:
            vy = min(vy, -FIELD_PUSH_GAIN_1_S * (y - y1))
        return FieldVelocity(vx, vy, want.omega)

    def _capture(self, t_ns: int) -> None:
        """A camera frame at ``t_ns``: what the vision task runs on it, off the filter."""
        if self.in_flight is not None:  # the executor is busy: the grab thread drops it
            self.frames_dropped += 1
            return
        x, y, th = self.world.pose
        obstacles = list(getattr(self.world, "obstacles", ()))
        ball = getattr(self.world, "ball", None)
        image = self.renderer.render(x, y, th, obstacles=obstacles, ball=ball)
        pipeline = self.pipeline
        prior = pipeline.frame_prior(t_ns)
        plan = pipeline.plan_frame(t_ns)
        result = self.cnn.infer(image, prior.theta)  # the line mark uses the filter's θ_f
        self.trace.infer_s.append(result.infer_s)
        reading = white = None
        if self.lines is not None and image.shape[:2] == self.lines.frame_shape:
            white, reading = self.lines.look(image, compass=plan.compass, keep_white=plan.fit)
        cnn_due = t_ns + round(CNN_LATENCY_S * 1e9)
        self.in_flight = _InFlight(
            t_ns, cnn_due, cnn_due + round(LINE_FIT_LATENCY_S * 1e9), result, (x, y),
            (prior.x, prior.y, prior.theta), reading, white,
        )  # fmt: skip

    def _deliver_due(self, t_ns: int) -> None:
        """Hand the pipeline what the frame in flight has ready by ``t_ns``."""
        f = self.in_flight
        if f is not None and not f.cnn_done and f.cnn_due_ns <= t_ns:
            self._deliver_cnn(f)
            f.cnn_done = True
            if f.white is None:
                self.in_flight = f = None
        if f is not None and f.cnn_done and f.fit_due_ns <= t_ns:
            assert self.lines is not None
            fix = self.lines.fit_white(f.white, f.prior)
            if fix is not None:  # after the CNN: when unsure, the filter checks it against it
                self.pipeline.line_fix(f.t_capture_ns, fix)
            self.in_flight = None

    def _deliver_cnn(self, f: _InFlight) -> None:
        r = f.result
        try:
            true_cell = self.grid.cell_of(*f.true_xy)
        except ValueError:
            true_cell = -1
        kidnaps = self.ekf.stats.kidnaps
        before = self._live_error()
        accepted, _ = self.pipeline.vision_result(f.t_capture_ns, r, f.compass)
        if self.ekf.stats.kidnaps != kidnaps:  # a re-initialisation: did it help?
            t_s = (self.clock.now_ns() - self.t_start_ns) / 1e9
            self.trace.reinits.append((t_s, before, self._live_error()))
        fix_err = math.hypot(r.xy[0] - f.true_xy[0], r.xy[1] - f.true_xy[1])
        self.trace.fixes.append(
            (
                (f.t_capture_ns - self.t_start_ns) / 1e9,
                accepted if r.usable else None,
                int(r.cell) == true_cell,
                fix_err,
                float(r.p),
            )
        )

    def _live_error(self) -> float:
        """Distance (m) between the filter's live position and the true one now."""
        e = self.ekf.estimate(max(self.clock.now_ns(), self.ekf.t_ns or 0))
        x, y, _ = self.world.pose
        return math.hypot(e.x - x, e.y - y)

    def _record(self, t_ns: int, t_match: float) -> None:
        e = self.ekf.estimate(max(t_ns, self.ekf.t_ns or 0))
        x, y, th = self.world.pose
        self.trace.add(
            t_match, (x, y, th), (e.x, e.y, e.theta), e.sigma_xy_m, self.ref.pose_at(t_match)
        )
