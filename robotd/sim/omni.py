"""The omni-vision renderer: the upward camera under the cone mirror, the paper's Io.

Image convention (defined here; the line mark, the compass and the CNN rely on it, and
tests/unit/test_sim_omni.py checks it): a ground point at robot-frame
offset (x_r right, y_r forward) appears at image direction u = +x_r, v = -y_r from the
mirror centre (robot forward = image up), at radius ``ground_to_radius(hypot(x_r, y_r))``.
So a field direction φ (CCW from +x_f) appears at image angle atan2(-dv, du) = φ - θ + 90°.

How a frame is made (vectorised, no per-pixel Python):

1. once: the polar grid — row j is the image ring at radius j + 0.5 px, column k the
   image direction a_k = 2πk/n_phi; each floor row has its ground distance (the mirror
   calibration) and a mip level matched to its ground footprint (anti-aliasing);
2. per frame: field coordinates of every polar sample are an outer product of the rows'
   distances and the columns' (rotated) directions; ``cv2.remap`` samples the top-down
   floor texture there, then the walls, then upright things (robots, people, goal posts,
   the ball) hide what is radially behind them;
3. a fixed ``cv2.remap`` turns the polar image into the 640x360 frame around the (jittered)
   mirror centre; then exposure, white balance and gamma (one LUT), blur and sensor noise.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import cv2
import numpy as np
import numpy.typing as npt

from robotd.config.schema import Config
from robotd.field import field_preset
from robotd.sim.omni_paint import (
    Cylinder,
    Lighting,
    NoiseBank,
    Uint8Array,
    lighting_lut,
    paint_cylinders,
)
from robotd.sim.omni_scene import (
    MIP_LEVELS,
    WALL_RES_S_M,
    WALL_RES_Z_M,
    SceneVariant,
    build_variant,
)
from robotd.vision.mirror import MirrorCalibration

FloatArray = npt.NDArray[np.float64]

RIM_PX = 3  # the mirror's holder, seen as a dark ring just outside the mirror image
NOISE_SIGMAS = (1.5, 3.0, 4.5, 6.0)  # grey levels; capped by sim.noise_sigma_max
BALL_RADIUS_M = 0.11  # a size-5 football (KRSBI, MSL)
BALL_COLOUR = (0, 110, 240)  # orange, BGR
ROBOT_COLOURS = ((32, 32, 32), (20, 20, 24), (48, 46, 44))  # black covers (MSL rule)
TEAM_COLOURS = ((255, 255, 0), (255, 0, 255))  # cyan, magenta markers
TEAM_BAND_M = (0.35, 0.5)
TROUSERS = ((70, 40, 20), (25, 25, 25), (100, 140, 160), (110, 110, 110), (40, 60, 120))


class OmniRenderer:
    """Renders the omni camera's frame Io for a robot pose; see the module docstring.

    Args:
        cfg: the configuration (camera size, ``[omni]`` optics, ``[sim]`` world, field).
        seed: seeds the scene variants, the noise bank and the default ``rng``.

    Thread safety: one renderer per thread (render reuses internal buffers).
    """

    def __init__(self, cfg: Config, seed: int = 0) -> None:
        self.cfg = cfg
        self.calib = MirrorCalibration.from_config(cfg.omni)
        self.field = field_preset(cfg.field.preset)
        self.width, self.height = cfg.camera.width, cfg.camera.height
        self.seed = int(seed)
        self._rng = np.random.default_rng(self.seed)
        self._h_c = cfg.sim.camera_height_m
        res = cfg.sim.texture_res_m

        r_mirror = self.calib.mirror_radius_px
        self.n_phi = math.ceil(2 * math.pi * r_mirror / 64.0) * 64
        self._a = np.arange(self.n_phi + 1) * (2 * math.pi / self.n_phi)  # + wrap column
        self.n_rows = math.ceil(r_mirror) + RIM_PX + 1
        self._floor0 = max(0, math.ceil(self.calib.robot_mask_radius_px - 0.5))
        self._floor1 = max(self._floor0, math.floor(r_mirror - 0.5) + 1)
        r_rows = np.arange(self._floor0, self._floor1) + 0.5
        self._ground = self.calib.radius_to_ground(r_rows)
        # Mip level per floor row: the texel that best matches the pixel's ground footprint
        # (geometric mean of its radial and tangential extent).
        radial = self.calib.radius_to_ground(r_rows + 0.5) - self.calib.radius_to_ground(
            r_rows - 0.5
        )
        footprint = np.sqrt(np.maximum(radial, 1e-6) * self._ground / r_rows)
        level = np.clip(np.rint(np.log2(np.maximum(footprint, res) / res)), 0, MIP_LEVELS - 1)
        # Per band of rows with one mip level k: the samples' offsets from the camera in
        # level-k texels, as P = d cos a and Q = d sin a; a frame rotates them by θ - 90°
        # with two cv2.addWeighted passes (X = P cos c - Q sin c, Y = P sin c + Q cos c).
        self._bands: list[
            tuple[int, int, int, npt.NDArray[np.float32], npt.NDArray[np.float32]]
        ] = []
        cos_a, sin_a = np.cos(self._a)[None, :], np.sin(self._a)[None, :]
        j = 0
        while j < level.size:
            k = int(level[j])
            j1 = j
            while j1 < level.size and level[j1] == k:
                j1 += 1
            scaled = (self._ground[j:j1] / (res * 2**k))[:, None]
            p_k = (scaled * cos_a).astype(np.float32)
            q_k = (scaled * sin_a).astype(np.float32)
            self._bands.append((self._floor0 + j, self._floor0 + j1, k, p_k, q_k))
            j = j1
        self._wall_k = (self._h_c / WALL_RES_Z_M / self._ground).astype(np.float32)[:, None]
        self._polar = np.zeros((self.n_rows, self.n_phi + 1, 3), dtype=np.uint8)
        self._mx = np.empty((self.n_rows, self.n_phi + 1), dtype=np.float32)
        self._my = np.empty_like(self._mx)
        self._build_cartesian_map()
        self._blur_cols = slice(0, self.width)
        sigmas = [s for s in NOISE_SIGMAS if s <= cfg.sim.noise_sigma_max] or [
            cfg.sim.noise_sigma_max
        ]
        self._noise = NoiseBank(self.height, self.width, sigmas, self.seed)
        self._variants: dict[int, SceneVariant] = {}

    # --- set-up -----------------------------------------------------------------------

    def _build_cartesian_map(self) -> None:
        """Polar -> frame lookup on a square patch around the mirror centre."""
        ox, oy = self.cfg.omni.center_offset_px
        self.center = ((self.width - 1) / 2.0 + ox, (self.height - 1) / 2.0 + oy)
        half = math.ceil(self.calib.mirror_radius_px) + RIM_PX + 1
        self._half = half
        self._patch_u0 = math.floor(self.center[0]) - half
        self._patch_v0 = math.floor(self.center[1]) - half
        idx = np.arange(2 * half + 1, dtype=np.float64)
        du = (self._patch_u0 + idx - self.center[0])[None, :]
        dv = (self._patch_v0 + idx - self.center[1])[:, None]
        r = np.hypot(du, dv)
        a = np.mod(np.arctan2(-dv, du), 2 * math.pi)
        mx = a / (2 * math.pi / self.n_phi)
        my = np.maximum(r - 0.5, 0.0)
        outside = r > self.calib.mirror_radius_px + RIM_PX
        mx[outside] = -10.0  # BORDER_TRANSPARENT keeps the background there
        my[outside] = -10.0
        # Fixed-point maps: remap's fastest form (1/32 px, ample for a fixed lookup).
        self._cart_map1, self._cart_map2 = cv2.convertMaps(
            mx.astype(np.float32), my.astype(np.float32), cv2.CV_16SC2
        )

    def variant(self, index: int) -> SceneVariant:
        """Scene variant ``index`` (0 = the plain reference scene), drawn on first use."""
        if index not in self._variants:
            rng = None if index == 0 else np.random.default_rng([self.seed, 0x5CE, index])
            self._variants[index] = build_variant(
                self.field,
                rng=rng,
                res_m=self.cfg.sim.texture_res_m,
                camera_height_m=self._h_c,
                frame_hw=(self.height, self.width),
                body_rows=self._floor0,
                polar_cols=self.n_phi + 1,
            )
        return self._variants[index]

    # --- per frame --------------------------------------------------------------------

    def render(
        self,
        x: float,
        y: float,
        theta: float,
        *,
        obstacles: Iterable[tuple[float, float, float]] = (),
        ball: tuple[float, float] | None = None,
        rng: np.random.Generator | None = None,
        randomize: bool = True,
        variant: int | None = None,
        lighting: Lighting | None = None,
    ) -> Uint8Array:
        """The omni frame (uint8 BGR, height x width x 3) for the robot at (x, y) m, heading θ rad.

        ``obstacles``: other robots as (x, y, radius_m); ``ball``: (x, y) m or None.
        ``randomize``: draw a scene variant, people, lighting, blur, noise and centre
        jitter from ``rng`` (default: the renderer's own, seeded by ``seed``); False gives
        the plain, noise-free reference frame (only the given obstacles and ball).
        ``variant``: use this scene variant (0 = plain) instead of a random one;
        ``lighting``: use this photometry instead of a random one (a simulated run keeps
        one scene and a slowly drifting light, robotd.sim.world).
        """
        rng = self._rng if rng is None else rng
        n_var = self.cfg.sim.scene_variants
        if variant is None:
            variant = int(rng.integers(1, n_var + 1)) if randomize else 0
        elif not 0 <= variant <= n_var:
            raise ValueError(f"scene variant {variant} is outside 0..{n_var} (sim.scene_variants)")
        scene = self.variant(variant)
        x, y, theta = float(x), float(y), float(theta)
        polar = self._polar
        col0 = theta - math.pi / 2  # field direction of image direction a = 0 (image right)
        phi: FloatArray = np.add(self._a, col0, dtype=np.float64)
        c0, s0 = math.cos(col0), math.sin(col0)
        ox0, oy0 = scene.origin
        for j0, j1, k, p_k, q_k in self._bands:
            scale = 1.0 / (scene.res_m * 2**k)
            off = 0.5 / 2**k - 0.5  # texel centres of a pyrDown level
            mx, my = self._mx[j0:j1], self._my[j0:j1]
            cv2.addWeighted(p_k, c0, q_k, -s0, (x - ox0) * scale + off, dst=mx)
            cv2.addWeighted(p_k, s0, q_k, c0, (y - oy0) * scale + off, dst=my)
            cv2.remap(
                scene.floor[k], mx, my, cv2.INTER_LINEAR, dst=polar[j0:j1],
                borderMode=cv2.BORDER_REPLICATE,
            )  # fmt: skip
        self._paint_walls(scene, x, y, phi)
        cylinders = list(scene.props)
        cylinders += self._robots(obstacles, rng, randomize)
        if ball is not None:
            bx, by = ball
            cylinders.append(
                Cylinder(
                    float(bx),
                    float(by),
                    BALL_RADIUS_M,
                    2 * BALL_RADIUS_M,
                    BALL_COLOUR,
                    (40, 150, 255),
                )
            )
        if randomize:
            cylinders += self._people(scene, rng)
        paint_cylinders(polar, self._floor0, self._ground, col0, x, y, self._h_c, cylinders)
        polar[: self._floor0] = scene.body
        polar[self._floor1 :] = scene.rim
        polar[:, self.n_phi] = polar[:, 0]

        frame = scene.background.copy()
        jitter = self.cfg.sim.misalign_max_px if randomize else 0.0
        jx, jy = (int(v) for v in np.rint(rng.uniform(-jitter, jitter, 2))) if jitter else (0, 0)
        self._to_frame(frame, jx, jy)
        if lighting is not None:
            self._apply_lighting(frame, lighting, rng)
        elif randomize:
            self._photometry(frame, rng)
        return frame

    def _paint_walls(self, scene: SceneVariant, x: float, y: float, phi: FloatArray) -> None:
        wx0, wy0, wx1, wy1 = scene.walls
        c, s = np.cos(phi), np.sin(phi)
        with np.errstate(divide="ignore"):
            tx = np.where(c > 1e-12, (wx1 - x) / c, np.where(c < -1e-12, (wx0 - x) / c, np.inf))
            ty = np.where(s > 1e-12, (wy1 - y) / s, np.where(s < -1e-12, (wy0 - y) / s, np.inf))
        dist = np.maximum(np.minimum(tx, ty), 1e-3)
        hx, hy = x + dist * c, y + dist * s
        lx, ly = wx1 - wx0, wy1 - wy0
        on_x = tx < ty  # the ray ends on a wall of constant x
        perim = np.where(
            on_x,
            np.where(c > 0, lx + (hy - wy0), 2 * lx + ly + (wy1 - hy)),
            np.where(s > 0, lx + ly + (wx1 - hx), hx - wx0),
        )
        j_lo = int(np.searchsorted(self._ground, float(dist.min())))
        if j_lo >= self._ground.size:
            return
        rows = slice(self._floor0 + j_lo, self._floor1)
        # Wall texture row of the ray's height where it meets the wall; rays that reach the
        # floor first get a negative row, which BORDER_TRANSPARENT leaves untouched.
        map_s, map_z = self._mx[rows], self._my[rows]
        map_s[:] = (perim / WALL_RES_S_M).astype(np.float32)[None, :]
        np.multiply(self._wall_k[j_lo:], dist.astype(np.float32)[None, :], out=map_z)
        np.subtract(np.float32(self._h_c / WALL_RES_Z_M), map_z, out=map_z)
        cv2.remap(
            scene.wall_tex, map_s, map_z, cv2.INTER_LINEAR, dst=self._polar[rows],
            borderMode=cv2.BORDER_TRANSPARENT,
        )  # fmt: skip

    def _robots(
        self,
        obstacles: Iterable[tuple[float, float, float]],
        rng: np.random.Generator,
        randomize: bool,
    ) -> list[Cylinder]:
        out = []
        for i, (ox, oy, radius) in enumerate(obstacles):
            if randomize:
                body = ROBOT_COLOURS[int(rng.integers(len(ROBOT_COLOURS)))]
                team = TEAM_COLOURS[int(rng.integers(len(TEAM_COLOURS)))]
            else:
                body, team = ROBOT_COLOURS[0], TEAM_COLOURS[i % 2]
            out.append(
                Cylinder(
                    float(ox), float(oy), float(radius), self.cfg.sim.robot_height_m, body,
                    (60, 60, 60), band=(*TEAM_BAND_M, team),
                )
            )  # fmt: skip
        return out

    def _people(self, scene: SceneVariant, rng: np.random.Generator) -> list[Cylinder]:
        """People standing around the field; the camera sees their legs (below its height)."""
        out = []
        cx0, cy0, cx1, cy1 = self.field.carpet
        wx0, wy0, wx1, wy1 = scene.walls
        for _ in range(int(rng.integers(0, self.cfg.sim.people_max + 1))):
            px, py = rng.uniform(wx0 + 0.3, wx1 - 0.3), rng.uniform(wy0 + 0.3, wy1 - 0.3)
            inside = cx0 + 0.3 < px < cx1 - 0.3 and cy0 + 0.3 < py < cy1 - 0.3
            if inside:
                continue  # nobody walks onto the field during a run
            trousers = TROUSERS[int(rng.integers(len(TROUSERS)))]
            shoes = (230, 230, 230) if rng.random() < 0.5 else (30, 30, 30)
            facing = rng.uniform(0, 2 * math.pi)
            for side in (-1, 1):
                lx = px + side * 0.1 * math.cos(facing)
                ly = py + side * 0.1 * math.sin(facing)
                out.append(Cylinder(lx, ly, 0.07, 1.7, trousers, trousers, band=(0.0, 0.09, shoes)))
        return out

    def _to_frame(self, frame: Uint8Array, jx: int, jy: int) -> None:
        """Polar image -> frame around the mirror centre shifted by (jx, jy) whole pixels."""
        size = 2 * self._half + 1
        u0, v0 = self._patch_u0 + jx, self._patch_v0 + jy
        fu0, fv0 = max(u0, 0), max(v0, 0)
        fu1, fv1 = min(u0 + size, self.width), min(v0 + size, self.height)
        if fu1 <= fu0 or fv1 <= fv0:
            return
        self._blur_cols = slice(max(fu0 - 4, 0), min(fu1 + 4, self.width))
        pu, pv = fu0 - u0, fv0 - v0
        mx = self._cart_map1[pv : pv + fv1 - fv0, pu : pu + fu1 - fu0]
        my = self._cart_map2[pv : pv + fv1 - fv0, pu : pu + fu1 - fu0]
        cv2.remap(
            self._polar, mx, my, cv2.INTER_LINEAR, dst=frame[fv0:fv1, fu0:fu1],
            borderMode=cv2.BORDER_TRANSPARENT,
        )  # fmt: skip

    def _photometry(self, frame: Uint8Array, rng: np.random.Generator) -> None:
        """Random exposure, white balance, gamma, blur and noise (see :meth:`_apply_lighting`)."""
        wb = rng.uniform(0.85, 1.15, 3)
        light = Lighting(
            gain=float(rng.uniform(0.65, 1.35)),
            gamma=float(rng.uniform(0.8, 1.25)),
            white_balance=(float(wb[0]), float(wb[1]), float(wb[2])),
            black=float(rng.uniform(0.0, 12.0)),
            blur_sigma=float(rng.uniform(0.4, 1.3)) if rng.random() < 0.7 else 0.0,
            noise_level=int(rng.integers(len(self._noise.sigmas))),
        )
        self._apply_lighting(frame, light, rng)

    def _apply_lighting(self, frame: Uint8Array, light: Lighting, rng: np.random.Generator) -> None:
        """Exposure, white balance and gamma (one LUT); optics blur; sensor noise, in place."""
        lut = lighting_lut(light.gain, light.gamma, light.white_balance, light.black)
        cv2.LUT(frame, lut, dst=frame)
        if light.blur_sigma > 0:
            k = 3 if light.blur_sigma < 0.8 else 5
            # Only around the mirror image: outside it is the dark, smooth tube.
            roi = frame[:, self._blur_cols]
            cv2.GaussianBlur(roi, (k, k), light.blur_sigma, dst=roi)
        if self.cfg.sim.noise_sigma_max > 0 and light.noise_level >= 0:
            self._noise.apply(frame, min(light.noise_level, len(self._noise.sigmas) - 1), rng)
