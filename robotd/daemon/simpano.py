"""The simulated robot's 360-degree camera: the field's hall and its wall markers, rendered.

The marker map the daemon localizes against (``markers.map_file``; in simulation the
shipped :data:`FIELD_MARKER_MAP`) is in frame F, where the krsbi carpet starts at negative
coordinates (x_f -0.625, y_f -1.0). :class:`robotd.sim.equirect.EquirectRenderer` renders a
box room ``[0, size_x] x [0, size_y] x [0, height]``, so the simulator renders in a *hall
frame* H translated from F: ``H = F - origin``, ``origin`` the hall's south-west corner in
F. The hall box is taken from the walls the markers hang on (every marker on one of four
axis-aligned walls, at least one per wall), so map and picture cannot disagree; the
localizer is given the frame-F map and its fixes are field poses.

The camera rides ``markers.camera_height_m`` above the floor, ``mount_offset_m`` /
``mount_yaw_deg`` from the robot's centre and heading (:mod:`robotd.daemon.markers_fix`),
level. Other robots are drawn as pillars ``sim.robot_height_m`` tall (they hide what is
behind them). Frames come at ``min(markers.camera_fps, markers.solve_rate_hz)``: the daemon
solves no more often, and a 2048 x 1024 frame costs ~0.1 s of CPU.

:class:`PanoramaLink` / :func:`serve_panorama` carry the frames from the simulator's child
process (:mod:`robotd.daemon.simproc`) through shared memory, like its omni camera.
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing as mp
import threading
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from multiprocessing import shared_memory
from pathlib import Path
from typing import Any, Final

import numpy as np

from robotd.config import Config
from robotd.daemon.frame_pipe import FrameRequester, answer_one
from robotd.errors import ConfigError
from robotd.sensors.camera.base import DeviceGoneError

FIELD_MARKER_MAP: Final = Path(__file__).resolve().parent / "data" / "field_markers.toml"
HALL_MIN_HEIGHT_M: Final = 4.0
HALL_HEADROOM_M: Final = 0.5  # ceiling above the highest marker's edge
AXIS_COS: Final = math.cos(math.radians(5.0))  # a wall normal within 5 deg of an axis
WALL_SPREAD_M: Final = 0.1  # markers of one wall this far apart (along its normal): two walls
RENDER_TIMEOUT_S: Final = 3.0  # a 2048 x 1024 frame takes ~0.1 s of CPU, more under load
MIN_FRAME_AGE_PERIODS: Final = 2.5  # a frame is stale after this many frame periods
# (name, axis, sign of the normal): the normal points into the room
WALLS: Final = (("west", 0, 1.0), ("east", 0, -1.0), ("south", 1, 1.0), ("north", 1, -1.0))


def needs_panorama(cfg: Config) -> bool:
    """Whether ``cfg``'s localization method uses the 360-degree camera."""
    return cfg.vision.method in ("markers", "both")


def sim_map_path(cfg: Config) -> Path:
    """The map the simulated hall is built from: ``markers.map_file``, else the field's."""
    from robotd.markers.localizer import resolve_map_path

    return (
        Path(resolve_map_path(cfg.markers.map_file)) if cfg.markers.map_file else FIELD_MARKER_MAP
    )


@dataclass(frozen=True)
class Hall:
    """The simulated hall: its box (frame H) and where H's origin lies in frame F (m)."""

    room: Any  # robotd.markers.map.Room
    origin_x: float
    origin_y: float

    def to_hall(self, x: float, y: float) -> tuple[float, float]:
        """Frame F -> frame H (m)."""
        return x - self.origin_x, y - self.origin_y


