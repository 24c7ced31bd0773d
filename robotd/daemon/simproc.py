"""The simulated robot in a child process: what `robotd sim` and the benchmark run against.

Rendering the omni image costs most of a core; in the daemon's process it would compete
with the event loop for the GIL and no control-loop timing measured there would mean
anything. A real robot's camera, MCU and motors are other devices, so here they are
another process:

- child: :class:`robotd.sim.world.World`, the physics thread, the simulated MCU on a pty
  (firmware_iface.sim_mcu) and the :class:`robotd.sim.omni.OmniRenderer`. It writes the
  robot's true pose and turn rate into shared memory continuously and renders a frame into
  shared memory on request; and, when ``vision.method`` uses markers, the 360 camera's
  equirectangular frames in a second thread and shared memory (simpano.PanoramaLink);
- parent (the daemon's process): the fake MPU6050 on the driver's I2C path, whose true
  turn rate is read from the shared memory at each sample time (``set_motion_fn``), and the
  ``sim`` camera, whose render callable asks the child for the frame at the capture time.

CLOCK_MONOTONIC is one clock for every process on Linux, so the child's and the parent's
``time.monotonic_ns()`` stamps agree. :class:`SimRobotProcess` has the interface of
:class:`robotd.daemon.simrobot.SimRobot`.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import multiprocessing as mp
import os
import threading
from multiprocessing import shared_memory
from typing import Any, Final

import numpy as np

from robotd.config import Config
from robotd.daemon.frame_pipe import FrameRequester, answer_one
from robotd.daemon.simrobot import CameraUnplugged, chip_motion, sim_camera
from robotd.errors import HardwareError
from robotd.sensors.camera.base import DeviceGoneError

log = logging.getLogger(__name__)

START_TIMEOUT_S: Final = 60.0  # the child imports numpy, OpenCV and builds the renderer
RENDER_TIMEOUT_S: Final = 2.0
STATE_FLOATS: Final = 7  # x, y, theta, omega, t_s, moved vx, vy of the world
SIM_RENDER_THREADS: Final = 1
SIM_NICE: Final = 10


def _child_main(
    cfg: Config, seed: int, shm_name: str, render_conn: Any, ctl_conn: Any, pano: Any = None
) -> None:
    """The child process: world, physics, MCU on a pty, renderer (see the module docstring).

    ``pano``: (shared memory name, pipe end) of the 360 camera, or None.
    """
    import cv2

    from robotd.daemon.simpano import serve_panorama
    from robotd.daemon.simrobot import SimRobot

    # The simulator stands in for hardware that costs the robot's computer nothing: one
    # render thread (4-8 ms a frame, drawn ahead of capture) instead of OpenCV's pool over
    # both cores, at a lower priority. ``sim.process_sched = "idle"`` (the benchmark) goes
    # further: SCHED_IDLE runs it only on CPU the daemon leaves, and any waking daemon
    # thread preempts it at once (control jitter p99 1.8-2.5 -> 1.1-1.6 ms, 2 cores).
    # Not the default: a loaded machine could starve it past the MCU's 200 ms watchdog.
    cv2.setNumThreads(SIM_RENDER_THREADS)
    # Started (or restarted) from a daemon whose loop thread is pinned to one CPU
    # (control.pin_loop), the process would inherit that one CPU: it is the hardware,
    # which runs anywhere.
    with contextlib.suppress(AttributeError, OSError):
        os.sched_setaffinity(0, range(os.cpu_count() or 1))
    os.nice(SIM_NICE)
    if cfg.sim.process_sched == "idle":
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    shm = shared_memory.SharedMemory(name=shm_name)
    try:
        h, w = cfg.camera.height, cfg.camera.width
        state = np.ndarray((STATE_FLOATS,), dtype=np.float64, buffer=shm.buf, offset=0)
        image = np.ndarray((h, w, 3), dtype=np.uint8, buffer=shm.buf, offset=8 * STATE_FLOATS)
        robot = SimRobot(cfg, seed=seed, state_out=state)
        asyncio.run(robot.start())
        ctl_conn.send(("ready", robot.mcu_port))
        stop = threading.Event()

        def control() -> None:
            while not stop.is_set():
                try:
                    what, *args = ctl_conn.recv()
                except (EOFError, OSError):
                    break
                if what == "stop":
                    break
                if what == "unplug":
                    robot.unplug_camera()
                elif what == "replug":
                    robot.replug_camera()
                elif what == "mcu":  # a SimulatedMcu fault hook by name: reset, silence, ...
                    getattr(robot.mcu, args[0])(*args[1:])
                elif what == "hide_markers":
                    robot.hide_markers(*args)
            stop.set()
            render_conn.close()

        thread = threading.Thread(target=control, name="sim-control", daemon=True)
        thread.start()
        pano_thread = None
        if pano is not None:
            pano_thread = threading.Thread(
                target=serve_panorama, args=(robot.render_equirect, *pano, stop),
                name="sim-pano", daemon=True,
            )  # fmt: skip
            pano_thread.start()

        def render_into(t_ns: int) -> None:
            image[...] = robot.render(t_ns)

        while not stop.is_set() and answer_one(render_conn, render_into):
            pass
        stop.set()
        if pano_thread is not None:
            pano_thread.join(RENDER_TIMEOUT_S)
        asyncio.run(robot.close())
    finally:
        shm.close()


class SimRobotProcess:
    """The simulated robot in a child process; the same interface as SimRobot."""

    def __init__(self, cfg: Config, *, seed: int | None = None) -> None:
        from robotd.daemon.simpano import PanoramaLink, needs_panorama
        from robotd.sim.fake_mpu6050 import FakeMPU6050

        self.cfg = cfg
        self.seed = cfg.sim.seed if seed is None else seed
        h, w = cfg.camera.height, cfg.camera.width
        self._shm = shared_memory.SharedMemory(create=True, size=8 * STATE_FLOATS + h * w * 3)
        self._state: np.ndarray | None = np.ndarray(
            (STATE_FLOATS,), dtype=np.float64, buffer=self._shm.buf
        )
        self._state[:] = 0.0
        self._image: np.ndarray | None = np.ndarray(
            (h, w, 3), dtype=np.uint8, buffer=self._shm.buf, offset=8 * STATE_FLOATS
        )
        self.imu_bus = FakeMPU6050(self.seed, address=cfg.imu.address)
        self.imu_bus.set_motion_fn(chip_motion(cfg.imu.z_sign, self._chip_truth))
        self._last_truth: tuple[float, ...] = (0.0,) * STATE_FLOATS
        ctx = mp.get_context("spawn")
        self._render_conn, child_render = ctx.Pipe()
        self._render_requests = FrameRequester(self._render_conn, "simulated camera")
        self._ctl_conn, child_ctl = ctx.Pipe()
        self._pano = PanoramaLink(cfg) if needs_panorama(cfg) else None
        pano_args = self._pano.child_args() if self._pano is not None else None
        self._proc = ctx.Process(
            target=_child_main,
            args=(cfg, self.seed, self._shm.name, child_render, child_ctl, pano_args),
            name="robotd-sim-robot",
            daemon=True,
        )
        self._child_ends = (child_render, child_ctl)
        self._render_lock = threading.Lock()
        self.mcu_port = ""
        self.frames_rendered = 0
        self._closed = False

    def _truth(self) -> tuple[float, ...]:
        # After close() the shared memory is unmapped: a view into it would crash.
        state = self._state
        if state is not None:
            self._last_truth = tuple(float(v) for v in state)
        return self._last_truth

    def _chip_truth(self, t_ns: int) -> tuple[float, float, float, float]:
        """(θ, ω, moved vx, vy) from one read of the shared state, for the fake MPU6050: the
        child's newest step whatever ``t_ns`` (no history crosses the process boundary; the
        child's physics does not stall with the daemon's process, the chip's catch-up does)."""
        t = self._truth()
        return (t[2], t[3], t[5], t[6])

    @property
    def pose(self) -> tuple[float, float, float]:
        """Ground truth (x m, y m, θ rad) from the child's shared memory (last one once closed)."""
        x, y, th = self._truth()[:3]
        return x, y, th

    @property
    def latest_pose(self) -> tuple[float, float, float]:
        """The same: reading the shared memory never waits on the child."""
        return self.pose

    async def start(self) -> None:
        """Start the child and wait until its MCU pty exists (idempotent)."""
        if self._proc.pid is not None:
            return
        self._proc.start()
        for end in self._child_ends:
            end.close()
        if self._pano is not None:
            self._pano.started()
        ready = await asyncio.to_thread(self._ctl_conn.poll, START_TIMEOUT_S)
        if not ready:
            raise HardwareError(f"simulated robot did not start within {START_TIMEOUT_S:.0f} s")
        what, port = self._ctl_conn.recv()
        if what != "ready":
            raise HardwareError(f"simulated robot failed to start: {what}")
        self.mcu_port = port

    async def close(self) -> None:
        """Stop the child and free the shared memory (idempotent)."""
        if self._closed:
            return
        self._closed = True
        if self._proc.is_alive():
            with contextlib.suppress(OSError):
                self._ctl_conn.send(("stop",))
            await asyncio.to_thread(self._proc.join, 5.0)
            if self._proc.is_alive():
                self._proc.kill()
                await asyncio.to_thread(self._proc.join, 2.0)
        self._render_conn.close()
        self._ctl_conn.close()
        if self._pano is not None:
            self._pano.close()
        self._truth()
        self._state = None  # drop the views before unmapping the memory under them
        self._image = None
        self._shm.close()
        self._shm.unlink()

    def render(self, t_ns: int) -> np.ndarray:
        """The frame at capture time ``t_ns`` (called by the camera's grab thread)."""
        with self._render_lock:
            status, detail = self._render_requests.ask(t_ns, RENDER_TIMEOUT_S)
            if status != "ok":
                raise CameraUnplugged(f"simulated camera: {detail}")
            image = self._image
            if image is None:
                raise DeviceGoneError("simulated camera: the simulator was closed")
            self.frames_rendered += 1
            return image.copy()

    def make_camera(self) -> Any:
        """A ``sim`` frame source drawing :meth:`render` at ``[camera] fps`` in real time."""
        return sim_camera(self.cfg, self.render)

    def render_equirect(self, t_ns: int) -> np.ndarray:
        """The 360 camera's frame at capture time ``t_ns`` (its grab thread calls this)."""
        if self._pano is None:
            raise HardwareError("no simulated 360 camera: vision.method uses no markers")
        return self._pano.render(t_ns)

    def make_equirect_camera(self) -> Any:
        """A ``sim`` frame source of the 360 camera, drawn by the child in real time."""
        from robotd.daemon.simpano import open_panorama_source

        return open_panorama_source(self.cfg, self.render_equirect)

    def hide_markers(self, *ids: int) -> None:
        """Take these markers off the hall's walls in the child (none: all back)."""
        self._ctl("hide_markers", *ids)

    def _ctl(self, *msg: Any) -> None:
        self._ctl_conn.send(msg)

    def unplug_camera(self) -> None:
        """Make the camera stop delivering."""
        self._ctl("unplug")

    def replug_camera(self) -> None:
        """Bring the camera back."""
        self._ctl("replug")

    def mcu_fault(self, name: str, *args: Any) -> None:
        """Call a SimulatedMcu fault hook in the child (``reset``, ``silence``, ...)."""
        self._ctl("mcu", name, *args)
