"""ArUco detection on perspective re-projections of an equirectangular image.

ArUco (``cv2.aruco.ArucoDetector``) assumes straight edges, which the equirectangular
projection bends, and no detector sees a marker cut in two by the image seam or by a cube
face boundary (the report's U route lost 358 degrees of yaw on exactly that). So we never
detect on the equirectangular image itself: we re-project it into pinhole views with
``cv2.remap`` and map the detected corners back to bearings.

Two kinds of views:

- **search ring** (no prior pose): ``n`` views around the horizon, each ``fov`` wide,
  overlapping by ``fov - 360/n`` degrees. A marker narrower than the overlap lies whole
  inside at least one view wherever it is, the seam included; a marker seen in two views
  is kept once, from the view where it is nearest the optical axis (least stretched).
- **tracking patches** (a predicted pose): one small view centred on each marker's
  predicted bearing, a few times the marker's angular size. Cheap, and centred, so never
  split by anything.

Every view samples at about the equirectangular image's own resolution (``W / 2π`` px/rad
at the optical axis), so no detail is invented or thrown away.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from robotd.markers.geometry import (
    FloatArray,
    angle_between,
    look_at_rotation,
    pinhole_pixel_to_ray,
    vector_to_bearing,
)
from robotd.markers.map import Marker, MarkerMap
from robotd.markers.refine import diagonal_centre, refine_corners

EDGE_MARGIN_PX = 2.0  # a quad touching the view border may be a cut marker: not trusted
DUPLICATE_SEPARATION = 2.0  # same id this many marker sizes apart = two physical things
MAX_PATCH_PX = 360  # tracking patches larger than this are sampled coarser (near markers)
MIN_PATCH_PX = 48
PATCH_SIZE_STEP_PX = 16
PATCH_ELEVATION_STEP_RAD = math.radians(1.0)
PATCH_CACHE_SIZE = 256  # canonical patch maps kept (a few MB at most)


@dataclass(frozen=True)
class View:
    """A pinhole re-projection: size, focal length (px), rotation into the camera frame."""

    name: str
    width: int
    height: int
    focal_px: float
    r_cv: FloatArray

    @property
    def axis(self) -> FloatArray:
        """The optical axis, unit, camera frame."""
        return self.r_cv[:, 0]


@dataclass(frozen=True)
class Observation:
    """One detected marker: unit camera-frame directions of its corners (4, 3, ArUco order
    TL, TR, BR, BL) and of its centre, the view it came from, its side length in px."""

    id: int
    corners: FloatArray
    center: FloatArray
    view: str
    side_px: float

    def bearings(self) -> tuple[FloatArray, FloatArray]:
        """(azimuth, elevation) in rad of the centre and the four corners, shape (5,) each
        (geometry.py conventions: azimuth CCW from the camera's forward axis)."""
        return vector_to_bearing(np.vstack([self.center, self.corners]))


def equirect_maps(view: View, eq_width: int, eq_height: int) -> tuple[np.ndarray, np.ndarray]:
    """``cv2.remap`` maps (float32) sampling a view from an equirectangular image.

    Columns may fall off either end of the image: remap with ``BORDER_WRAP``.
    """
    cx, cy = (view.width - 1) / 2.0, (view.height - 1) / 2.0
    xs = (cx - np.arange(view.width, dtype=np.float32))[None, :]
    ys = (cy - np.arange(view.height, dtype=np.float32))[:, None]
    r = view.r_cv.astype(np.float32)
    f = np.float32(view.focal_px)
    # camera-frame ray (unnormalised) = R_cv @ (f, x, y)
    rx = r[0, 0] * f + r[0, 1] * xs + r[0, 2] * ys
    ry = r[1, 0] * f + r[1, 1] * xs + r[1, 2] * ys
    rz = r[2, 0] * f + r[2, 1] * xs + r[2, 2] * ys
    az = np.arctan2(ry, rx)
    el = np.arctan2(rz, np.hypot(rx, ry))
    u = (np.float32(math.pi) - az) * np.float32(eq_width / (2 * math.pi)) - np.float32(0.5)
    v = (np.float32(math.pi / 2) - el) * np.float32(eq_height / math.pi) - np.float32(0.5)
    return u.astype(np.float32), v.astype(np.float32)


def ring_views(
    eq_width: int, n: int = 8, fov_deg: float = 90.0, vfov_deg: float = 80.0, scale: float = 1.0
) -> list[View]:
    """The search ring: ``n`` views of ``fov_deg`` x ``vfov_deg`` around the horizon."""
    if not 0 < fov_deg < 170 or n * fov_deg <= 360:
        raise ValueError(f"ring of {n} x {fov_deg} deg views leaves gaps; need n * fov > 360")
    f = eq_width / (2 * math.pi) * scale
    w = round(2 * f * math.tan(math.radians(fov_deg) / 2))
    h = round(2 * f * math.tan(math.radians(vfov_deg) / 2))
    return [View(f"ring{k}", w, h, f, look_at_rotation(2 * math.pi * k / n, 0.0)) for k in range(n)]


def make_detector(
    dictionary: str, *, refine: str = "subpix", patch: bool = False
) -> cv2.aruco.ArucoDetector:
    """An ArucoDetector for a predefined dictionary, tuned for small, distant markers.

    ``patch``: for tracking patches, where the marker fills a known part of the view:
    skip small candidates and use two adaptive-threshold windows instead of three (half
    the time; on 288 patches of the report's routes it found the same markers).
    """
    params = cv2.aruco.DetectorParameters()
    methods = {
        "none": cv2.aruco.CORNER_REFINE_NONE,
        "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
        "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
        "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
    }
    params.cornerRefinementMethod = methods[refine]
    # 20 px markers have 3-4 px cells: a 5 px window would reach into the code bits and
    # bias the corner; the relative window (a fraction of the cell) keeps it on the edge.
    params.cornerRefinementWinSize = 3
    params.relativeCornerRefinmentWinSize = 0.3
    params.minMarkerPerimeterRate = 0.02
    params.minDistanceToBorder = 1
    if patch:
        params.minMarkerPerimeterRate = 0.3  # the marker spans a third or more of the patch
        params.adaptiveThreshWinSizeMax = 13
    return cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)), params
    )