def hall_from_map(marker_map: Any, carpet: Sequence[float]) -> Hall:
    """The box hall whose four walls carry ``marker_map``'s markers (frame F map).

    ``carpet`` (x_min, y_min, x_max, y_max, frame F) must lie inside it. Raises ConfigError
    naming the marker or wall that does not fit a box hall.
    """
    from robotd.markers.map import Room

    where = f"simulated hall from marker map {marker_map.source}"
    planes: dict[str, list[float]] = {name: [] for name, _, _ in WALLS}
    top = 0.0
    for m in marker_map.markers:
        for name, axis, sign in WALLS:
            if sign * float(m.normal[axis]) >= AXIS_COS:
                planes[name].append(float(m.center[axis]))
                break
        else:
            raise ConfigError(
                f"{where}: marker {m.id} faces {m.normal.round(3).tolist()}; the simulator "
                "renders a box hall with markers on its four walls (normals along +-x, +-y)"
            )
        top = max(top, float(m.center[2]) + m.size_m)
    missing = [name for name, found in planes.items() if not found]
    if missing:
        raise ConfigError(f"{where}: no marker on the {', '.join(missing)} wall(s)")
    walls = {}
    for name, found in planes.items():
        if max(found) - min(found) > WALL_SPREAD_M:
            raise ConfigError(
                f"{where}: the {name} wall's markers lie {min(found):.3f}..{max(found):.3f} m "
                f"apart along its normal (> {WALL_SPREAD_M} m): not one flat wall"
            )
        walls[name] = min(found) if name in ("west", "south") else max(found)
    x0, y0, x1, y1 = (float(c) for c in carpet)
    if not (
        walls["west"] < x0 and walls["east"] > x1 and walls["south"] < y0 and walls["north"] > y1
    ):
        raise ConfigError(
            f"{where}: walls x {walls['west']}..{walls['east']}, y {walls['south']}..{walls['north']} m "
            f"do not enclose the carpet x {x0}..{x1}, y {y0}..{y1} m"
        )
    height = max(HALL_MIN_HEIGHT_M, top + HALL_HEADROOM_M)
    room = Room(walls["east"] - walls["west"], walls["north"] - walls["south"], height)
    return Hall(room, walls["west"], walls["south"])


def panorama_camera_section(cfg: Config) -> Any:
    """The CameraSection of the simulated 360 camera (``sim`` backend, equirect size)."""
    m = cfg.markers
    fps = min(m.camera_fps, m.solve_rate_hz)
    return dataclasses.replace(
        cfg.camera,
        backend="sim",
        width=m.equirect_width,
        height=m.equirect_height,
        fps=fps,
        max_frame_age_s=max(cfg.camera.max_frame_age_s, MIN_FRAME_AGE_PERIODS / fps),
    )


def open_panorama_source(cfg: Config, render: Callable[[int], np.ndarray]) -> Any:
    """A real-time ``sim`` frame source drawing ``render(t_ns)`` (not started)."""
    from robotd.sensors import open_camera

    return open_camera(panorama_camera_section(cfg), render=render, realtime=True)


