"""The marker task: 360 camera frames -> MarkerLocalizer (in an executor) -> pose fix -> EKF.

The second localization source (the marker method, ``vision.method = "markers"`` or
``"both"``), wired like the CNN's (:mod:`robotd.daemon.vision`): its own frame source (the
grab thread keeps the newest frame), at most ``markers.solve_rate_hz`` solves a second,
:meth:`robotd.markers.localizer.MarkerLocalizer.locate` on a one-thread executor (OpenCV
and scipy release the GIL; the loop keeps turning), and the fix goes to the EKF stamped
with the frame's *capture* time, after the odometry and gyro up to that time
(``feed.flush(until_ns)``), so the filter applies it in order. Then a ``markers`` message
and, at once, a ``pose`` are published; the pose's ``source`` is ``"markers"`` while a
marker fix moved the estimate last.

Before each solve the localizer is given the filter's pose at the capture time as its
tracking prior when the filter is sure of it (odometry and gyro carry the pose between
frames better than the localizer's constant-velocity guess). The camera's pose becomes the
robot's through the mount (:mod:`robotd.daemon.markers_fix`); a fix whose height is off
the camera's by more than ``height_tolerance_m`` is a wrong solution and not used.

Health: ``markers`` ok (the last frame gave a fix), degraded with the localizer's reason
("no marker fix: not enough markers: 2 seen [1, 5], need 3"), failed with the reason when
the map is missing or invalid (looked for again every MAP_RETRY_S), frames have the wrong
size, or there has been no fix for NO_FIX_FAILED_S; ``camera360`` for the camera itself
(the supervisor's recovery check looks there). Nothing reaches the EKF without a fix.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import logging
import math
import time
from typing import TYPE_CHECKING, Any, Final

import numpy as np

from robotd.angles import wrap_angle
from robotd.config import Config
from robotd.daemon.frames import next_frame, same_image
from robotd.daemon.markers_fix import Mount, RejectStreak, ekf_covariance
from robotd.daemon.supervisor import raise_if_cancelling
from robotd.errors import ConfigError, HardwareError
from robotd.net.schema import SCHEMA_VERSION, TOPIC_MARKERS

if TYPE_CHECKING:
    from robotd.daemon.health import Health
    from robotd.daemon.outlet import Outlet
    from robotd.daemon.pipeline import Pipeline
    from robotd.daemon.simrobot import SimHardware
    from robotd.markers.localizer import MarkerFix, MarkerLocalizer
    from robotd.sensors.camera.base import Frame, FrameSource
    from robotd.sensors.clock import Clock

log = logging.getLogger(__name__)

MAP_RETRY_S: Final = 5.0
NO_FIX_FAILED_S: Final = 5.0  # frames but no fix this long: failed, not just degraded
SOLVE_THREAD_PREFIX: Final = "robotd-markers"
# The filter's pose is a tracking prior only when it is this sure of it: a wrong prior
# costs a fallback search, a missing one only the localizer's own prediction.
PRIOR_MAX_SIGMA_M: Final = 0.10
PRIOR_MAX_SIGMA_RAD: Final = math.radians(3.0)
FROZEN_STRIDE: Final = 16  # compare a sparse grid first: a moving image differs there at once


def map_problem(cfg: Config) -> str | None:
    """Why the daemon's marker map cannot be used (None when it loads); never raises.

    The daemon needs an explicit ``markers.map_file`` (the report's room, the default of
    ``markers-eval``, is not a field); :func:`daemon_map_path` gives the simulator's.
    """
    try:
        Mount.from_config(cfg.markers)
    except ConfigError as err:
        return str(err)
    if not cfg.markers.map_file:
        return (
            "[markers] map_file is empty: survey your markers and write their map "
            "(docs/MARKERS.md); robotd/daemon/data/field_markers.toml is the simulator's hall"
        )
    from robotd.markers.map import load_marker_map

    try:
        load_marker_map(daemon_map_path(cfg, sim=False))
    except ConfigError as err:
        return str(err)
    return None


def daemon_map_path(cfg: Config, *, sim: bool) -> str:
    """The marker map file the daemon uses: ``markers.map_file``, in simulation by default
    the shipped field hall (:data:`robotd.daemon.simpano.FIELD_MARKER_MAP`)."""
    from robotd.markers.localizer import resolve_map_path

    if cfg.markers.map_file or not sim:
        return resolve_map_path(cfg.markers.map_file)
    from robotd.daemon.simpano import FIELD_MARKER_MAP

    return str(FIELD_MARKER_MAP)


def make_marker_camera(cfg: Config, sim: SimHardware | None) -> FrameSource:
    """The 360 camera: the simulated robot's in ``robotd sim``, else ``markers.camera_*``."""
    if sim is not None:
        make = getattr(sim, "make_equirect_camera", None)
        if make is None:
            raise HardwareError("the simulated robot has no 360-degree camera")
        source: FrameSource = make()
        return source
    import dataclasses

    from robotd.sensors import open_camera

    m = cfg.markers
    if m.camera_backend == "sim":
        raise HardwareError("[markers] camera_backend = 'sim' needs the simulated robot")
    section = dataclasses.replace(
        cfg.camera, backend=m.camera_backend, device=m.camera_device, path=m.camera_path,
        width=m.equirect_width, height=m.equirect_height, fps=m.camera_fps,
        fourcc=m.camera_fourcc, max_frame_age_s=max(cfg.camera.max_frame_age_s, 2.5 / m.camera_fps),
    )  # fmt: skip
    return open_camera(section)