class MarkerDetector:
    """Finds map markers in equirectangular frames (BGR or gray), as bearings.

    ``search(frame)`` scans the ring; ``track(frame, predictions)`` looks only in patches
    around predicted bearings. Both return at most one observation per physical marker.
    """

    def __init__(
        self,
        marker_map: MarkerMap,
        eq_width: int,
        eq_height: int,
        *,
        ring: Sequence[View] | None = None,
        refine: str = "subpix",
        edge_refine: bool = True,
    ) -> None:
        self.map = marker_map
        self.eq_width, self.eq_height = eq_width, eq_height
        self._detector = make_detector(marker_map.dictionary, refine=refine)
        self._patch_detector = make_detector(marker_map.dictionary, refine=refine, patch=True)
        self._cells = self._detector.getDictionary().markerSize + 2
        self.edge_refine = edge_refine
        self.refine_failures = 0  # markers whose edges could not be fitted (kept ArUco's)
        self.ring = list(ring) if ring is not None else ring_views(eq_width)
        self._ring_maps = [
            cv2.convertMaps(*equirect_maps(v, eq_width, eq_height), cv2.CV_16SC2) for v in self.ring
        ]
        self.native_f = eq_width / (2 * math.pi)
        self._patch_maps: dict[tuple[int, int, float], tuple[np.ndarray, np.ndarray]] = {}

    def gray(self, frame: np.ndarray) -> np.ndarray:
        """The frame as 8-bit gray; ValueError if its size is not the configured one."""
        self.check_size(frame)
        return cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.ndim == 3 else frame

    def check_size(self, frame: np.ndarray) -> None:
        """ValueError naming both sizes if ``frame`` is not ``eq_width`` x ``eq_height``."""
        if frame.shape[0] != self.eq_height or frame.shape[1] != self.eq_width:
            raise ValueError(
                f"equirect frame is {frame.shape[1]}x{frame.shape[0]}, expected "
                f"{self.eq_width}x{self.eq_height} (markers.equirect_width / _height)"
            )

    def _detect_view(
        self,
        src: np.ndarray,
        view: View,
        maps: tuple[np.ndarray, np.ndarray],
        detector: cv2.aruco.ArucoDetector | None = None,
    ) -> list[Observation]:
        img = cv2.remap(src, maps[0], maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
        if img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        corners, ids, _ = (detector or self._detector).detectMarkers(img)
        out: list[Observation] = []
        if ids is None:
            return out
        for quad, mid in zip(corners, ids.ravel(), strict=True):
            q = quad.reshape(4, 2).astype(np.float64)
            if self.map.get(int(mid)) is None:
                continue  # a code we were not told about: someone else's marker
            m = EDGE_MARGIN_PX
            if (
                q[:, 0].min() < m
                or q[:, 1].min() < m
                or q[:, 0].max() > view.width - 1 - m
                or q[:, 1].max() > view.height - 1 - m
            ):
                continue
            centre = _diagonal_intersection(q)
            rays = pinhole_pixel_to_ray(
                np.vstack([q, centre]), view.width, view.height, view.focal_px, view.r_cv
            )
            side = float(np.mean(np.linalg.norm(q - np.roll(q, -1, axis=0), axis=1)))
            out.append(Observation(int(mid), rays[:4], rays[4], view.name, side))
        return out

    def search(self, frame: np.ndarray) -> list[Observation]:
        """Scan the whole ring (no prior pose needed)."""
        gray = self.gray(frame)
        found: list[tuple[float, Observation]] = []
        for view, maps in zip(self.ring, self._ring_maps, strict=True):
            for ob in self._detect_view(gray, view, maps):
                found.append((float(angle_between(ob.center, view.axis)), ob))
        return self._refined(gray, _dedupe(found))

    def track(
        self, frame: np.ndarray, predictions: Iterable[tuple[Marker, FloatArray, float]]
    ) -> list[Observation]:
        """Look for each marker only around its predicted bearing.

        ``predictions``: (marker, predicted unit centre direction in the camera frame,
        half-width of the patch in rad). Markers not found are simply absent. A BGR frame
        is sampled as is and only the patches converted to gray (cheaper than the frame).
        """
        self.check_size(frame)
        found: list[tuple[float, Observation]] = []
        for marker, direction, half_rad in predictions:
            x, y, z = (float(c) for c in direction)
            az, el = math.atan2(y, x), math.atan2(z, math.hypot(x, y))
            view, maps = self._patch(az, el, half_rad, marker.id)
            for ob in self._detect_view(frame, view, maps, self._patch_detector):
                if ob.id == marker.id:
                    found.append((float(angle_between(ob.center, view.axis)), ob))
        return self._refined(frame, _dedupe(found))

    def _refined(self, src: np.ndarray, obs: list[Observation]) -> list[Observation]:
        """Corners re-fitted from the edges on the sphere (refine.py); ArUco's where that
        fails (their sub-pixel refinement, biased inwards by a fraction of a pixel)."""
        if not self.edge_refine or not obs:
            return obs
        corners, ok = refine_corners(src, np.stack([o.corners for o in obs]), self._cells)
        self.refine_failures += int(np.sum(~ok))
        centres = diagonal_centre(corners)
        return [
            Observation(o.id, corners[i], centres[i], o.view, o.side_px) for i, o in enumerate(obs)
        ]

    def _patch(
        self, az: float, el: float, half_rad: float, marker_id: int
    ) -> tuple[View, tuple[np.ndarray, np.ndarray]]:
        """A square view centred near (az, el) and its remap maps.

        Turning a view about the camera's up axis only shifts its equirectangular map
        sideways, so maps are computed once per (elevation step, size) at azimuth 0, kept
        in OpenCV's fixed-point form, and shifted by whole pixels: the view's azimuth is
        rounded to one equirectangular pixel, its elevation to ``PATCH_ELEVATION_STEP_RAD``
        and its size to ``PATCH_SIZE_STEP_PX``. The view says exactly where it looks, so
        the bearings lose nothing; the marker is just a hair off the patch centre.
        """
        half_rad = min(half_rad, math.radians(60))
        f = self.native_f
        size = 2 * f * math.tan(half_rad)
        if size > MAX_PATCH_PX:
            f *= MAX_PATCH_PX / size
            size = MAX_PATCH_PX
        step = PATCH_SIZE_STEP_PX
        size_px = max(MIN_PATCH_PX, math.ceil(size / step) * step)
        el_q = round(el / PATCH_ELEVATION_STEP_RAD) * PATCH_ELEVATION_STEP_RAD
        key = (round(el / PATCH_ELEVATION_STEP_RAD), size_px, round(f, 6))
        canon = self._patch_maps.get(key)
        if canon is None:
            if len(self._patch_maps) >= PATCH_CACHE_SIZE:
                self._patch_maps.pop(next(iter(self._patch_maps)))
            mx, my = equirect_maps(
                View("canon", size_px, size_px, f, look_at_rotation(0.0, el_q)),
                self.eq_width,
                self.eq_height,
            )
            canon = cv2.convertMaps(mx, my, cv2.CV_16SC2)
            self._patch_maps[key] = canon
        k = round(az * self.eq_width / (2 * math.pi))  # whole equirectangular pixels
        az_q = k * 2 * math.pi / self.eq_width
        xy = canon[0].copy()
        xy[..., 0] -= k  # off the image's ends is fine: BORDER_WRAP wraps any offset
        view = View(f"track{marker_id}", size_px, size_px, f, look_at_rotation(az_q, el_q))
        return view, (xy, canon[1])


def _diagonal_intersection(q: FloatArray) -> FloatArray:
    """Image of the square's centre: where its diagonals cross (a projective invariant)."""
    p, r = q[0], q[2] - q[0]
    s0, s = q[1], q[3] - q[1]
    denom = r[0] * s[1] - r[1] * s[0]
    if abs(denom) < 1e-12:
        return np.asarray(q.mean(axis=0))
    t = ((s0[0] - p[0]) * s[1] - (s0[1] - p[1]) * s[0]) / denom
    return np.asarray(p + t * r)


def _dedupe(found: list[tuple[float, Observation]]) -> list[Observation]:
    """One observation per physical marker: for each id, the one nearest its view's axis;
    a second sighting of the same id far from the first (a decoy, a reflection) is kept
    apart for the solver's outlier test to judge."""
    kept: list[Observation] = []
    for _, ob in sorted(found, key=lambda item: item[0]):
        size = max(1e-6, float(angle_between(ob.corners[0], ob.corners[2])))
        same = [
            k
            for k in kept
            if k.id == ob.id
            and float(angle_between(k.center, ob.center)) < DUPLICATE_SEPARATION * size
        ]
        if not same:
            kept.append(ob)
    return kept