class PanoramaCamera:
    """Renders the equirectangular frame the robot's 360 camera sees at a field pose.

    Not thread-safe: one render at a time (the camera's grab thread). Raises ConfigError
    for a map that does not make a box hall (:func:`hall_from_map`).
    """

    def __init__(self, cfg: Config, seed: int = 0) -> None:
        from robotd.daemon.markers_fix import Mount
        from robotd.field import field_preset
        from robotd.markers.map import Marker, load_marker_map
        from robotd.sim.equirect import EquirectRenderer

        self.cfg = cfg
        self.map = load_marker_map(sim_map_path(cfg))
        self.hall = hall_from_map(self.map, field_preset(cfg.field.preset).carpet)
        self.mount = Mount.from_config(cfg.markers)
        shift = np.array([self.hall.origin_x, self.hall.origin_y, 0.0])
        self._markers = tuple(
            Marker(m.id, m.center - shift, m.normal, m.up, m.size_m) for m in self.map.markers
        )
        self.renderer = EquirectRenderer(
            self.hall.room,
            self.map.dictionary,
            self._markers,
            width=cfg.markers.equirect_width,
            height=cfg.markers.equirect_height,
            seed=seed,
        )
        self.hidden: frozenset[int] = frozenset()
        self.frames = 0

    def hide_markers(self, ids: Iterable[int] = ()) -> None:
        """Take these markers off the walls (a test's fault: people in front, a marker
        fallen down); ``hide_markers()`` hangs them all again."""
        self.hidden = frozenset(int(i) for i in ids)
        # The renderer draws exactly its ``markers`` (each one's codes are made at init).
        self.renderer.markers = tuple(m for m in self._markers if m.id not in self.hidden)

    def render(
        self, x: float, y: float, theta: float, obstacles: Iterable[tuple[float, float, float]] = ()
    ) -> np.ndarray:
        """The BGR frame (height, width, 3) with the robot at (x, y) m, heading θ rad, frame F.

        ``obstacles``: other robots (x, y, radius m, frame F). Raises DeviceGoneError when
        the camera would be outside the hall (the robot left the carpet by far).
        """
        from robotd.sim.equirect import Pillar

        cx, cy, yaw = self.mount.camera_from_robot(x, y, theta)
        hx, hy = self.hall.to_hall(cx, cy)
        h_robot = self.cfg.sim.robot_height_m
        pillars = [Pillar(*self.hall.to_hall(ox, oy), r, h_robot) for ox, oy, r in obstacles]
        try:
            image = self.renderer.render(
                hx, hy, self.mount.height_m, 0.0, 0.0, yaw, clutter=pillars
            )
        except ValueError as err:
            raise DeviceGoneError(f"simulated 360 camera: {err}") from err
        self.frames += 1
        return image


class PanoramaLink:
    """Parent side of the 360 camera in the simulator's child process.

    The child renders into shared memory when :meth:`render` sends it the capture time
    (:func:`serve_panorama` in a child thread, beside the omni camera's loop).
    """

    def __init__(self, cfg: Config) -> None:
        h, w = cfg.markers.equirect_height, cfg.markers.equirect_width
        self.cfg = cfg
        self._shm = shared_memory.SharedMemory(create=True, size=h * w * 3)
        self._image: np.ndarray | None = np.ndarray((h, w, 3), dtype=np.uint8, buffer=self._shm.buf)
        self._conn, self._child_conn = mp.get_context("spawn").Pipe()
        self._requests = FrameRequester(self._conn, "simulated 360 camera")
        self._lock = threading.Lock()
        self.frames = 0

    def child_args(self) -> tuple[str, Any]:
        """What the child needs: the shared memory's name and its end of the pipe."""
        return self._shm.name, self._child_conn

    def started(self) -> None:
        """The child has its end: close ours of it."""
        self._child_conn.close()

    def render(self, t_ns: int) -> np.ndarray:
        """The frame at capture time ``t_ns`` (the camera's grab thread calls this)."""
        with self._lock:
            status, detail = self._requests.ask(t_ns, RENDER_TIMEOUT_S)
            image = self._image
            if status != "ok" or image is None:
                raise DeviceGoneError(f"simulated 360 camera: {detail or 'closed'}")
            self.frames += 1
            return image.copy()

    def close(self) -> None:
        """Drop the pipe and free the shared memory (after the child stopped; idempotent)."""
        with self._lock:
            if self._image is None:
                return
            self._image = None  # the view must go before the memory under it
            self._conn.close()
            self._shm.close()
            self._shm.unlink()


def serve_panorama(
    render: Callable[[int], np.ndarray], shm_name: str, conn: Any, stop: threading.Event
) -> None:
    """Child side: answer render requests until ``stop`` or the parent goes away."""
    shm = shared_memory.SharedMemory(name=shm_name)
    view: list[np.ndarray] = []  # the image in shared memory, made at the first frame

    def render_into(t_ns: int) -> None:
        frame = render(t_ns)
        if not view:
            view.append(np.ndarray(frame.shape, dtype=np.uint8, buffer=shm.buf))
        view[0][...] = frame

    try:
        while not stop.is_set() and answer_one(conn, render_into):
            pass
    finally:
        view.clear()  # the view must go before the memory under it
        conn.close()
        shm.close()