class MarkersTask:
    """Owns the 360 camera, the marker localizer and its executor for one daemon."""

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
        self.pipeline = pipeline
        self.clock = clock
        self.health = health
        self.outlet = outlet
        self.sim = sim
        self.enabled = cfg.vision.method in ("markers", "both")
        self.mount = Mount.from_config(cfg.markers) if self.enabled else Mount()
        self.localizer: MarkerLocalizer | None = None
        self.problem: str | None = None
        self.camera: FrameSource | None = None
        self._executor: concurrent.futures.ThreadPoolExecutor | None = None
        self.streak = RejectStreak(cfg.markers.reinit_after_rejects)
        self.seq = 0
        self.frames = 0  # solved frames
        self.fixes = 0
        self.accepted = 0
        self.last_fix_ns: int | None = None
        self._prev: np.ndarray | None = None
        self._next_map_try = 0.0
        self._started_ns = self.clock.now_ns()

    async def check_map(self) -> None:
        """Load the map and build the localizer (off the loop) now; never raises."""
        if not self.enabled:
            return
        await asyncio.to_thread(self._load)
        if self.localizer is None:
            self.health.component("markers").failed(self.problem or "no marker map")
            log.error("markers off: %s", self.problem)

    def _load(self) -> None:
        from robotd.markers.localizer import MarkerLocalizer
        from robotd.markers.map import load_marker_map

        self._next_map_try = self.clock.now_ns() / 1e9 + MAP_RETRY_S
        try:
            marker_map = load_marker_map(daemon_map_path(self.cfg, sim=self.sim is not None))
            self.localizer = MarkerLocalizer.from_config(self.cfg, marker_map)
            self.problem = None
        except ConfigError as err:
            self.localizer, self.problem = None, str(err)

    async def run(self) -> None:
        """The ``markers`` task."""
        if not self.enabled:
            return
        health = self.health
        cam_comp, comp = health.component("camera360"), health.component("markers")
        if self._executor is None:
            self._executor = concurrent.futures.ThreadPoolExecutor(
                max_workers=1, thread_name_prefix=SOLVE_THREAD_PREFIX
            )
        camera = make_marker_camera(self.cfg, self.sim)
        self.camera = camera
        camera.start()  # a missing /dev node raises here: the supervisor retries
        period_ns = int(1e9 / self.cfg.markers.solve_rate_hz)
        timeout = max(2.0 * camera.max_frame_age_s, 2.5 * period_ns / 1e9)
        last_t_ns: int | None = None
        try:
            while True:
                raise_if_cancelling()
                frame = await next_frame(camera, cam_comp, timeout, "360 camera")
                if frame is None:
                    continue
                received_ns = self.clock.now_ns()
                if self._frozen(frame.image):
                    cam_comp.fault("frozen_frames")
                    continue  # a repeated view at a new time would pin a moving robot
                cam_comp.ok()
                cam_comp.latency_ms("capture_to_daemon", (received_ns - frame.t_ns) / 1e6)
                if last_t_ns is not None and frame.t_ns - last_t_ns < period_ns * 9 // 10:
                    continue  # markers.solve_rate_hz: the camera may run faster
                if self.localizer is None:
                    if self.clock.now_ns() / 1e9 >= self._next_map_try:
                        await asyncio.to_thread(self._load)
                    if self.localizer is None:
                        comp.failed(self.problem or "no marker map")
                        continue
                    log.info("marker map loaded: markers on")
                last_t_ns = frame.t_ns
                await self._process(frame, received_ns)
        finally:
            self.camera = None
            await asyncio.to_thread(camera.close)

    def _frozen(self, image: np.ndarray) -> bool:
        prev, self._prev = self._prev, image
        return same_image(prev, image, FROZEN_STRIDE)

    def _set_prior(self, t_ns: int) -> None:
        """Give the localizer the filter's pose at ``t_ns`` when the filter is sure of it."""
        from robotd.markers.model import Pose6

        assert self.localizer is not None
        est = self.pipeline.ekf.estimate(t_ns)
        cov = est.cov3
        if not (
            max(cov[0, 0], cov[1, 1]) < PRIOR_MAX_SIGMA_M**2 and cov[2, 2] < PRIOR_MAX_SIGMA_RAD**2
        ):
            return
        last = self.localizer.last_fix
        cx, cy, yaw = self.mount.camera_from_robot(est.x, est.y, est.theta)
        z = last.z if last is not None else self.mount.height_m
        roll, pitch = (last.roll, last.pitch) if last is not None else (0.0, 0.0)
        self.localizer.set_prior(Pose6(cx, cy, z, roll, pitch, yaw), t_ns)

    async def _process(self, frame: Frame, received_ns: int) -> None:
        assert self.localizer is not None and self._executor is not None
        comp = self.health.component("markers")
        self._set_prior(frame.t_ns)
        start_ns = self.clock.now_ns()
        loop = asyncio.get_running_loop()
        try:
            fix: MarkerFix = await loop.run_in_executor(
                self._executor, self._locate, self.localizer, frame.image, frame.t_ns
            )
        except ValueError as err:  # a frame of the wrong size: the camera's config
            comp.failed(f"{err}")
            comp.fault("bad_frames")
            return
        done_ns = self.clock.now_ns()
        self.frames += 1
        comp.tick("frames")
        comp.latency_ms("solve", (done_ns - start_ns) / 1e6)
        reason = fix.reason
        if fix.ok and abs(fix.z - self.mount.height_m) > self.cfg.markers.height_tolerance_m:
            reason = (
                f"fix at z = {fix.z:.2f} m but the camera is at {self.mount.height_m:.2f} m "
                "(markers.camera_height_m): a wrong solution"
            )
            comp.fault("wrong_height")
        pose = self._to_ekf(fix, frame.t_ns) if not reason else None
        accepted = False
        if pose is not None:
            x, y, theta, cov = pose
            accepted = self.pipeline.pose_fix(frame.t_ns, x, y, theta, cov, "markers")
            self.fixes += 1
            self.accepted += int(accepted)
            self.last_fix_ns = frame.t_ns
            comp.tick("fixes")
            comp.ok()
            if accepted:
                self.streak.accepted()
            else:
                comp.fault("rejected_fixes")
                self._maybe_reinit(frame.t_ns, x, y, theta)
        else:
            self._no_fix(comp, reason, frame.t_ns)
        self.outlet.publish(
            TOPIC_MARKERS, self._message(frame, fix, reason, pose, accepted, done_ns)
        )
        self.outlet.publish_pose()
        pub_ns = self.clock.now_ns()
        comp.latency_ms("frame_to_pose", (pub_ns - frame.t_ns) / 1e6)
        comp.latency_ms("received_to_pose", (pub_ns - received_ns) / 1e6)

    @staticmethod
    def _locate(localizer: MarkerLocalizer, image: np.ndarray, t_ns: int) -> MarkerFix:
        return localizer.locate(image, t_ns=t_ns)

    def _to_ekf(self, fix: MarkerFix, t_ns: int) -> tuple[float, float, float, np.ndarray]:
        """The robot's (x, y, θ) and the covariance the EKF is given for ``fix``."""
        m = self.cfg.markers
        assert fix.cov_xy_yaw is not None
        x, y, theta, cov = self.mount.robot_from_camera(fix.x, fix.y, fix.yaw, fix.cov_xy_yaw)
        assert cov is not None
        est = self.pipeline.ekf.estimate(t_ns)
        cov = ekf_covariance(
            cov, min_sigma_m=m.fix_min_sigma_m, min_sigma_rad=math.radians(m.fix_min_sigma_deg),
            time_sigma_s=m.capture_time_sigma_s, vx=est.vx, vy=est.vy, omega=est.omega,
        )  # fmt: skip
        return x, y, theta, cov

    def _maybe_reinit(self, t_ns: int, x: float, y: float, theta: float) -> None:
        if not self.streak.rejected(t_ns, x, y, theta):
            return
        est = self.pipeline.ekf.estimate(t_ns)
        log.warning(
            "%d marker fixes in a row agree with each other and not with the filter "
            "(off by %.2f m, %.1f deg): resetting the pose to the markers' fix",
            self.cfg.markers.reinit_after_rejects, math.hypot(x - est.x, y - est.y),
            math.degrees(wrap_angle(theta - est.theta)),
        )  # fmt: skip
        self.health.component("markers").fault("reinits")
        self.pipeline.set_pose(t_ns, x, y, theta)

    def _no_fix(self, comp: Any, reason: str, t_ns: int) -> None:
        comp.fault("no_fix")
        since = self.last_fix_ns if self.last_fix_ns is not None else self._started_ns
        gap_s = (t_ns - since) / 1e9
        if gap_s > NO_FIX_FAILED_S:
            comp.failed(f"no marker fix for {gap_s:.1f} s: {reason}")
        else:
            comp.degraded(f"no marker fix: {reason}")

    def _message(
        self,
        frame: Frame,
        fix: MarkerFix,
        reason: str,
        pose: tuple[float, float, float, np.ndarray] | None,
        accepted: bool,
        done_ns: int,
    ) -> dict[str, Any]:
        now_wall, now_ns = time.time(), self.clock.now_ns()
        ok = pose is not None

        def num(v: float) -> float | None:
            return float(v) if ok and math.isfinite(v) else None

        msg = {
            "v": SCHEMA_VERSION,
            "robot": self.cfg.robot.name,
            "seq": self.seq,
            "t": now_wall,
            "frame_seq": int(frame.seq),
            "frame_t": now_wall - (now_ns - frame.t_ns) / 1e9,
            "ok": ok,
            "reason": None if ok else reason,
            "x": num(pose[0]) if pose else None,
            "y": num(pose[1]) if pose else None,
            "theta": num(pose[2]) if pose else None,
            "z": num(fix.z),
            "roll": num(fix.roll),
            "pitch": num(fix.pitch),
            "cov": [float(c) for c in pose[3].reshape(-1)] if pose else None,
            "n_markers": int(fix.n_markers),
            "ids": [int(i) for i in fix.ids],
            "rejected_ids": [int(i) for i in fix.rejected_ids],
            "mode": fix.mode,
            "latency_ms": (done_ns - frame.t_ns) / 1e6,
            "accepted": bool(accepted),
        }
        self.seq += 1
        return msg

    def summary(self) -> dict[str, Any]:
        """Counts for `robotd sim --duration` and the benchmark."""
        if not self.enabled:
            return {}
        up_s = (self.clock.now_ns() - self._started_ns) / 1e9
        return {
            "marker_frames": self.frames,
            "marker_fixes": self.fixes,
            "marker_accepted": self.accepted,
            "marker_fix_rate_hz": self.fixes / up_s if up_s > 0 else 0.0,
            "marker_resets": self.streak.resets,
        }

    async def close(self) -> None:
        """Shut the solver's executor down (the camera closes with the task)."""
        if self._executor is not None:
            executor, self._executor = self._executor, None
            await asyncio.to_thread(executor.shutdown, True)
