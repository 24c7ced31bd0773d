"""The simulated robot the daemon runs against in ``robotd sim`` and the HIL tests.

It is the hardware side only, faithful at each interface the daemon touches:

- the microcontroller: :class:`firmware_iface.sim_mcu.SimulatedMcu` speaking the real
  protocol on a real pty (its own thread), motor model, encoders, watchdog;
- the gyro: :class:`robotd.sim.fake_mpu6050.FakeMPU6050`, register-level, read by the real
  driver over the "I2C bus" (``[imu] backend = "sim"``), or relayed by the simulated MCU
  (``"mcu"``);
- the camera: a ``sim`` frame source whose render callable draws the omni image
  (:class:`robotd.sim.omni.OmniRenderer`) at the world's pose at capture time;
- the 360-degree camera, when ``vision.method`` uses markers: equirectangular frames of the
  field's hall and its wall markers (:class:`robotd.daemon.simpano.PanoramaCamera`);
- the world: :class:`robotd.sim.world.World` stepped by a physics thread at PHYSICS_RATE_HZ
  with the MCU's *actual* motor speeds (wheel slip lives in the world), which also tells
  the fake chip the true turn rate.

Nothing here runs on the event loop. Fault hooks for tests: :meth:`unplug_camera` /
:meth:`replug_camera`, :meth:`freeze_camera`, :meth:`hide_markers`, ``mcu`` (SimulatedMcu's own: reset,
silence, vanish), ``imu_bus`` (the fake chip's error injection).
"""

from __future__ import annotations

import asyncio
import bisect
import dataclasses
import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any, Final, Protocol

import numpy as np

from robotd.angles import wrap_angle
from robotd.config import Config
from robotd.errors import HardwareError
from robotd.sensors.camera.base import DeviceGoneError

log = logging.getLogger(__name__)

# 2.5x the control rate: the world moves smoothly between commands (4 ms steps: 8 mm at
# 2 m/s). Not more: the physics thread shares the daemon's GIL in this process, and at
# 500 Hz it took 27-31 % of a core on a 2-core machine, which the event loop waited for.
PHYSICS_RATE_HZ: Final = 250.0
# The world's recent poses by monotonic time, so a camera frame shows the world at its
# capture time even when the grab thread runs late (a loaded machine deschedules it for
# tens of ms; at 4 rad/s that is degrees, and marker fixes are good to hundredths).
POSE_HISTORY_S: Final = 1.0
EXTRAPOLATE_MAX_S: Final = 0.02  # a render-ahead camera asks for a pose <= ~10 ms ahead
# How long a frame waits for a stalled physics thread to reach its capture time: a real
# camera sees the world at its exposure, so a frame must not show an older pose under a
# newer stamp (0.53 degrees of heading at a marker fix in a loaded test run).
FRAME_WAIT_MAX_S: Final = 0.2
# A physics thread that wakes late steps the missed time in physics-period steps; beyond
# this many (2 s) the steps lengthen rather than the catch-up taking ever longer.
CATCH_UP_MAX_STEPS: Final = 1000


class SimHardware(Protocol):
    """What the daemon uses of a simulated robot (SimRobot, or simproc.SimRobotProcess)."""

    mcu_port: str
    imu_bus: Any

    @property
    def pose(self) -> tuple[float, float, float]:
        """Ground truth (x, y, θ)."""
        ...

    @property
    def latest_pose(self) -> tuple[float, float, float]:
        """Ground truth as of the newest physics step, without waiting on the simulation
        (the event loop reads it for the truth topic)."""
        ...

    async def start(self) -> None:
        """Start the simulation."""

    async def close(self) -> None:
        """Stop it."""

    def make_camera(self) -> Any:
        """A frame source of the simulated camera."""

    def make_equirect_camera(self) -> Any:
        """A frame source of the simulated 360-degree camera (markers)."""

    def unplug_camera(self) -> None:
        """Fault: the camera stops delivering."""

    def replug_camera(self) -> None:
        """The camera comes back."""


def sim_camera(cfg: Config, render: Callable[[int], np.ndarray]) -> Any:
    """The ``sim`` frame source of ``[camera]`` in real time, drawing frames with ``render``
    (rendered ahead of capture and handed over after ``sim.camera_delivery_s``)."""
    from robotd.sensors import open_camera

    cam_cfg = dataclasses.replace(cfg.camera, backend="sim")
    return open_camera(
        cam_cfg,
        render=render,
        realtime=True,
        render_ahead=cfg.sim.camera_render_ahead,
        delivery_s=cfg.sim.camera_delivery_s,
    )


class CameraUnplugged(DeviceGoneError):
    """The simulated camera is unplugged (a test's fault injection)."""


ChipTruth = tuple[tuple[float, float, float], tuple[float, float, float]]


