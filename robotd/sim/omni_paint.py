"""Per-frame painting for the omni renderer: occluding cylinders in polar space, photometry.

The renderer first draws the floor (and walls) into a *polar* image: row j is the image
ring at radius ``j + 0.5`` px from the mirror centre, column k the image direction
``a_k = k * 2π / n_phi``. A ray's ground distance depends on its row only, its field
direction on its column only, so an upright object is a block of columns (its angular
width) and, in each column, a run of rows beyond the distance where the ray meets it. A
cylinder taller than the camera hides everything radially behind it; a shorter one hides a
band, then shows its top. Painting the farthest object first lets nearer ones win.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from robotd.angles import wrap_angle

Colour = tuple[int, int, int]  # BGR, 0-255
Uint8Array = npt.NDArray[np.uint8]
FloatArray = npt.NDArray[np.float64]

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class Cylinder:
    """An upright cylinder standing on the floor, frame F (metres).

    ``band``: (z_low, z_high, colour) — part of the side painted in another colour (a
    robot's team marker, a person's shoes); heights in metres above the floor.
    """

    x: float
    y: float
    radius: float
    height: float
    side: Colour
    top: Colour
    band: tuple[float, float, Colour] | None = None


def paint_cylinders(
    polar: Uint8Array,
    row0: int,
    ground_m: FloatArray,
    col_angle0: float,
    x: float,
    y: float,
    camera_height_m: float,
    cylinders: Sequence[Cylinder],
) -> None:
    """Paint ``cylinders`` into the polar image, nearest last, in place.

    Args:
        polar: (rows, n_phi + 1, 3) uint8; columns 0..n_phi-1 are painted (the caller
            copies column 0 into the wrap column afterwards).
        row0: first floor row of ``polar``; rows ``row0 .. row0 + len(ground_m)`` are floor.
        ground_m: ground distance (m) of each floor row, increasing.
        col_angle0: field direction (rad, CCW from +x_f) of column 0.
        x, y: the camera's position in frame F (m).
        camera_height_m: height of the mirror's viewpoint above the floor.
    """
    n_phi = polar.shape[1] - 1
    dcol = TWO_PI / n_phi
    h_c = camera_height_m
    order = sorted(cylinders, key=lambda c: -math.hypot(c.x - x, c.y - y))
    for cyl in order:
        dx, dy = cyl.x - x, cyl.y - y
        dist = math.hypot(dx, dy)
        if dist <= cyl.radius + 1e-3:
            continue  # the camera is inside it: nothing sensible to draw
        bearing = math.atan2(dy, dx)
        half = math.asin(min(cyl.radius / dist, 1.0))
        k0 = math.ceil((bearing - half - col_angle0) / dcol)
        k1 = math.floor((bearing + half - col_angle0) / dcol)
        if k1 < k0:
            continue  # narrower than one column
        k0, k1 = k0 % n_phi, k0 % n_phi + (k1 - k0)
        ks = np.arange(k0, k1 + 1)
        delta = wrap_angle(col_angle0 + ks * dcol - bearing)
        cos_d = dist * np.cos(delta)
        chord = np.sqrt(np.maximum(cyl.radius**2 - (dist * np.sin(delta)) ** 2, 0.0))
        s_in = cos_d - chord
        if cyl.height >= h_c:
            j_hi = ground_m.size
            s_lim = None
        else:
            s_lim = (cos_d + chord) * (h_c / (h_c - cyl.height))
            j_hi = int(np.searchsorted(ground_m, float(s_lim.max())))
        j_lo = int(np.searchsorted(ground_m, float(s_in.min())))
        if j_hi <= j_lo:
            continue
        d = ground_m[j_lo:j_hi, None]
        hit = d > s_in[None, :]
        if s_lim is not None:
            hit &= d < s_lim[None, :]
        shade = 0.55 + 0.45 * np.cos(np.clip(delta / max(half, 1e-6), -1.0, 1.0) * (math.pi / 2))
        # Colours depend on the column (shading) and, for the band and the top, on the
        # row too: paint the side everywhere it is hit, then the band and top over it.
        layers = [
            ((np.asarray(cyl.side, np.float64)[None, :] * shade[:, None]).astype(np.uint8), hit)
        ]
        if cyl.band is not None or s_lim is not None:
            z = h_c * (1.0 - s_in[None, :] / d)  # height where the ray meets the side
            if cyl.band is not None:
                z_lo, z_hi, band_colour = cyl.band
                band = (np.asarray(band_colour, np.float64)[None, :] * shade[:, None]).astype(
                    np.uint8
                )
                layers.append((band, hit & (z >= z_lo) & (z < z_hi)))
            if s_lim is not None:
                top = np.broadcast_to(np.asarray(cyl.top, np.uint8), (ks.size, 3))
                layers.append((top, hit & (z >= cyl.height)))
        rows = slice(row0 + j_lo, row0 + j_hi)
        # Columns past the seam wrap to the start of the polar image.
        split = min(k1 + 1, n_phi) - k0
        for colour, mask in layers:
            np.copyto(
                polar[rows, k0 : k0 + split], colour[None, :split], where=mask[:, :split, None]
            )
            if split < ks.size:
                rest = ks.size - split
                np.copyto(polar[rows, :rest], colour[None, split:], where=mask[:, split:, None])


@dataclass(frozen=True)
class Lighting:
    """Fixed photometry for a frame (instead of random): exposure, white balance, optics, noise.

    ``blur_sigma`` in px (0: sharp); ``noise_level`` indexes the renderer's noise tiles
    (-1: no noise). The defaults are a well-exposed, neutral camera with mild noise.
    """

    gain: float = 1.0
    gamma: float = 1.0
    white_balance: tuple[float, float, float] = (1.0, 1.0, 1.0)
    black: float = 0.0
    blur_sigma: float = 0.6
    noise_level: int = 0


def lighting_lut(
    gain: float, gamma: float, white_balance: Sequence[float], black: float
) -> Uint8Array:
    """A (256, 1, 3) lookup table: exposure ``gain``, ``gamma``, per-channel BGR gains, black level.

    out = clip(255 * (wb_c * gain * (in / 255)) ** gamma + black).
    """
    level = np.arange(256, dtype=np.float64) / 255.0
    lut = np.empty((256, 1, 3), dtype=np.uint8)
    for ch in range(3):
        v = np.clip(level * gain * float(white_balance[ch]), 0.0, 1.0) ** gamma * 255.0 + black
        lut[:, 0, ch] = np.clip(np.rint(v), 0, 255).astype(np.uint8)
    return lut


class NoiseBank:
    """Pre-drawn Gaussian sensor noise, cropped at a random offset each frame.

    Drawing 700k normal samples per frame would cost more than the whole render; a few
    tiles, each somewhat larger than the frame and cropped at a random place, look the
    same to a network and cost one saturating add and one subtract. Noise is kept as
    separate positive and negative uint8 parts so OpenCV's saturating arithmetic applies it.
    """

    MARGIN_PX = 48  # random crop range: shifts the pattern between frames

    def __init__(self, height: int, width: int, sigmas: Sequence[float], seed: int) -> None:
        rng = np.random.default_rng([seed, 0x0153])
        shape = (height + self.MARGIN_PX, width + self.MARGIN_PX, 3)
        self.height, self.width = height, width
        self.sigmas = tuple(float(s) for s in sigmas)
        self._tiles: list[tuple[Uint8Array, Uint8Array]] = []
        for sigma in self.sigmas:
            n = np.rint(rng.standard_normal(shape, dtype=np.float32) * sigma)
            pos = np.clip(n, 0, 255).astype(np.uint8)
            neg = np.clip(-n, 0, 255).astype(np.uint8)
            self._tiles.append((pos, neg))

    def apply(self, frame: Uint8Array, level: int, rng: np.random.Generator) -> None:
        """Add noise tile ``level`` (index into ``sigmas``) to ``frame`` in place."""
        pos, neg = self._tiles[level]
        oy, ox = (int(v) for v in rng.integers(0, self.MARGIN_PX + 1, size=2))
        sl = (slice(oy, oy + self.height), slice(ox, ox + self.width))
        cv2.add(frame, pos[sl], dst=frame)
        cv2.subtract(frame, neg[sl], dst=frame)
