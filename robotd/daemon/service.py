"""The daemon: one asyncio service wiring sensors, vision, fusion, control and ZeroMQ.

One process, one loop (docs/ARCHITECTURE.md draws the data flow and the threads). What
blocks runs elsewhere: the camera grab and the I2C reads in their own threads
(robotd.sensors), onnxruntime in an executor (vision.py), the serial port through the MCU
link's transport. The EKF lives on
the loop and takes every measurement with its acquisition time; the CNN's result comes
one inference late and the filter replays it into its history.

Tasks (each under :class:`~robotd.daemon.supervisor.Supervisor`): ``mcu`` (link,
odometry, relayed gyro, buttons, status), ``imu`` (direct I2C, when configured),
``vision`` (camera + CNN), ``markers`` (360 camera + marker localizer, markers_source.py),
``control`` (100 Hz wheel commands), ``pose`` (publisher), ``health`` (health topic,
sd_notify STATUS and WATCHDOG), ``commands`` (the command socket, a ROUTER).
A task failure is logged, shown on ``health``, stops the motors, and the task restarts
with backoff. SIGTERM / SIGINT: the motors stop first, then everything closes.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import json
import logging
import math
import signal
import sys
import time
from typing import TYPE_CHECKING, Any, Final

import zmq.asyncio

from robotd.angles import wrap_angle
from robotd.config import Config
from robotd.daemon.affinity import LoopCpuPinning
from robotd.daemon.call_log import pipeline_channels
from robotd.daemon.commands import CommandHandler
from robotd.daemon.health import Health
from robotd.daemon.imu import ImuTask
from robotd.daemon.loops import RateLoop
from robotd.daemon.markers_source import MarkersTask
from robotd.daemon.mcu_bridge import McuBridge
from robotd.daemon.motion import Motion
from robotd.daemon.outlet import Outlet
from robotd.daemon.pipeline import Pipeline
from robotd.daemon.recording import RecordingPipeline
from robotd.daemon.sdnotify import SdNotifier
from robotd.daemon.supervisor import Supervisor
from robotd.daemon.vision import VisionTask
from robotd.matchlog.channels import COMMANDS_TOPIC
from robotd.matchlog.open import open_match_log
from robotd.matchlog.writer import LogWriter
from robotd.net.commands import CommandServer
from robotd.net.publisher import Publisher
from robotd.net.schema import (
    MAX_COMMAND_BYTES,
    SCHEMA_VERSION,
    TOPIC_HEALTH,
    TOPIC_POSE,
    TOPIC_TRUTH,
    CommandLimits,
    encode,
    pose_message,
    truth_message,
)
from robotd.net.security import CommandSecurity
from robotd.sensors.clock import MONOTONIC, Clock

if TYPE_CHECKING:
    from robotd.daemon.simrobot import SimHardware
    from robotd.fusion.types import PoseEstimate

log = logging.getLogger(__name__)

# The watchdog ping is withheld when the control loop or the pose publisher has not
# ticked for this long: the loop may turn while the pipeline is wedged.
PIPELINE_STALL_S: Final = 1.0
# Python's GIL hand-off interval (default 5 ms) bounds how long a busy sensor thread can
# hold the loop thread off; 1 ms keeps the 100 Hz control loop inside its jitter budget.
GIL_SWITCH_INTERVAL_S: Final = 0.001
# The longest a command request holds the loop (a `status` reply: ~0.6 ms measured in a
# flood, benchmarks/RESULTS.md "daemon.command_flood"), with room for a GIL hand-off: a
# control tick due sooner than this runs before the request.
COMMAND_WORK_S: Final = 0.0015
# The health component whose "ok" says a restarted task works again (default: its name).
RECOVERY_COMPONENT: Final = {
    "vision": "camera",
    "markers": "camera360",
    "pose": "publisher",
    "health": "daemon",
}


class Daemon:
    """The robotd service for ``cfg``; ``sim`` is the simulated robot to run against.

    ``clock``: where the daemon and its tasks read the time (the real monotonic clock on
    the robot). The rules from input to filter to wheels are one
    :class:`~robotd.daemon.pipeline.Pipeline`; the tasks only move data in and out.

    ``await daemon.run()`` serves until SIGTERM / SIGINT / :meth:`request_stop` (or
    ``duration_s``). Raises ConfigError before serving when an endpoint cannot be bound
    or the config cannot work; runtime faults never end :meth:`run`, they degrade health.
    """

    def __init__(
        self,
        cfg: Config,
        *,
        sim: SimHardware | None = None,
        notifier: SdNotifier | None = None,
        context: zmq.asyncio.Context | None = None,
        clock: Clock = MONOTONIC,
    ) -> None:
        self.cfg = cfg
        self.sim = sim
        self.clock = clock
        self.notifier = notifier or SdNotifier()
        self.health = Health(clock.now_ns)
        # With a match log the pipeline writes each call into it (robotd replay's input).
        self.pipeline = RecordingPipeline(cfg, clock) if cfg.log.dir else Pipeline(cfg, clock)
        self.ekf = self.pipeline.ekf
        self.feed = self.pipeline.feed  # odometry and gyro reach the EKF in time order
        self.supervisor = Supervisor(self.health, on_failure=self._on_task_failure)
        self._ctx = context or zmq.asyncio.Context()
        self._own_ctx = context is None
        self.pose_loop = RateLoop(cfg.net.pose_rate_hz, clock_ns=clock.now_ns)
        # Each task gets the narrow interfaces it needs, not the daemon.
        pipeline, health = self.pipeline, self.health
        self.imu = ImuTask(cfg, pipeline, health.component("imu"), sim)
        self.mcu = McuBridge(
            cfg, pipeline, clock, health.component("mcu"), imu=self.imu, sim=sim,
            heading_button=lambda: self.set_heading(math.pi / 2),
        )  # fmt: skip
        self.motion = Motion(
            cfg, pipeline, clock, wheels=self.mcu, recovered=self.task_recovered,
            pose_rate_hz=lambda: 1e9 / self.pose_loop.period_ns,
            comp=health.component("control"),
        )  # fmt: skip
        outlet = Outlet(self._publish, self.publish_pose, self.motion.loop.clear_ahead)
        self.vision = VisionTask(cfg, pipeline, clock, health, outlet, sim)
        self.markers = MarkersTask(cfg, pipeline, clock, health, outlet, sim)
        self.commands = CommandHandler(self)  # the command surface is the whole daemon
        self.pub: Publisher | None = None
        self.cmd: CommandServer | None = None
        self.matchlog: LogWriter | None = None  # with log.dir: every message, as MCAP
        self.started_ns = clock.now_ns()
        self.pose_seq = 0
        self.truth_seq = 0
        self.health_seq = 0
        self.ready = asyncio.Event()
        self._stop = asyncio.Event()
        self.stop_reason: str | None = None
        self._old_switch: float | None = None
        self._gc_frozen = False
        self._last_status = ""
        self._failed_at: dict[str, int] = {}
        pin = cfg.control.pin_loop
        self.pinning = LoopCpuPinning(cfg.control.loop_cpu) if pin else None

    # --- lifecycle --------------------------------------------------------------------

    async def start(self) -> None:
        """Bind the sockets, start the simulated robot (if any) and every task."""
        self.matchlog = await asyncio.to_thread(open_match_log, self.cfg, pipeline_channels())
        if self.matchlog is not None and isinstance(self.pipeline, RecordingPipeline):
            self.pipeline.attach(self.matchlog)
        self.pub = Publisher(self.cfg.net.pub_endpoint, context=self._ctx)
        try:
            self.cmd = CommandServer(
                self.cfg.net.cmd_endpoint,
                self.commands.handle,
                limits=CommandLimits.from_config(self.cfg),
                context=self._ctx,
                # loopback only, or CURVE with authorised clients (docs/SECURITY.md)
                security=CommandSecurity.from_config(self.cfg.net),
                # a control tick due within one request's work runs before the request
                before_request=lambda: self.motion.loop.clear_ahead(COMMAND_WORK_S),
                serving_share=self.cfg.net.command_serving_share,
                on_exchange=self._log_command,
            )
        except Exception:
            self.pub.close()
            raise
        self._old_switch = sys.getswitchinterval()
        sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
        if self.sim is not None:
            await self.sim.start()
        await self.vision.check_model()  # a missing model degrades health, never stops us
        await self.markers.check_map()  # likewise a missing or invalid marker map
        self._freeze_heap()  # before the tasks run: its one full pass starves none of them
        sup = self.supervisor
        sup.start("mcu", self.mcu.run)
        sup.start("imu", self.imu.run)
        sup.start("vision", self.vision.run)
        if self.markers.enabled:  # vision.method markers / both
            sup.start("markers", self.markers.run)
        sup.start("control", self.motion.run)
        sup.start("pose", self._pose_task, component="publisher")
        sup.start("health", self._health_task, component="daemon")
        sup.start("commands", self._command_task, component="commands")
        if self.pinning is not None:
            self.pinning.apply()  # the tasks' threads exist now; later ones: the health task
        self.health.component("daemon").ok()
        self.ready.set()
        self.notifier.ready(self.health.status_line())
        log.info(
            "robotd serving",
            extra={"fields": {"pub": self.pub.endpoint, "cmd": self.cmd.endpoint}},
        )

    def _freeze_heap(self) -> None:
        """Move every object made while starting (modules, models, the sim's scene) out of
        the cyclic garbage collector's reach: a full collection walks them all and holds
        the GIL, every thread stopped, for tens of ms in the daemon's process (16-25 ms
        measured, against 0.3-0.4 ms frozen: ``gc_full_unfrozen_ms`` and ``gc_full_ms`` of
        ``python -m robotd.bench.daemon --json``, docs/STATUS.md): several periods of the
        100 Hz control loop, whose jitter target is 2 ms."""
        gc.collect()
        gc.freeze()
        self._gc_frozen = True

    def request_stop(self, reason: str = "requested") -> None:
        """Ask :meth:`run` to stop (callable from signal handlers; idempotent)."""
        if not self._stop.is_set():
            self.stop_reason = reason
            self.motion.stop("shutdown: " + reason)  # motors first, before any await
            self._stop.set()

    async def run(self, *, duration_s: float | None = None, signals: bool = True) -> None:
        """Start, serve until stopped (or ``duration_s``), stop. Installs SIGTERM/SIGINT."""
        loop = asyncio.get_running_loop()
        installed: list[signal.Signals] = []
        if signals:
            for sig in (signal.SIGTERM, signal.SIGINT):
                with contextlib.suppress(NotImplementedError, RuntimeError):
                    loop.add_signal_handler(sig, self.request_stop, signal.Signals(sig).name)
                    installed.append(sig)
        try:
            await self.start()
            if duration_s is None:
                await self._stop.wait()
            else:
                with contextlib.suppress(TimeoutError):
                    async with asyncio.timeout(duration_s):
                        await self._stop.wait()
        finally:
            await self.stop()
            for sig in installed:
                loop.remove_signal_handler(sig)

    async def stop(self) -> None:
        """Stop the motors, then the tasks, the robot link, the sockets (idempotent)."""
        self.motion.stop_now("shutdown")
        self.notifier.stopping()
        with contextlib.suppress(Exception):
            await self.mcu.send_stop()  # one explicit zero command before the link closes
        await self.supervisor.stop()
        await self.vision.close()
        await self.markers.close()
        await self.mcu.close()
        await asyncio.to_thread(self.imu.close)
        if self.sim is not None:
            await self.sim.close()
        if self.cmd is not None:
            self.cmd.close()
        if self.pub is not None:
            self.pub.close()
        if self.matchlog is not None:
            if isinstance(self.pipeline, RecordingPipeline):
                self.pipeline.flush_log()
            await asyncio.to_thread(self.matchlog.close)  # the file's summary and footer
        if self._own_ctx:
            self._ctx.destroy(linger=0)
        if self.pinning is not None:
            self.pinning.undo()
        if self._old_switch is not None:
            sys.setswitchinterval(self._old_switch)
            self._old_switch = None
        if self._gc_frozen:
            gc.unfreeze()  # a process that goes on (a test run) may collect them again
            self._gc_frozen = False
        self.notifier.close()
        log.info("robotd stopped", extra={"fields": {"reason": self.stop_reason or "stop"}})

    # --- heading ----------------------------------------------------------------------

    def heading_offset_for(self, theta: float) -> None:
        """Make the gyro heading (eq. 7) read ``theta`` now, leaving the filter alone."""
        self.imu.set_heading(theta)

    def set_heading(self, theta: float = math.pi / 2) -> float:
        """The paper's button: the robot stands along ``theta`` (default +y_f) now.

        Sets θ_o of eq. 7 and tells the filter the heading with a tight variance and no
        position information. If the filter's gate refuses that (it was confident of a
        very different heading), the operator's word wins: the pose is reset at the
        current position with the new heading. Returns the heading set (rad).
        """
        now = self.clock.now_ns()
        self.heading_offset_for(theta)
        if not self.pipeline.heading_button(now, theta):
            log.warning("heading button: filter disagreed; the pose was reset with the new heading")
        return theta

    def _on_task_failure(self, name: str, err: BaseException) -> None:
        # A failed task stops the motors. The command is kept and motion resumes (from rest)
        # once the task works again, see task_recovered().
        self.motion.hold(name, f"task {name} failed: {err}")
        self._failed_at[name] = self.clock.now_ns()
        self.notifier.status(self.health.status_line())

    def task_recovered(self, name: str) -> bool:
        """Whether task ``name`` runs again after its last failure and its part works.

        "Works" is the health of what the task serves: the camera's frames for the vision
        task (a missing model keeps vision failed but must not keep the wheels held).
        """
        if not self.supervisor.alive(name):
            return False
        comp = self.health.component(RECOVERY_COMPONENT.get(name, name))
        return comp.state == "ok" and comp.ok_ns > self._failed_at.get(name, 0)

    # --- publishing -------------------------------------------------------------------

    def _publish(self, topic: bytes, msg: dict[str, Any]) -> None:
        """``msg`` on ``topic`` if the PUB socket is bound (dropped before start), and into
        the match log."""
        data = encode(msg)  # once, for the socket and the log
        if self.pub is not None:
            self.pub.publish_encoded(topic, data)
        if self.matchlog is not None:
            if isinstance(self.pipeline, RecordingPipeline):
                self.pipeline.flush_log()  # the calls that led to this message go first
            now = time.time_ns()
            self.matchlog.write(topic.decode(), data, now, now)

    def _log_command(self, request: list[bytes], reply: bytes) -> None:
        """One command exchange into the match log (the request as text: it may be
        anything a peer sent)."""
        if self.matchlog is not None:
            text = b"".join(request)[:MAX_COMMAND_BYTES].decode("utf-8", "replace")
            payload = b'{"request":%s,"reply":%s}' % (json.dumps(text).encode(), reply)
            now = time.time_ns()
            self.matchlog.write(COMMANDS_TOPIC, payload, now, now)

    def publish_pose(self, est: PoseEstimate | None = None) -> dict[str, Any]:
        """Publish the current estimate now (also called right after a vision update)."""
        est = est or self.pipeline.estimate_now()
        cell = self.pipeline.last_cell
        cov = [float(c) for c in est.cov3.reshape(-1)]
        msg = pose_message(
            robot=self.cfg.robot.name,
            seq=self.pose_seq,
            t=time.time(),
            x=est.x,
            y=est.y,
            theta=est.theta,
            vx=est.vx,
            vy=est.vy,
            omega=est.omega,
            cov=cov if all(math.isfinite(c) for c in cov) else [0.0] * 9,
            source=est.source,
            cell=cell[0] if cell else None,
            cell_p=cell[1] if cell else None,
        )
        self.pose_seq += 1
        self._publish(TOPIC_POSE, msg)
        self.health.component("publisher").tick("pose")
        return msg

    def publish_truth(self) -> dict[str, Any] | None:
        """Publish the simulated robot's true pose on ``truth`` (None without a simulator).

        Marked ``source: "sim"``: the world's own pose, for whoever measures the estimate
        (the base station, a log); nothing in the daemon reads it back.
        """
        if self.sim is None:
            return None
        x, y, theta = self.sim.latest_pose  # never waits on the simulation's lock
        msg = truth_message(
            robot=self.cfg.robot.name, seq=self.truth_seq, t=time.time(), x=x, y=y,
            theta=theta, source="sim",
        )  # fmt: skip
        self.truth_seq += 1
        self._publish(TOPIC_TRUTH, msg)
        return msg

    async def _pose_task(self) -> None:
        comp = self.health.component("publisher")
        comp.ok()
        async for _tick in self.pose_loop:
            self.publish_pose()
            self.publish_truth()  # the same instant, so the two streams pair up

    def health_message(self) -> dict[str, Any]:
        """The health payload (messages.schema.json ``health``)."""
        comp = self.health.component("publisher")
        comp.latencies["pose_jitter"] = self.pose_loop.jitter
        return {
            "v": SCHEMA_VERSION,
            "robot": self.cfg.robot.name,
            "seq": self.health_seq,
            "t": time.time(),
            "uptime_s": (self.clock.now_ns() - self.started_ns) / 1e9,
            "state": self.health.state(),
            "status": self.health.status_line(),
            "motion": self.motion.snapshot(),
            "components": self.health.snapshot(),
        }

    def _judge_match_log(self) -> None:
        """The ``log`` health component: how the match log is doing (absent without one)."""
        if self.matchlog is None:
            return
        comp, st = self.health.component("log"), self.matchlog.stats
        comp.faults.update({"dropped": st.dropped, "files_deleted": st.deleted})
        if st.error is not None:
            comp.degraded(f"match log stopped: {st.error}")  # the robot runs on
        elif st.dropped:
            comp.degraded(f"match log dropped {st.dropped} messages (the disk is too slow)")
        else:
            comp.ok()

    def pipeline_alive(self) -> bool:
        """The control loop and the pose publisher both ticked within PIPELINE_STALL_S."""
        now = self.clock.now_ns()
        limit = int(PIPELINE_STALL_S * 1e9)
        for loop in (self.motion.loop, self.pose_loop):
            if loop.last_tick_ns is None or now - loop.last_tick_ns > limit:
                return False
        return self.supervisor.alive("control") and self.supervisor.alive("pose")

    async def _health_task(self) -> None:
        period = 1.0 / self.cfg.net.health_rate_hz
        wd = self.notifier.watchdog_interval_s
        if wd is not None:
            period = min(period, wd)
        loop = RateLoop(1.0 / period)
        next_health = 0
        async for tick in loop:
            if self.pinning is not None:
                self.pinning.sweep()  # threads started since: off the loop's CPU
            # This coroutine running is the proof that the loop turns; the ticks of the
            # control and pose loops are the proof that the pipeline does.
            daemon_comp = self.health.component("daemon")
            if self.pipeline_alive():
                self.notifier.watchdog()
                if daemon_comp.state != "ok":
                    daemon_comp.ok()
            else:
                self.health.component("daemon").failed("control or pose loop stalled")
                log.error("pipeline stalled: withholding the systemd watchdog ping")
            if tick >= next_health:
                next_health = tick + int(1e9 / self.cfg.net.health_rate_hz) - loop.period_ns // 2
                self._judge_match_log()
                self._publish(TOPIC_HEALTH, self.health_message())
                self.health_seq += 1
                status = self.health.status_line()
                if status != self._last_status:
                    self._last_status = status
                    self.notifier.status(status)
                    log.info("status: %s", status)

    def summary(self) -> dict[str, Any]:
        """What this run did, for `robotd sim --duration` and the benchmark."""
        uptime = (self.clock.now_ns() - self.started_ns) / 1e9
        est = self.ekf.estimate()
        vision = self.health.component("vision")
        out: dict[str, Any] = {
            "uptime_s": uptime,
            "state": self.health.state(),
            "poses_published": self.pose_seq,
            "pose_rate_hz": self.pose_seq / uptime if uptime > 0 else 0.0,
            "cnn_results": self.pipeline.counts.cnn_results,
            "cnn_accepted": self.pipeline.counts.cnn_accepted,
            "control_jitter_p99_ms": self.motion.loop.jitter.summary()["p99"],
            "frame_to_pose_p99_ms": vision.latencies["frame_to_pose"].summary()["p99"]
            if "frame_to_pose" in vision.latencies
            else None,
            "x": est.x,
            "y": est.y,
            "theta": est.theta,
            "source": est.source,
            "status": self.health.status_line(),
            **self.markers.summary(),
        }
        if self.sim is not None:
            tx, ty, tth = self.sim.pose
            out["truth_error_m"] = math.hypot(est.x - tx, est.y - ty)
            out["truth_heading_error_deg"] = math.degrees(wrap_angle(est.theta - tth))
        return out

    async def _command_task(self) -> None:
        assert self.cmd is not None
        self.health.component("commands").ok()
        await self.cmd.serve()