def chip_motion(
    z_sign: int, read: Callable[[int], tuple[float, float, float, float]]
) -> Callable[[int], ChipTruth]:
    """The fake MPU6050's motion function for a world that runs in real time.

    ``read(t_ns)`` gives the world's (θ rad, ω rad/s CCW, moved vx, vy m/s field frame) at
    monotonic ``t_ns`` (the chip makes up the samples it owes after a stall for past times);
    at each sample time the chip gets the turn rate and the acceleration the body felt
    since the previous sample (contacts included, robotd.sim.body_accel.AccelSampler)
    plus gravity, in chip axes (``imu.z_sign``'s mounting).
    """
    from robotd.sensors.imu.accel import chip_specific_force
    from robotd.sim.body_accel import AccelSampler

    accel = AccelSampler()

    def motion(t_ns: int) -> ChipTruth:
        th, omega, vx, vy = read(t_ns)
        ax, ay = accel(t_ns, vx, vy, th)
        return ((0.0, 0.0, -z_sign * omega), chip_specific_force(ax, ay, z_sign))

    return motion


class SimRobot:
    """World + simulated MCU + fake MPU6050 + rendered camera; ``start``/``close`` it."""

    def __init__(
        self,
        cfg: Config,
        *,
        seed: int | None = None,
        render: bool = True,
        state_out: np.ndarray | None = None,
    ) -> None:
        from firmware_iface.sim_mcu import SimulatedMcu
        from robotd.sim.fake_mpu6050 import FakeMPU6050
        from robotd.sim.world import World

        self.cfg = cfg
        self.seed = cfg.sim.seed if seed is None else seed
        self.world = World(cfg, self.seed)
        self.imu_bus = FakeMPU6050(self.seed, address=cfg.imu.address)
        # (t_ns, θ, ω, moved vx, vy) after each physics step: the chip's truth by time
        self._motion: deque[tuple[int, float, float, float, float]] = deque(
            maxlen=int(PHYSICS_RATE_HZ * POSE_HISTORY_S)
        )
        self._last_step: tuple[float, np.ndarray] | None = None  # (monotonic s, wheel rad)
        self._chip_pulls = cfg.imu.backend != "mcu"
        self.imu_bus.set_motion_fn(chip_motion(cfg.imu.z_sign, self._chip_truth))
        self.mcu = SimulatedMcu(
            ticks_per_rev=cfg.drive.ticks_per_rev,
            max_wheel_speed_rad_s=cfg.drive.max_wheel_speed_rad_s,
            imu=self.imu_bus if cfg.imu.backend == "mcu" else None,
            seed=self.seed,
        )
        self._render_enabled = render
        # (x, y, θ, ω, t_s, moved vx, vy) of the world after each physics step, for a parent
        # (simproc.py) that reads the truth from shared memory.
        self._state_out = state_out
        self._renderer: Any = None
        self._pano: Any = None  # simpano.PanoramaCamera when the method uses markers
        self._lock = threading.Lock()
        self._stepped = threading.Condition(self._lock)  # notified after each physics step
        self.frames_waited = 0  # frames stamped past the newest step (stepped, or waited)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.camera_unplugged = False
        self.camera_frozen = False
        self._last_image: np.ndarray | None = None
        self.steps = 0
        self.frames_rendered = 0
        self.physics_lag_max_s = 0.0
        self.catch_up_max_s = 0.0  # the longest interval the physics stepped in several steps
        self._poses: deque[tuple[int, float, float, float]] = deque(
            maxlen=int(PHYSICS_RATE_HZ * POSE_HISTORY_S)
        )

    @property
    def mcu_port(self) -> str:
        """The pty the daemon's McuLink opens."""
        return self.mcu.port_path

    @property
    def pose(self) -> tuple[float, float, float]:
        """Ground truth (x m, y m, θ rad), thread-safe."""
        with self._lock:
            x, y, th = self.world.pose
        return float(x), float(y), float(th)

    @property
    def latest_pose(self) -> tuple[float, float, float]:
        """Ground truth after the newest physics step, without the world's lock: the
        physics thread holds it through a whole catch-up (hundreds of ms on a loaded
        host), and the event loop must not wait for that. Before the first step: ``pose``."""
        poses = self._poses  # appending and reading a deque's end are atomic
        if not poses:
            return self.pose
        _t, x, y, th = poses[-1]
        return x, y, th

    # --- lifecycle ----------------------------------------------------------------------

    async def start(self) -> None:
        """Start the MCU thread and the physics thread (idempotent)."""
        if self._thread is not None:
            return
        if self._render_enabled:
            from robotd.sim.omni import OmniRenderer

            self._renderer = await asyncio.to_thread(OmniRenderer, self.cfg, self.seed)
            from robotd.daemon.simpano import PanoramaCamera, needs_panorama

            if needs_panorama(self.cfg):
                self._pano = await asyncio.to_thread(PanoramaCamera, self.cfg, self.seed)
        self.mcu.start()
        self._thread = threading.Thread(
            target=self._physics, name="robotd-sim-physics", daemon=True
        )
        self._thread.start()

    async def close(self) -> None:
        """Stop the physics thread and the MCU (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            await asyncio.to_thread(self._thread.join, 2.0)
        await asyncio.to_thread(self.mcu.close)

    # --- physics ------------------------------------------------------------------------

    def _physics(self) -> None:
        period = 1.0 / PHYSICS_RATE_HZ
        next_t = time.monotonic() + period
        self._advance_to_now()
        while not self._stop.is_set():
            delay = next_t - time.monotonic()
            if delay > 0 and self._stop.wait(delay):
                break
            now = time.monotonic()
            self.physics_lag_max_s = max(self.physics_lag_max_s, now - next_t)
            next_t = max(next_t + period, now)
            self._advance_to_now()

    def _advance_to_now(self) -> None:
        """Step the world from its newest step to now (the physics thread's tick, or the
        fake chip wanting a time the thread has not reached: see :meth:`_chip_truth`).

        The wheels turn at their mean speed over the interval from the MCU's encoders:
        after a stall the world moves as far as the encoders counted (motors stopped by
        the watchdog meanwhile included). The encoders are read before the world's lock
        is taken, so the two locks are never held together.
        """
        angles = np.asarray(self.mcu.wheel_angles_rad, dtype=np.float64)
        now = time.monotonic()
        with self._stepped:
            if self._last_step is None:
                self._last_step = (now, angles)
                return
            t0, angles0 = self._last_step
            gap = now - t0
            if gap <= 0:  # another thread stepped past this reading already
                return
            self._last_step = (now, angles)
            self._step_world(t0, gap, (angles - angles0) / gap)
            self._stepped.notify_all()

    def _step_world(self, t0: float, gap: float, wheels: np.ndarray) -> None:
        """Advance the world from monotonic ``t0`` by ``gap`` s at mean wheel speeds
        ``wheels`` (rad/s), the world's lock held: in steps of about the physics period,
        so a late step catches up as the world would have moved, not in one leap through
        walls and robots (at most CATCH_UP_MAX_STEPS steps: beyond that they lengthen)."""
        n = min(CATCH_UP_MAX_STEPS, max(1, round(gap * PHYSICS_RATE_HZ)))
        dt = gap / n
        self.catch_up_max_s = max(self.catch_up_max_s, gap if n > 1 else 0.0)
        for k in range(1, n + 1):
            t_ns = int((t0 + k * dt) * 1e9)
            self.world.step(dt, wheels)
            _vx, _vy, omega = self.world.velocity
            x, y, th = self.world.pose
            self._poses.append((t_ns, float(x), float(y), float(th)))
            mvx, mvy = self.world.moved_velocity
            if self._state_out is not None:
                self._state_out[:] = (x, y, th, omega, self.world.t_s, mvx, mvy)
            self._motion.append((t_ns, float(th), float(omega), mvx, mvy))
            self.steps += 1

    def _chip_truth(self, t_ns: int) -> tuple[float, float, float, float]:
        """(θ, ω, moved vx, vy) of the physics step covering ``t_ns``, for the fake MPU6050.

        The chip makes up the samples it owes for past times when it is read (after a
        stall of the reading thread, or of the physics thread); each must see the motion
        of its own time, not the newest step's (a stalled physics thread's turn all in the
        samples after it: 3-4 degrees of heading in a loaded markers test). A time past the
        newest step steps the world to now first, unless the MCU relays the chip (it reads
        it inside its own model's step, which the encoders' reading would re-enter).
        """
        with self._lock:
            behind = not self._motion or t_ns > self._motion[-1][0]
        if behind and self._chip_pulls:
            self._advance_to_now()
        with self._lock:
            hist = self._motion
            if not hist:
                return (0.0, 0.0, 0.0, 0.0)
            if t_ns >= hist[-1][0]:
                entry = hist[-1]
            else:
                i = bisect.bisect_left(hist, (t_ns,))
                entry = hist[min(i, len(hist) - 1)]
        _t, th, omega, vx, vy = entry
        return th, omega, vx, vy

    # --- the camera -----------------------------------------------------------------------

    def render(self, t_ns: int) -> np.ndarray:
        """The omni image of the world at capture time ``t_ns`` (the camera's grab thread).

        The robot's pose is :meth:`pose_at` ``t_ns`` (a few ms ahead when the camera renders
        ahead); the other robots, ball and light are taken as they are now (they move
        < 1 cm in that time).
        """
        if self.camera_unplugged:
            raise CameraUnplugged("simulated camera unplugged")
        if self.camera_frozen and self._last_image is not None:
            return self._last_image.copy()  # a wedged driver: the same buffer, fresh stamps
        x, y, th = self._pose_for_frame(t_ns)
        with self._lock:
            w = self.world
            obstacles, ball, lighting = w.obstacles, w.ball, w.lighting
        if self._renderer is None:
            raise HardwareError("SimRobot was made with render=False or not started")
        # One scene and the world's slowly drifting light for the whole run, like a match.
        image: np.ndarray = self._renderer.render(
            x, y, th, obstacles=obstacles, ball=ball, variant=w.scene_variant, lighting=lighting
        )
        self.frames_rendered += 1
        self._last_image = image
        return image

    def make_camera(self) -> Any:
        """A ``sim`` frame source drawing :meth:`render` at ``[camera] fps`` in real time."""
        return sim_camera(self.cfg, self.render)

    def _pose_for_frame(self, t_ns: int) -> tuple[float, float, float]:
        """:meth:`pose_at` ``t_ns`` for a frame, the world at the frame's stamp: when the
        physics is further than EXTRAPOLATE_MAX_S behind ``t_ns`` the world is stepped to
        now first (as for the chip), and if that still does not reach it the frame waits
        (at most FRAME_WAIT_MAX_S) for the physics thread. Counted in ``frames_waited``."""
        need_ns = t_ns - int(EXTRAPOLATE_MAX_S * 1e9)
        with self._lock:
            behind = bool(self._poses) and self._poses[-1][0] < need_ns
        if behind:
            self.frames_waited += 1
            self._advance_to_now()
        with self._stepped:
            if self._poses and self._poses[-1][0] < need_ns and not self._stop.is_set():
                self._stepped.wait_for(
                    lambda: self._poses[-1][0] >= need_ns or self._stop.is_set(),
                    FRAME_WAIT_MAX_S,
                )
        return self.pose_at(t_ns)

    def pose_at(self, t_ns: int) -> tuple[float, float, float]:
        """Ground truth (x m, y m, θ rad) at monotonic time ``t_ns``, interpolated between
        physics steps; before the last POSE_HISTORY_S the oldest one; after the newest step
        extrapolated along the last step's motion, for at most EXTRAPOLATE_MAX_S (a camera
        rendering ahead asks for a few ms; the error is ~a·dt²/2, micrometres)."""
        with self._lock:
            if not self._poses:
                x, y, th = self.world.pose
                return float(x), float(y), float(th)
            if t_ns >= self._poses[-1][0]:  # the newest two steps are all it takes
                poses = [self._poses[k] for k in range(-min(2, len(self._poses)), 0)]
            else:
                poses = list(self._poses)
        i = bisect.bisect_left(poses, (t_ns,))
        if i == 0:
            _t, x, y, th = poses[0]
            return x, y, th
        if i == len(poses):
            if len(poses) < 2:
                _t, x, y, th = poses[-1]
                return x, y, th
            i = len(poses) - 1  # extrapolate along the last step
            t_ns = min(t_ns, poses[-1][0] + int(EXTRAPOLATE_MAX_S * 1e9))
        (t0, x0, y0, th0), (t1, x1, y1, th1) = poses[i - 1], poses[i]
        a = (t_ns - t0) / (t1 - t0) if t1 > t0 else 1.0
        dth = wrap_angle(th1 - th0)
        return x0 + a * (x1 - x0), y0 + a * (y1 - y0), wrap_angle(th0 + a * dth)

    def render_equirect(self, t_ns: int) -> np.ndarray:
        """The 360 camera's frame of the world at capture time ``t_ns`` (the grab thread's)."""
        if self._pano is None:
            raise HardwareError("SimRobot has no 360 camera: vision.method uses no markers")
        x, y, th = self._pose_for_frame(t_ns)
        with self._lock:
            obstacles = self.world.obstacles
        image: np.ndarray = self._pano.render(x, y, th, obstacles)
        return image

    def make_equirect_camera(self) -> Any:
        """A ``sim`` frame source drawing :meth:`render_equirect` in real time."""
        from robotd.daemon.simpano import open_panorama_source

        return open_panorama_source(self.cfg, self.render_equirect)

    def hide_markers(self, *ids: int) -> None:
        """Take these markers off the hall's walls (none: hang them all again)."""
        if self._pano is not None:
            self._pano.hide_markers(ids)

    def unplug_camera(self) -> None:
        """Make the camera stop delivering (its grab thread sees errors)."""
        self.camera_unplugged = True

    def replug_camera(self) -> None:
        """Bring the camera back."""
        self.camera_unplugged = False

    def freeze_camera(self, frozen: bool = True) -> None:
        """Make the camera repeat its last image (or stop doing so)."""
        self.camera_frozen = frozen
