"""The vision task: camera frames -> CNN (in an executor) -> delayed position fix -> EKF.

Per frame (the newest; the grab thread drops older ones while inference runs): take the
filter's heading at the frame's capture time for the line mark, run
:meth:`robotd.vision.cnn.CnnLocalizer.infer` on a dedicated one-thread executor
(onnxruntime releases the GIL, the loop keeps turning), hand the fix to the EKF stamped
with the *capture* time (the filter replays it into its history), publish the ``cnn``
message and, at once, a ``pose`` (so capture -> pose latency is one inference, not one
inference plus up to a publishing period).

A missing or mismatched model is not a crash: health says ``vision: failed`` with the
reason and what to do, the daemon runs on odometry + gyro, and the model is looked for
again every MODEL_RETRY_S. A camera that stops delivering is ``camera: failed`` until
frames come back (the frame source reconnects by itself).
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import logging
import time
from typing import TYPE_CHECKING, Any, Final

import numpy as np

from robotd.config import Config
from robotd.daemon.frames import next_frame, same_image
from robotd.daemon.supervisor import raise_if_cancelling
from robotd.errors import HardwareError, ModelError
from robotd.net.schema import SCHEMA_VERSION, TOPIC_CNN

if TYPE_CHECKING:
    from robotd.daemon.health import Health
    from robotd.daemon.outlet import Outlet
    from robotd.daemon.pipeline import Pipeline
    from robotd.daemon.simrobot import SimHardware
    from robotd.sensors.camera.base import Frame, FrameSource
    from robotd.sensors.clock import Clock
    from robotd.vision.cnn import CnnLocalizer, CnnResult
    from robotd.vision.compass import CompassReading
    from robotd.vision.linefit import FieldLines

log = logging.getLogger(__name__)

MODEL_RETRY_S: Final = 5.0
SHIPPED_MODEL: Final = "models/robotd-cnn.onnx"
# A real sensor's noise makes two frames never byte-identical; a wedged V4L2 driver hands
# out the same buffer again with fresh timestamps. This many repeats in a row: frozen.
FROZEN_FRAMES: Final = 3
FROZEN_STRIDE: Final = 8  # compare a sparse grid first: a moving image differs there at once
INFER_THREAD_PREFIX: Final = "robotd-infer"
# The CNN fix's work on the event loop (EKF catch-up and update, two messages), with margin:
# a control tick due sooner runs first (robotd.daemon.loops.RateLoop.clear_ahead).
LOOP_WORK_S: Final = 0.0015
PROB_DECIMALS: Final = 5  # 108 probabilities per frame: enough digits, a third of the bytes


def model_problem(cfg: Config) -> str | None:
    """Why the configured CNN model cannot be used (None when it loads and matches)."""
    from robotd.vision.cnn import CnnLocalizer, resolve_model_path

    try:
        CnnLocalizer.from_config(cfg)
    except ModelError as err:
        path = resolve_model_path(cfg.vision.model)
        if not path.is_file():
            shipped = resolve_model_path(SHIPPED_MODEL)
            hint = "" if path == shipped else f" (or point [vision] model at {shipped})"
            return f"model missing: {path}; run `robotd train` to make it{hint}"
        return str(err)
    return None


def _timed_infer(
    localizer: CnnLocalizer, image: np.ndarray, theta_f: float
) -> tuple[CnnResult, float]:
    """``localizer.infer`` and the CPU seconds this (executor) thread spent in it."""
    c0 = time.thread_time()
    result = localizer.infer(image, theta_f)
    return result, time.thread_time() - c0


def _infer_and_look(
    localizer: CnnLocalizer, lines: FieldLines | None, image: np.ndarray, theta_f: float,
    want_compass: bool, want_fit: bool,
) -> tuple[CnnResult, float, CompassReading | None, np.ndarray | None]:  # fmt: skip
    """:func:`_timed_infer`, then the line compass on the same frame and, for the line fit
    that runs after the CNN's pose is out, its whiteness grid (all off the loop)."""
    result, cpu_s = _timed_infer(localizer, image, theta_f)
    if lines is None or image.shape[:2] != lines.frame_shape:
        return result, cpu_s, None, None
    white, reading = lines.look(image, compass=want_compass, keep_white=want_fit)
    return result, cpu_s, reading, white


