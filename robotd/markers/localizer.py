"""The daemon-facing marker localizer: equirectangular frame in, pose fix out.

Cold (no fix yet, or the last one lost): search the whole ring of views. Warm: predict the
pose from the last fixes (constant velocity per frame), look for each map marker facing the
camera only in a small patch around its predicted bearing, and solve with the prediction
as one more RANSAC hypothesis. If that fails for any reason the same frame is searched cold
before giving up, so tracking can cost a frame's time but never its answer.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from robotd.angles import wrap_angle
from robotd.config import Config
from robotd.markers.detect import MarkerDetector, Observation, ring_views
from robotd.markers.geometry import FloatArray, angle_between, world_to_camera_dirs
from robotd.markers.map import Marker, MarkerMap, load_marker_map
from robotd.markers.resection import Pose6, Resection, solve

MAX_VIEW_ANGLE_DEG = 80.0  # markers seen more obliquely than this are not looked for
PATCH_SIZE_FACTOR = 1.6  # patch half-width in units of the marker's angular radius
MAX_EXTRAPOLATION = 3.0  # frames: a longer gap predicts no further than three steps
NEAR_MARKER_M = 1.0  # a translation step is turned into a bearing change at this range
REPO_ROOT = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class MarkerFix:
    """One localization result. ``ok`` False: no pose, ``reason`` says why.

    Pose: x, y, z (m, world/field frame), roll, pitch, yaw (rad; yaw is the heading θ).
    ``cov_xy_yaw``: 3x3 covariance of (x, y, yaw) for the EKF, m² / m·rad / rad².
    """

    ok: bool
    reason: str
    x: float = math.nan
    y: float = math.nan
    z: float = math.nan
    roll: float = math.nan
    pitch: float = math.nan
    yaw: float = math.nan
    cov_xy_yaw: FloatArray | None = None
    cov6: FloatArray | None = None
    n_markers: int = 0
    ids: tuple[int, ...] = ()
    rejected_ids: tuple[int, ...] = ()
    mode: str = "search"  # "track" when found from the predicted patches
    t_ns: int = 0
    elapsed_s: float = 0.0
    stats: dict[str, float] = field(default_factory=dict)

    @property
    def pose(self) -> Pose6:
        """The pose as :class:`Pose6` (only meaningful when ``ok``)."""
        return Pose6(self.x, self.y, self.z, self.roll, self.pitch, self.yaw)


def resolve_map_path(map_file: str) -> str:
    """``markers.map_file`` as a path: empty = the shipped map; relative = cwd, else repo."""
    if not map_file:
        return ""
    p = Path(map_file)
    if p.is_absolute() or p.exists():
        return str(p)
    return str(REPO_ROOT / p)


class MarkerLocalizer:
    """Pose from equirectangular frames and a marker map (see the module docstring).

    Not thread-safe: one frame at a time (the daemon calls it from one executor job).
    """

    def __init__(
        self,
        marker_map: MarkerMap,
        *,
        width: int = 2048,
        height: int = 1024,
        solver: str = "lsq",
        min_markers: int = 3,
        bearing_sigma_deg: float = 0.03,
        outlier_gate_deg: float = 0.5,
        ring_n: int = 8,
        ring_fov_deg: float = 90.0,
        tracking: bool = True,
        track_margin_deg: float = 3.0,
        full_search_every: int = 0,
    ) -> None:
        self.map = marker_map
        self.detector = MarkerDetector(
            marker_map, width, height, ring=ring_views(width, ring_n, ring_fov_deg)
        )
        self.solver, self.min_markers = solver, min_markers
        self.sigma_rad = math.radians(bearing_sigma_deg)
        self.gate_rad = math.radians(outlier_gate_deg)
        self.tracking, self.margin_rad = tracking, math.radians(track_margin_deg)
        self.full_search_every = full_search_every
        self._fixes: deque[tuple[int, Pose6]] = deque(maxlen=2)  # (t_ns, pose), newest last
        self._since_search = 0
        self.counts = {"frames": 0, "fixes": 0, "searches": 0, "tracked": 0, "fallbacks": 0}

    @classmethod
    def from_config(cls, cfg: Config, marker_map: MarkerMap | None = None) -> MarkerLocalizer:
        """Build from ``cfg.markers`` (``marker_map`` instead of ``markers.map_file`` if
        given); raises ConfigError for a bad or missing map file.

        ``markers.opencv_threads`` > 0 sets OpenCV's worker threads for the whole process:
        the views are small, and on a loaded 2-core NUC OpenCV's own thread pool makes each
        remap and detection wait for a core (measured: 24 ms per tracked frame with 1
        thread, 57 ms with 2, under load). The rest of the daemon runs alongside anyway.
        """
        m = cfg.markers
        if m.opencv_threads > 0:
            import cv2

            cv2.setNumThreads(m.opencv_threads)
        return cls(
            marker_map or load_marker_map(resolve_map_path(m.map_file)),
            width=m.equirect_width,
            height=m.equirect_height,
            solver=m.solver,
            min_markers=m.min_markers,
            bearing_sigma_deg=m.bearing_sigma_deg,
            outlier_gate_deg=m.outlier_gate_deg,
            ring_n=m.ring_views,
            ring_fov_deg=m.ring_fov_deg,
            tracking=m.tracking,
            track_margin_deg=m.track_margin_deg,
            full_search_every=m.full_search_every,
        )

    def reset(self) -> None:
        """Forget the track (after a kidnap, or between unrelated image sequences)."""
        self._fixes.clear()

    def set_prior(self, pose: Pose6, t_ns: int) -> None:
        """Track from this pose (e.g. the EKF's estimate) instead of the last fix."""
        self._fixes.clear()
        self._fixes.append((t_ns, pose))

    @property
    def last_fix(self) -> Pose6 | None:
        """The newest pose this localizer produced (or was given), None when lost."""
        return self._fixes[-1][1] if self._fixes else None

    # --- prediction ------------------------------------------------------------------------
    def _predicted(self, t_ns: int) -> tuple[Pose6, float] | None:
        """Pose predicted for ``t_ns`` (constant velocity over the last two fixes) and the
        extra angular margin its uncertainty deserves (rad)."""
        if not self._fixes:
            return None
        if len(self._fixes) == 1:
            return self._fixes[0][1], 0.0
        (t1, p1), (t2, p2) = self._fixes
        a, b = p1.vector(), p2.vector()
        step = b - a
        step[3:] = wrap_angle(step[3:])
        scale = (t_ns - t2) / (t2 - t1) if t2 > t1 else 1.0
        step *= min(max(scale, 0.0), MAX_EXTRAPOLATION)
        # An unmodelled change of speed moves bearings by up to about one step's rotation
        # plus one step's translation seen from a near marker.
        extra = abs(float(step[5])) + float(np.linalg.norm(step[:3])) / NEAR_MARKER_M
        return Pose6.from_vector(b + step), extra

    def _track_requests(
        self, pose: Pose6, extra_rad: float
    ) -> list[tuple[Marker, FloatArray, float]]:
        reqs: list[tuple[Marker, FloatArray, float]] = []
        cos_max = math.cos(math.radians(MAX_VIEW_ANGLE_DEG))
        r_wc, pos = pose.r_wc, pose.position
        for m in self.map.markers:
            to_cam = pos - m.center
            dist = float(np.linalg.norm(to_cam))
            if dist < 1e-6 or float(to_cam @ m.normal) / dist < cos_max:
                continue
            corners = world_to_camera_dirs(m.corners(), pos, r_wc)
            centre = world_to_camera_dirs(m.center[None], pos, r_wc)[0]
            radius = float(np.max(angle_between(corners, centre[None])))
            reqs.append((m, centre, PATCH_SIZE_FACTOR * radius + self.margin_rad + extra_rad))
        return reqs

    # --- the one call ------------------------------------------------------------------------
    def locate(
        self, equirect_bgr: np.ndarray, *, t_ns: int | None = None, force_search: bool = False
    ) -> MarkerFix:
        """Pose from one equirectangular frame (BGR or gray, ``width`` x ``height``).

        Raises ValueError for a frame of the wrong size; every other failure is a fix with
        ``ok`` False and its reason (too few markers, inconsistent markers, ...).
        """
        t0 = time.perf_counter()
        t_ns = time.monotonic_ns() if t_ns is None else t_ns
        self.counts["frames"] += 1
        self.detector.check_size(equirect_bgr)
        result: Resection | None = None
        obs: list[Observation] = []
        mode = "search"
        predicted = None if (force_search or not self.tracking) else self._predicted(t_ns)
        due = self.full_search_every > 0 and self._since_search >= self.full_search_every
        if predicted is not None and not due:
            pose, extra = predicted
            obs = self.detector.track(equirect_bgr, self._track_requests(pose, extra))
            result = self._solve(obs, pose)
            mode = "track"
            if not result.ok:
                self.counts["fallbacks"] += 1
        if result is None or not result.ok:
            obs = self.detector.search(equirect_bgr)
            result = self._solve(obs, self.last_fix)
            mode = "search"
            self.counts["searches"] += 1
            self._since_search = 0
        else:
            self.counts["tracked"] += 1
            self._since_search += 1
        elapsed = time.perf_counter() - t0
        if not result.ok or result.pose is None:
            self.reset()
            return MarkerFix(
                False,
                result.reason,
                n_markers=len(result.ids),
                ids=result.ids,
                rejected_ids=result.rejected_ids,
                mode=mode,
                t_ns=t_ns,
                elapsed_s=elapsed,
            )
        self.counts["fixes"] += 1
        self._fixes.append((t_ns, result.pose))
        p = result.pose
        return MarkerFix(
            True,
            "",
            p.x,
            p.y,
            p.z,
            p.roll,
            p.pitch,
            p.yaw,
            result.cov_xy_yaw,
            result.cov6,
            len(result.ids),
            result.ids,
            result.rejected_ids,
            mode,
            t_ns,
            elapsed,
            {"rms_deg": math.degrees(result.rms_rad), "n_observations": float(len(obs))},
        )

    def _solve(self, obs: list[Observation], initial: Pose6 | None) -> Resection:
        return solve(
            obs,
            self.map,
            method=self.solver,
            initial=initial,
            min_markers=self.min_markers,
            bearing_sigma_rad=self.sigma_rad,
            outlier_gate_rad=self.gate_rad,
        )
