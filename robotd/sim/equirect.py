"""A 360-degree equirectangular camera in a box room with ArUco markers on its walls.

The report's simulated world (its section 4.5, Webots): a room (10 x 10 m), markers of known
position on the walls, a spherical camera on the vehicle. This renderer ray-casts the
equirectangular image (conventions in :mod:`robotd.markers.geometry`) against the room's
six faces in one vectorised pass (at half resolution: the surfaces carry only smooth
texture), samples a procedural texture atlas with ``cv2.remap``, then draws at full
resolution each marker (OpenCV's own ``generateImageMarker`` codes with a white quiet
zone, from the marker map) only inside its small angular bounding box, pre-filtered to its
projected size (so far markers are not aliased), and optional clutter: vertical pillars
that hide what is behind them. Gain, white balance and blur are randomised per frame from a
seeded RNG; sensor noise is read from a seeded bank at a random offset.

What it does not simulate: lens stitching seams of a real dual-fisheye camera, motion
blur, rolling shutter, exposure changes across the sphere, shadows, reflections.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from robotd.markers.geometry import (
    FloatArray,
    bearing_to_equirect,
    bearing_to_vector,
    equirect_to_bearing,
    rpy_to_matrix,
    vector_to_bearing,
)
from robotd.markers.map import Marker, MarkerMap, Room

TEXTURE_PX_PER_M = 40.0  # wall atlas resolution: walls carry only low-frequency detail
MASTER_PX_PER_CELL = 128  # codes drawn once at 128 px per cell: halves exactly 7 times
MARKER_EDGE_SAMPLES = 9  # points per quad edge for the bounding box (edges curve in equirect)
BBOX_MARGIN_PX = 3
NOISE_SIGMA_GRAY = 2.0  # per channel, grey levels
NOISE_PAD_PX = 64
LIGHT_DIR = np.array([0.35, 0.25, 0.9]) / np.linalg.norm([0.35, 0.25, 0.9])


@dataclass(frozen=True)
class Pillar:
    """A vertical cylinder standing on the floor (clutter): centre, radius, height, metres."""

    x: float
    y: float
    radius_m: float
    height_m: float
    gray: int = 90


def _shade(normal: FloatArray) -> float:
    """Diffuse + ambient light factor of a surface with this world normal."""
    return 0.72 + 0.28 * abs(float(normal @ LIGHT_DIR))


def _wall_texture(
    w_m: float,
    h_m: float,
    base: tuple[int, int, int],
    rng: np.random.Generator,
    k: float,
    panels_m: float = 2.5,
) -> np.ndarray:
    """Painted wall: smooth mottling, panel seams, a dado line and a baseboard (BGR uint8)."""
    w, h = max(2, round(w_m * k)), max(2, round(h_m * k))
    noise: np.ndarray = cv2.GaussianBlur(
        rng.normal(0.0, 1.0, (h, w)).astype(np.float32), (0, 0), 6.0
    )
    noise = noise * np.float32(6.0 / max(1e-6, float(noise.std())))
    img = np.empty((h, w, 3), np.float32)
    for c in range(3):
        img[..., c] = base[c] + noise
    xs = np.arange(w) / k
    seam = np.abs(((xs + panels_m / 2) % panels_m) - panels_m / 2) < 0.02
    img[:, seam] *= 0.8
    zs = h_m - (np.arange(h) + 0.5) / k  # row 0 is the top of the wall
    img[np.abs(zs - 1.0) < 0.03] *= 0.85
    img[zs < 0.15] *= 0.55
    return np.clip(img, 0, 255).astype(np.uint8)


class EquirectRenderer:
    """Render equirectangular BGR frames of a room with markers.

    ``markers`` may differ from what a localizer is told (decoys, missing markers): the
    renderer draws exactly what it is given. Raises ValueError for a camera outside the room.
    """

    def __init__(
        self,
        room: Room,
        dictionary: str,
        markers: Sequence[Marker],
        *,
        width: int = 2048,
        height: int = 1024,
        seed: int = 0,
    ) -> None:
        if width != 2 * height or height < 16:
            raise ValueError(f"equirect size {width}x{height}: must be 2:1 (e.g. 2048x1024)")
        self.room, self.width, self.height = room, width, height
        self.markers = tuple(markers)
        self._rng = np.random.default_rng(seed)
        vv, uu = np.mgrid[0:height, 0:width]
        az, el = equirect_to_bearing(uu.ravel(), vv.ravel(), width, height)
        self._rays_c = bearing_to_vector(az, el).astype(np.float32)  # (N, 3) camera frame
        vv, uu = np.mgrid[0 : height // 2, 0 : width // 2]
        az, el = equirect_to_bearing(uu.ravel(), vv.ravel(), width // 2, height // 2)
        self._rays_bg = bearing_to_vector(az, el).astype(np.float32)
        # Sensor noise: one bank drawn once, read at a random offset per frame (a fresh
        # Gaussian field per frame costs more than the rest of the frame).
        self._noise = np.empty((height + NOISE_PAD_PX, width + NOISE_PAD_PX, 3), np.int16)
        cv2.setRNGSeed(seed)
        cv2.randn(self._noise, 0.0, NOISE_SIGMA_GRAY)  # type: ignore[call-overload]
        self._build_atlas(np.random.default_rng(seed + 7_919))
        code = getattr(cv2.aruco, dictionary)
        aruco_dict = cv2.aruco.getPredefinedDictionary(code)
        self._cells = aruco_dict.markerSize + 2  # bits + the black border
        self._master: dict[int, list[np.ndarray]] = {}
        for m in self.markers:
            if m.id not in self._master:
                inner = cv2.aruco.generateImageMarker(
                    aruco_dict, m.id, self._cells * MASTER_PX_PER_CELL
                )
                quiet = MASTER_PX_PER_CELL  # one white cell all round
                full = cv2.copyMakeBorder(
                    inner, quiet, quiet, quiet, quiet, cv2.BORDER_CONSTANT, value=255
                )
                mips = [full]
                # exact halvings (even sizes): a level's edges stay where the code's are
                while mips[-1].shape[0] % 2 == 0 and mips[-1].shape[0] >= 16:
                    half = mips[-1].shape[0] // 2
                    mips.append(cv2.resize(mips[-1], (half, half), interpolation=cv2.INTER_AREA))
                self._master[m.id] = mips

    @classmethod
    def from_map(cls, marker_map: MarkerMap, **kwargs: int) -> EquirectRenderer:
        """Renderer of a map's room (the map must have a [room] table)."""
        if marker_map.room is None:
            raise ValueError(f"marker map {marker_map.source} has no [room]; the renderer needs it")
        return cls(marker_map.room, marker_map.dictionary, marker_map.markers, **kwargs)

    # --- the room ------------------------------------------------------------------------
    def _build_atlas(self, rng: np.random.Generator) -> None:
        r, k = self.room, TEXTURE_PX_PER_M
        wall_len = max(r.size_x_m, r.size_y_m)
        # faces: 0 x=0, 1 x=Lx, 2 y=0, 3 y=Ly (walls, s along the wall), 4 floor, 5 ceiling
        normals = [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)]
        bases = [(178, 182, 186), (170, 176, 186), (186, 184, 176), (176, 186, 180)]
        tiles = []
        for f in range(4):
            length = r.size_y_m if f < 2 else r.size_x_m
            tiles.append(_wall_texture(length, r.height_m, bases[f], rng, k))
        floor = _wall_texture(r.size_x_m, r.size_y_m, (92, 96, 100), rng, k, panels_m=1.0)
        ceiling = _wall_texture(r.size_x_m, r.size_y_m, (222, 222, 218), rng, k, panels_m=2.0)
        tiles += [floor, ceiling]
        width = round(wall_len * k) + 2
        self._atlas_ox = np.zeros(6, np.float32)
        self._atlas_oy = np.zeros(6, np.float32)
        self._atlas_h = np.zeros(6, np.float32)
        rows = []
        y0 = 0
        for f, tile in enumerate(tiles):
            shaded = np.clip(tile.astype(np.float32) * _shade(np.array(normals[f], float)), 0, 255)
            pad = np.zeros((tile.shape[0] + 2, width, 3), np.uint8)
            pad[1:-1, 1 : 1 + tile.shape[1]] = shaded.astype(np.uint8)
            pad[0], pad[-1] = pad[1], pad[-2]  # replicate so bilinear taps stay on the face
            self._atlas_ox[f], self._atlas_oy[f] = 1.0, y0 + 1.0
            self._atlas_h[f] = tile.shape[0]
            rows.append(pad)
            y0 += pad.shape[0]
        self._atlas = np.concatenate(rows, axis=0)
        self._face_top = np.array([r.height_m] * 4 + [r.size_y_m] * 2, np.float32)

    # --- projection helpers --------------------------------------------------------------
    def _bbox(
        self, pts_w: FloatArray, pos: FloatArray, r_wc: FloatArray
    ) -> tuple[int, int, np.ndarray] | None:
        """Rows r0:r1 and wrapped column indices covering world points' projections."""
        d = (pts_w - pos) @ r_wc
        az, el = vector_to_bearing(d)
        u, v = bearing_to_equirect(az, el, self.width, self.height)
        ref = u[0]
        u = ref + ((u - ref + self.width / 2) % self.width) - self.width / 2  # unwrap the seam
        if u.max() - u.min() > self.width / 2:
            return None  # spans more than half the sphere: too close, let the caller go wide
        r0 = max(0, math.floor(v.min()) - BBOX_MARGIN_PX)
        r1 = min(self.height, math.ceil(v.max()) + BBOX_MARGIN_PX + 1)
        c0 = math.floor(u.min()) - BBOX_MARGIN_PX
        c1 = math.ceil(u.max()) + BBOX_MARGIN_PX + 1
        if r1 <= r0:
            return None
        return r0, r1, np.arange(c0, c1) % self.width

    def _region_rays(self, r0: int, r1: int, cols: np.ndarray, r_wc: FloatArray) -> np.ndarray:
        rays = self._rays_c.reshape(self.height, self.width, 3)[r0:r1][:, cols]
        return rays.astype(np.float64) @ r_wc.T

    # --- rendering -----------------------------------------------------------------------
    def render(
        self,
        x: float,
        y: float,
        z: float,
        roll: float = 0.0,
        pitch: float = 0.0,
        yaw: float = 0.0,
        *,
        clutter: Iterable[Pillar] = (),
        rng: np.random.Generator | None = None,
        randomize: bool = True,
    ) -> np.ndarray:
        """One BGR uint8 frame (height, width, 3) from the camera at (x, y, z) m, (roll,
        pitch, yaw) rad. ``randomize`` varies gain, blur and noise (from ``rng`` or the
        renderer's own seeded generator)."""
        r = self.room
        if not (0 < x < r.size_x_m and 0 < y < r.size_y_m and 0 < z < r.height_m):
            raise ValueError(f"camera ({x:.3f}, {y:.3f}, {z:.3f}) m is outside the room")
        rng = self._rng if rng is None else rng
        pos = np.array([x, y, z], float)
        r_wc = rpy_to_matrix(roll, pitch, yaw)
        img = self._background(pos, r_wc)
        # The room is a convex box: only clutter can hide a wall marker or another pillar.
        clutter = list(clutter)
        depth = np.full((self.height, self.width), np.inf, np.float32) if clutter else None
        for pillar in clutter:
            assert depth is not None
            self._draw_pillar(img, depth, pillar, pos, r_wc)
        for m in self.markers:
            self._draw_marker(img, depth, m, pos, r_wc)
        if not randomize:
            return img
        gains = float(rng.uniform(0.85, 1.1)) * rng.uniform(0.96, 1.04, size=3)  # white balance
        lut = np.clip(np.arange(256.0)[:, None] * gains[None, :], 0, 255).astype(np.uint8)
        img = cv2.LUT(img, lut[None])
        img = np.asarray(cv2.GaussianBlur(img, (0, 0), float(rng.uniform(0.4, 0.8))))
        dy, dx = rng.integers(0, NOISE_PAD_PX, size=2)
        noise = self._noise[dy : dy + self.height, dx : dx + self.width]
        return np.asarray(cv2.add(img, noise, dtype=cv2.CV_8U))

    def _background(self, pos: FloatArray, r_wc: FloatArray) -> np.ndarray:
        """Walls, floor and ceiling (uint8 BGR, full size), ray-cast at half resolution.

        The room's surfaces carry only smooth texture, so half the samples and a bilinear
        upscale cost a quarter of the time and lose nothing a detector looks at; markers
        and clutter are drawn afterwards at full resolution.
        """
        r = self.room
        d = self._rays_bg @ r_wc.T.astype(np.float32)  # world directions, (N, 3) float32
        p32 = pos.astype(np.float32)
        hi = np.array([r.size_x_m, r.size_y_m, r.height_m], np.float32)
        with np.errstate(divide="ignore", invalid="ignore"):
            t_axis = np.where(d > 0, hi - p32, -p32) / d  # distance to the wall ahead, per axis
        t_axis[~np.isfinite(t_axis)] = np.inf
        axis = np.argmin(t_axis, axis=1)
        rows = np.arange(len(d))
        t = t_axis[rows, axis]
        positive = d[rows, axis] > 0
        face = 2 * axis + positive  # 0/1 x walls, 2/3 y walls, 4/5 floor/ceiling
        hx, hy, hz = (p32[i] + d[:, i] * t for i in range(3))
        s = np.where(axis == 0, hy, hx)
        tt = np.where(axis == 2, hy, hz)
        k = np.float32(TEXTURE_PX_PER_M)
        map_x = self._atlas_ox[face] + s * k - 0.5
        map_y = self._atlas_oy[face] + np.clip(
            (self._face_top[face] - tt) * k - 0.5, 0.0, self._atlas_h[face] - 1.0
        )
        h2, w2 = self.height // 2, self.width // 2
        small = cv2.remap(
            self._atlas,
            map_x.reshape(h2, w2),
            map_y.reshape(h2, w2),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
        # resize's half-pixel alignment matches the half-resolution ray grid exactly
        return np.asarray(
            cv2.resize(small, (self.width, self.height), interpolation=cv2.INTER_LINEAR)
        )

    def _draw_marker(
        self,
        img: np.ndarray,
        depth: np.ndarray | None,
        m: Marker,
        pos: FloatArray,
        r_wc: FloatArray,
    ) -> None:
        to_cam = pos - m.center
        if float(to_cam @ m.normal) <= 1e-6:
            return  # seen from behind (or edge on): the wall hides it
        total = m.size_m * (self._cells + 2) / self._cells  # with the white quiet zone
        h = total / 2.0
        right, up = m.right, m.up
        quad = np.array(
            [
                m.center - right * h + up * h,
                m.center + right * h + up * h,
                m.center + right * h - up * h,
                m.center - right * h - up * h,
            ]
        )
        s = np.linspace(0.0, 1.0, MARKER_EDGE_SAMPLES)[:, None]
        edges = np.concatenate([quad[i] + s * (quad[(i + 1) % 4] - quad[i]) for i in range(4)])
        box = self._bbox(edges, pos, r_wc)
        if box is None:
            return
        r0, r1, cols = box
        d = self._region_rays(r0, r1, cols, r_wc)
        denom = d @ m.normal
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((m.center - pos) @ m.normal) / denom
        q = pos + d * t[..., None] - m.center
        a = (q @ right) / total + 0.5
        b = 0.5 - (q @ up) / total
        mask = (denom < 0) & (t > 0) & (a >= 0) & (a <= 1) & (b >= 0) & (b <= 1)
        if depth is not None:
            mask &= t <= depth[r0:r1][:, cols]  # clutter in front hides it
        if not mask.any():
            return
        # Pre-filter the code to its projected size (anisotropic: width and height apart).
        uq = np.stack(
            bearing_to_equirect(*vector_to_bearing((quad - pos) @ r_wc), self.width, self.height),
            axis=1,
        )
        du = uq[[1, 2]] - uq[[0, 3]]
        du[:, 0] = (du[:, 0] + self.width / 2) % self.width - self.width / 2
        dv = uq[[3, 2]] - uq[[0, 1]]
        dv[:, 0] = (dv[:, 0] + self.width / 2) % self.width - self.width / 2
        top = self._master[m.id][0].shape[0]
        nx = int(np.clip(np.ceil(np.linalg.norm(du, axis=1).max()), 4, top))
        ny = int(np.clip(np.ceil(np.linalg.norm(dv, axis=1).max()), 4, top))
        mips = self._master[m.id]
        level = mips[0]
        for smaller in mips[1:]:  # the smallest pre-filtered level still twice the target
            if smaller.shape[0] < 2 * max(nx, ny):
                break
            level = smaller
        tex = cv2.resize(level, (nx, ny), interpolation=cv2.INTER_AREA)
        mx = (a * nx - 0.5).astype(np.float32)
        my = (b * ny - 0.5).astype(np.float32)
        sample = cv2.remap(tex, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        light = _shade(m.normal) * 0.97  # matte paper, a touch darker than white paint
        region = img[r0:r1][:, cols]
        region[mask] = np.clip(sample[mask] * light + 0.5, 0, 255).astype(np.uint8)[:, None]
        img[r0:r1, cols] = region

    def _draw_pillar(
        self, img: np.ndarray, depth: np.ndarray, p: Pillar, pos: FloatArray, r_wc: FloatArray
    ) -> None:
        ang = np.linspace(0, 2 * math.pi, 24, endpoint=False)
        ring = np.stack([p.x + p.radius_m * np.cos(ang), p.y + p.radius_m * np.sin(ang)], 1)
        pts = np.concatenate([np.c_[ring, np.zeros(24)], np.c_[ring, np.full(24, p.height_m)]])
        too_close = math.hypot(pos[0] - p.x, pos[1] - p.y) < 2.0 * p.radius_m
        box = None if too_close else self._bbox(pts, pos, r_wc)
        if box is None:
            r0, r1, cols = 0, self.height, np.arange(self.width)
        else:
            r0, r1, cols = box
        d = self._region_rays(r0, r1, cols, r_wc)
        ox, oy = pos[0] - p.x, pos[1] - p.y
        a = d[..., 0] ** 2 + d[..., 1] ** 2
        b = 2 * (ox * d[..., 0] + oy * d[..., 1])
        c = ox * ox + oy * oy - p.radius_m**2
        disc = b * b - 4 * a * c
        with np.errstate(invalid="ignore", divide="ignore"):
            t = (-b - np.sqrt(disc)) / (2 * a)
        zt = pos[2] + t * d[..., 2]
        region_depth = depth[r0:r1][:, cols]
        mask = (disc > 0) & (t > 0) & (zt >= 0) & (zt <= p.height_m) & (t < region_depth)
        nx = (ox + t * d[..., 0]) / p.radius_m
        ny = (oy + t * d[..., 1]) / p.radius_m
        shade = 0.55 + 0.45 * np.abs(nx * LIGHT_DIR[0] + ny * LIGHT_DIR[1])
        if pos[2] > p.height_m:  # the top cap, seen from above
            with np.errstate(invalid="ignore", divide="ignore"):
                tc = (p.height_m - pos[2]) / d[..., 2]
            cap_x, cap_y = ox + tc * d[..., 0], oy + tc * d[..., 1]
            cap = (tc > 0) & (cap_x**2 + cap_y**2 <= p.radius_m**2) & (tc < region_depth)
            cap &= ~mask | (tc < t)
            t = np.where(cap, tc, t)
            shade = np.where(cap, 0.72 + 0.28 * LIGHT_DIR[2], shade)
            mask |= cap
        if not mask.any():
            return
        region = img[r0:r1][:, cols]
        region[mask] = np.clip(p.gray * shade[mask] + 0.5, 0, 255).astype(np.uint8)[:, None]
        img[r0:r1, cols] = region
        region_depth[mask] = t[mask]
        depth[r0:r1, cols] = region_depth