def make_camera(cfg: Config, sim: SimHardware | None) -> FrameSource:
    """The configured frame source; the simulated robot's camera in ``robotd sim``."""
    if sim is not None:
        return sim.make_camera()
    from robotd.sensors import open_camera

    if cfg.camera.backend == "sim":
        raise HardwareError("[camera] backend = 'sim' needs the simulated robot; use `robotd sim`")
    return open_camera(cfg.camera)


class VisionTask:
    """Owns the camera, the localizer and the inference executor of one daemon.

    Results go to ``pipeline`` and out through ``outlet``; ``health`` gets the ``vision``
    and ``camera`` components; ``sim``: the simulated robot whose camera stands in.
    """

    def __init__(
        self,
        cfg: Config,
        pipeline: Pipeline,
        clock: Clock,
        health: Health,
        outlet: Outlet,
        sim: SimHardware | None = None,
    ) -> None:
        self.cfg = cfg
        self.health = health
        self.outlet = outlet
        self.sim = sim
        self.localizer: CnnLocalizer | None = None
        self.problem: str | None = None
        self.enabled = cfg.vision.method in ("cnn", "both")
        self.camera: FrameSource | None = None
        self._executor: concurrent.futures.ThreadPoolExecutor | None = None
        self.pipeline = pipeline
        self.clock = clock
        self.cnn_seq = 0
        self._prev_image: np.ndarray | None = None
        self.frozen_run = 0  # consecutive frames identical to the one before
        self.onnx_s_total = 0.0  # time inside onnxruntime (the benchmark leaves it out of CPU)
        # The compass and the line fit (robotd.vision.linefit), or None with both off.
        self.lines: FieldLines | None = self.pipeline.lines
        self._next_model_try = 0.0

    async def check_model(self) -> None:
        """Load the model now (at start, off the loop) and report on health; never raises."""
        comp = self.health.component("vision")
        if not self.enabled:
            comp.ok()
            return
        await asyncio.to_thread(self._load_model)
        if self.localizer is None:
            comp.failed(self.problem or "model not loaded")
            log.error("vision off: %s", self.problem)

    def _load_model(self) -> None:
        from robotd.vision.cnn import CnnLocalizer

        self._next_model_try = self.clock.now_ns() / 1e9 + MODEL_RETRY_S
        try:
            self.localizer = CnnLocalizer.from_config(self.cfg)
            self.problem = None
        except ModelError:
            self.localizer = None
            self.problem = model_problem(self.cfg)

    async def run(self) -> None:
        """The ``vision`` task."""
        if not self.enabled:
            return
        cam_comp = self.health.component("camera")
        comp = self.health.component("vision")
        if self._executor is None:
            self._executor = concurrent.futures.ThreadPoolExecutor(
                max_workers=1, thread_name_prefix=INFER_THREAD_PREFIX
            )
        camera = make_camera(self.cfg, self.sim)
        self.camera = camera
        camera.start()  # a missing /dev node raises here: the supervisor retries
        timeout = max(2.0 * self.cfg.camera.max_frame_age_s, 2.0 / self.cfg.camera.fps)
        try:
            while True:
                raise_if_cancelling()
                frame = await next_frame(camera, cam_comp, timeout, "camera")
                if frame is None:
                    continue
                received_ns = self.clock.now_ns()
                if self._frozen(frame):
                    cam_comp.fault("frozen_frames")
                    if self.frozen_run >= FROZEN_FRAMES:
                        cam_comp.failed(
                            f"camera frozen: {self.frozen_run} identical frames in a row "
                            "(a wedged driver); the CNN ignores them"
                        )
                    continue  # a repeated view says nothing new about where we are
                cam_comp.ok()
                cam_comp.latency_ms("capture_to_daemon", (received_ns - frame.t_ns) / 1e6)
                if self.localizer is None:
                    if self.clock.now_ns() / 1e9 >= self._next_model_try:
                        await asyncio.to_thread(self._load_model)
                        if self.localizer is not None:
                            log.info("CNN model loaded: vision on")
                    if self.localizer is None:
                        comp.failed(self.problem or "model not loaded")
                        continue
                await self._process(frame, received_ns)
                comp.ok()
        finally:
            self.camera = None
            await asyncio.to_thread(camera.close)

    def _frozen(self, frame: Frame) -> bool:
        """Whether ``frame`` repeats the previous image exactly (sensor noise never does)."""
        prev, self._prev_image = self._prev_image, frame.image
        same = same_image(prev, frame.image, FROZEN_STRIDE)
        self.frozen_run = self.frozen_run + 1 if same else 0
        return same

    async def _process(self, frame: Frame, received_ns: int) -> None:
        assert self.localizer is not None and self._executor is not None
        pipeline, outlet = self.pipeline, self.outlet
        comp = self.health.component("vision")
        prior = pipeline.frame_prior(frame.t_ns)
        theta_f = prior.theta
        start_ns = self.clock.now_ns()
        loop = asyncio.get_running_loop()
        plan = pipeline.plan_frame(frame.t_ns)
        lines = self.lines
        result, infer_cpu_s, reading, white = await loop.run_in_executor(
            self._executor, _infer_and_look, self.localizer, lines, frame.image, theta_f,
            plan.compass, plan.fit,
        )  # fmt: skip
        done_ns = self.clock.now_ns()
        # What follows holds the event loop for about a millisecond: not across a tick.
        await outlet.clear_ahead(LOOP_WORK_S)
        comp.tick("results")
        comp.latency_ms("queue", (start_ns - frame.t_ns) / 1e6)
        comp.latency_ms("infer", (done_ns - start_ns) / 1e6)
        comp.latency_ms("onnx", result.infer_s * 1e3)
        # CPU inside onnxruntime (one intra-op thread: the executor's): at most its wall
        # time and at most the executor thread's CPU for the whole call.
        self.onnx_s_total += min(result.infer_s, infer_cpu_s)
        accepted, heading_ok = pipeline.vision_result(frame.t_ns, result, reading)
        if heading_ok is not None:
            comp.tick("line_headings", 1 if heading_ok else 0)
        if not result.usable:
            comp.fault("unusable_frames")
        comp.fault("rejected_fixes", 0 if accepted or not result.usable else 1)
        outlet.publish(TOPIC_CNN, self._message(frame, theta_f, result, accepted, done_ns))
        outlet.publish_pose()
        pub_ns = self.clock.now_ns()
        comp.latency_ms("frame_to_pose", (pub_ns - frame.t_ns) / 1e6)
        # The daemon's own share: from the frame reaching the daemon to the pose out.
        comp.latency_ms("received_to_pose", (pub_ns - received_ns) / 1e6)
        comp.latency_ms("overhead", ((start_ns - received_ns) + (pub_ns - done_ns)) / 1e6)
        if white is not None and lines is not None:
            # The line fit (~2.5 ms) after the CNN's pose is out: it would otherwise hold
            # that pose back (frame -> pose p99 21-26 ms against 14-20 ms, RESULTS.md). It
            # lands a few ms late, at its capture time (the filter replays what came after);
            # after the CNN fix, which an unsure filter checks it against.
            fix = await loop.run_in_executor(
                self._executor, lines.fit_white, white, (prior.x, prior.y, prior.theta)
            )
            if fix is not None:
                await outlet.clear_ahead(LOOP_WORK_S)
                ok = pipeline.line_fix(frame.t_ns, fix)
                comp.tick("line_fixes", 1 if ok else 0)

    def _message(
        self, frame: Frame, theta_f: float, r: CnnResult, accepted: bool, done_ns: int
    ) -> dict[str, Any]:
        now_wall, now_ns = time.time(), self.clock.now_ns()
        msg = {
            "v": SCHEMA_VERSION,
            "robot": self.cfg.robot.name,
            "seq": self.cnn_seq,
            "t": now_wall,
            "frame_seq": int(frame.seq),
            "frame_t": now_wall - (now_ns - frame.t_ns) / 1e9,
            "theta_f": float(theta_f),
            "cell": int(r.cell),
            "p": float(r.p),
            "x": float(r.xy[0]),
            "y": float(r.xy[1]),
            "cov": [float(c) for c in r.cov.reshape(-1)],
            "probs": [round(float(p), PROB_DECIMALS) for p in r.probs],
            "latency_ms": (done_ns - frame.t_ns) / 1e6,
            "accepted": bool(accepted),
        }
        self.cnn_seq += 1
        return msg

    async def close(self) -> None:
        """Shut the inference executor down (the camera closes with the task)."""
        if self._executor is not None:
            executor, self._executor = self._executor, None
            await asyncio.to_thread(executor.shutdown, True)
