"""The field-line compass: the robot's heading modulo 90° from the lines under it.

Every straight marking of the field runs along +x_f or +y_f, so the lines the omni camera
sees near the robot give its heading up to a multiple of 90°. The gyro knows the heading
to a degree or two but drifts (bias random walk, ~0.01 °/s after calibration); the lines
do not drift, so the filter takes the candidate nearest its own heading as a heading
measurement (:meth:`robotd.fusion.ekf.PoseEkf.update_heading_mod`). This is not in the
paper (Dikairono et al. 2020 use the gyro alone); it is how field robots usually bound yaw drift.

Method, per frame (robot frame: x_r right, y_r forward, robotd.kinematics):

1. a fixed ``cv2.remap`` warps the floor within ``range_m`` into a top-down grid of
   ``cell_m`` cells through the mirror calibration (image convention of robotd.sim.omni:
   ground offset (x_r, y_r) at image direction u = +x_r, v = -y_r, radius
   ``ground_to_radius(hypot(x_r, y_r))``);
2. whiteness = the smallest of B, G, R: white lines are bright in all three, the green
   carpet, black robots, the orange ball and the team colours are not;
3. the gradient directions of that image, taken modulo 90° (angle x 4) and weighted by
   gradient magnitude, vote in a histogram; both edges of both line families fall on one
   peak, arcs and upright things spread over all bins;
4. the peak is refined by the weighted circular mean of the votes within
   ``window_deg`` of it; its spread and the number of independent votes give the std.

A field direction φ appears in the robot frame at φ - θ + 90°, so a line family at
robot-frame angle ψ means θ ≡ -ψ (mod 90°).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from robotd.angles import wrap_angle
from robotd.config.schema import Config
from robotd.vision.mirror import MirrorCalibration

U8Image = npt.NDArray[np.uint8]
QUARTER = math.pi / 2
HIST_BINS = 180  # 0.5° bins over 90°
# Gradient pixels along one edge are far from independent: Sobel's 3x3 support and the
# remap's interpolation smear one image pixel over several cells. One vote in this many
# counts as an independent sample in the std.
CORRELATED_VOTES = 30.0


@dataclass(frozen=True)
class CompassReading:
    """One frame's answer.

    ``psi_rad``: robot-frame direction of the field's line families, in [-π/4, π/4) (mod
    π/2); ``sigma_rad``: its std; ``aligned``: the share of the gradient weight within
    the peak window (1 = nothing but straight lines); ``votes``: gradient cells used.
    """

    psi_rad: float
    sigma_rad: float
    aligned: float
    votes: int

    def heading_near(self, theta_rad: float) -> float:
        """The heading (rad, (-π, π]) consistent with this reading nearest ``theta_rad``."""
        base = -self.psi_rad
        k = round((theta_rad - base) / QUARTER)
        return wrap_angle(base + k * QUARTER)


class LineCompass:
    """Measures :class:`CompassReading` s on omni frames; see the module docstring.

    Args:
        calib: the mirror calibration the frames were taken with.
        center_px: the mirror centre in the frame (u, v), px.
        range_m: outer ground distance used (the mirror resolves lines well within ~2.5 m).
        min_range_m: inner distance (the robot's own body and the mirror holder).
        cell_m: top-down grid cell.
        window_deg: half-width of the peak window.
        min_aligned: readings with less of the weight in the peak are refused (None).
        min_votes: readings with fewer aligned gradient cells are refused.

    Raises:
        ValueError: a range or cell that makes no grid.
    """

    def __init__(
        self,
        calib: MirrorCalibration,
        center_px: tuple[float, float],
        *,
        range_m: float = 2.5,
        min_range_m: float = 0.35,
        cell_m: float = 0.025,
        window_deg: float = 4.0,
        min_aligned: float = 0.15,
        min_votes: int = 150,
    ) -> None:
        if not (0.0 <= min_range_m < range_m and cell_m > 0.0 and range_m / cell_m <= 1000):
            raise ValueError(
                f"compass grid: need 0 <= min_range_m < range_m and a cell_m giving <= 1000 "
                f"cells per side; got {min_range_m}, {range_m}, {cell_m}"
            )
        self.window_rad = math.radians(window_deg)
        self.min_aligned = float(min_aligned)
        self.min_votes = int(min_votes)
        n = 2 * math.ceil(range_m / cell_m)
        c = (np.arange(n) + 0.5 - n / 2) * cell_m  # cell centres, robot frame
        xr, yr = np.meshgrid(c, c)  # row i <-> y_r = c[i] (increasing), column <-> x_r
        d = np.hypot(xr, yr)
        r_px = calib.ground_to_radius(d)
        with np.errstate(invalid="ignore", divide="ignore"):
            k = np.where(d > 0, r_px / d, 0.0)
        self._map_u = (center_px[0] + k * xr).astype(np.float32)
        self._map_v = (center_px[1] - k * yr).astype(np.float32)
        # Gradients are only trusted one cell inside the ring (Sobel reads its neighbours).
        inner = min_range_m + 1.5 * cell_m
        outer = range_m - 1.5 * cell_m
        self._mask = ((d >= inner) & (d <= outer)).astype(np.float32)
        self.size = n
        self.cell_m = float(cell_m)
        self.cell_centres_m = c  # along x_r (columns) and y_r (rows), robot frame (m)
        # The (height, width) the frames are expected at, when known (from_config).
        self.frame_shape: tuple[int, int] | None = None

    @classmethod
    def from_config(cls, cfg: Config) -> LineCompass:
        """A compass for the camera of ``cfg`` (frame size, ``[omni]`` optics, ``[vision]``)."""
        ox, oy = cfg.omni.center_offset_px
        center = ((cfg.camera.width - 1) / 2.0 + ox, (cfg.camera.height - 1) / 2.0 + oy)
        calib = MirrorCalibration.from_config(cfg.omni)
        compass = cls(calib, center, range_m=cfg.vision.line_compass_range_m)
        compass.frame_shape = (cfg.camera.height, cfg.camera.width)
        return compass

    @property
    def ring_mask(self) -> npt.NDArray[np.float32]:
        """1 where the grid's cells are trusted (between the inner and outer range), else 0."""
        return self._mask

    def whiteness(self, frame_bgr: U8Image) -> npt.NDArray[np.float32]:
        """The top-down whiteness grid (float32, rows along +y_r, columns along +x_r)."""
        top = cv2.remap(
            frame_bgr, self._map_u, self._map_v, cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0),
        )  # fmt: skip
        b, g, r = cv2.split(top)
        return cv2.min(cv2.min(b, g), r).astype(np.float32)

    def measure(self, frame_bgr: U8Image) -> CompassReading | None:
        """The reading for one BGR frame, or None when too few straight lines show."""
        return self.measure_white(self.whiteness(frame_bgr))

    def measure_white(self, white_grid: npt.NDArray[np.float32]) -> CompassReading | None:
        """:meth:`measure` on a frame's :meth:`whiteness` grid (shared with the line fit)."""
        # A light blur and Scharr's kernel: Sobel's 3x3 has ~1° of direction error that
        # depends on the edge's angle to the grid (measured: 0.75° vs 0.24° rms here).
        white = cv2.GaussianBlur(white_grid, (5, 5), 1.0)
        gx = cv2.Scharr(white, cv2.CV_32F, 1, 0)
        gy = cv2.Scharr(white, cv2.CV_32F, 0, 1)
        mag = cv2.magnitude(gx, gy) * self._mask
        sel = mag > 0.25 * float(mag.max()) if mag.size else mag > 0
        if int(sel.sum()) < self.min_votes:
            return None
        w = mag[sel].astype(np.float64)
        # Angle x 4: directions 90° apart (the two line families, both edges) coincide.
        a4 = 4.0 * np.arctan2(gy[sel], gx[sel]).astype(np.float64)
        hist, _ = np.histogram(np.mod(a4, 2 * math.pi), HIST_BINS, (0.0, 2 * math.pi), weights=w)
        smooth = hist + 0.5 * (np.roll(hist, 1) + np.roll(hist, -1))
        peak = (int(np.argmax(smooth)) + 0.5) * 2 * math.pi / HIST_BINS
        dev = np.mod(a4 - peak + math.pi, 2 * math.pi) - math.pi
        near = np.abs(dev) <= 4.0 * self.window_rad
        wn = w[near]
        aligned = float(wn.sum() / w.sum())
        if aligned < self.min_aligned or int(near.sum()) < self.min_votes:
            return None
        mean4 = peak + math.atan2(float(wn @ np.sin(dev[near])), float(wn @ np.cos(dev[near])))
        spread4 = math.sqrt(float(wn @ (dev[near] ** 2)) / float(wn.sum()))
        n_eff = float(wn.sum()) ** 2 / float(wn @ wn) / CORRELATED_VOTES
        sigma = spread4 / 4.0 / math.sqrt(max(n_eff, 1.0))
        psi = math.fmod(mean4 / 4.0 + math.pi / 4, QUARTER)
        if psi < 0:
            psi += QUARTER
        return CompassReading(psi - math.pi / 4, sigma, aligned, int(near.sum()))
