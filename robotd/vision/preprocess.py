"""Image pre-processing of Dikairono et al. 2020, section 3.1: omni frame Io -> field image Ip.

Steps, as the paper gives them:

1. a working region between an inner circle (the robot's own body in the mirror) and an
   outer circle (the mirror's edge);
2. BGR -> HSV, threshold the field green;
3. contours of the green area, their convex hulls; the largest hull is the field mask
   (we close the green mask first so the white field lines, which cut the carpet into
   pieces, do not split it: the paper's "contour areas are combined");
4. crop the centre square (360 x 360 for the 640 x 360 frame) and keep the centre circle
   of diameter 360 -> Ip. Everything outside the field mask or the circle is black.

Image convention: pixel u right, v down, OpenCV BGR. The mirror
centre is the frame centre plus ``center_offset_px`` (a calibration of the real camera).
For a smaller CNN input, Ip is resized (area interpolation) to ``out_px``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from robotd.config import Config
from robotd.errors import ConfigError

U8Image = npt.NDArray[np.uint8]


@dataclass(frozen=True)
class Preprocessed:
    """Result of :meth:`Preprocessor.run`.

    ``image``: Ip resized to ``out_px`` (uint8 BGR, square); ``field_fraction``: share of
    the working ring that the field mask covers (0..1; a low value means the frame shows
    little field, e.g. a covered camera).
    """

    image: U8Image
    field_fraction: float


def _hsv_triplet(name: str, value: list[int]) -> tuple[int, int, int]:
    if len(value) != 3 or not all(0 <= int(v) <= 255 for v in value):
        raise ConfigError(f"vision.{name} = {value!r}: expected three ints 0..255 (H, S, V)")
    return (int(value[0]), int(value[1]), int(value[2]))


class Preprocessor:
    """Io (any size, BGR) -> Ip of side ``ip_px`` around the mirror centre, then ``out_px``.

    Radii are in pixels of the input frame. Raises ValueError for a frame that is not
    uint8 BGR or is smaller than the crop.
    """

    def __init__(
        self,
        *,
        inner_radius_px: float,
        outer_radius_px: float,
        ip_px: int = 360,
        out_px: int = 360,
        green_hsv_min: tuple[int, int, int] = (35, 60, 40),
        green_hsv_max: tuple[int, int, int] = (85, 255, 255),
        close_px: int = 15,
        center_offset_px: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        if not 0 <= inner_radius_px < outer_radius_px:
            raise ConfigError(
                f"robot mask radius {inner_radius_px} px must be >= 0 and below the mirror "
                f"radius {outer_radius_px} px (omni.robot_mask_radius_px, omni.mirror_radius_px)"
            )
        self.inner_radius_px = float(inner_radius_px)
        self.outer_radius_px = float(outer_radius_px)
        self.ip_px = int(ip_px)
        self.out_px = int(out_px)
        self.green_min = np.array(green_hsv_min, dtype=np.uint8)
        self.green_max = np.array(green_hsv_max, dtype=np.uint8)
        self.center_offset_px = (float(center_offset_px[0]), float(center_offset_px[1]))
        k = int(close_px)
        self._kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)) if k > 1 else None
        # The working ring and the Ip circle only depend on the crop: build them once.
        c = (self.ip_px - 1) / 2.0
        yy, xx = np.mgrid[0 : self.ip_px, 0 : self.ip_px]
        r = np.hypot(xx - c, yy - c)
        outer = min(self.outer_radius_px, self.ip_px / 2.0)
        self._ring = ((r >= self.inner_radius_px) & (r <= outer)).astype(np.uint8) * 255
        self._ring_area = max(int(np.count_nonzero(self._ring)), 1)

    @classmethod
    def from_config(cls, cfg: Config, out_px: int | None = None) -> Preprocessor:
        """Radii from ``cfg.omni``, thresholds and sizes from ``cfg.vision``."""
        v = cfg.vision
        offset = getattr(cfg.omni, "center_offset_px", None) or (0.0, 0.0)
        return cls(
            inner_radius_px=cfg.omni.robot_mask_radius_px,
            outer_radius_px=cfg.omni.mirror_radius_px,
            ip_px=v.ip_px,
            out_px=v.input_px if out_px is None else out_px,
            green_hsv_min=_hsv_triplet("green_hsv_min", v.green_hsv_min),
            green_hsv_max=_hsv_triplet("green_hsv_max", v.green_hsv_max),
            close_px=v.close_px,
            center_offset_px=(float(offset[0]), float(offset[1])),
        )

    def crop(self, frame_bgr: U8Image) -> U8Image:
        """The ``ip_px`` square centred on the mirror centre (zero-padded where it leaves the frame)."""
        if frame_bgr.dtype != np.uint8 or frame_bgr.ndim != 3 or frame_bgr.shape[2] != 3:
            raise ValueError(
                f"expected a uint8 BGR image (H, W, 3), got {frame_bgr.dtype} {frame_bgr.shape}"
            )
        h, w = frame_bgr.shape[:2]
        cx = (w - 1) / 2.0 + self.center_offset_px[0]
        cy = (h - 1) / 2.0 + self.center_offset_px[1]
        x0 = round(cx - (self.ip_px - 1) / 2.0)
        y0 = round(cy - (self.ip_px - 1) / 2.0)
        if x0 >= 0 and y0 >= 0 and x0 + self.ip_px <= w and y0 + self.ip_px <= h:
            return frame_bgr[y0 : y0 + self.ip_px, x0 : x0 + self.ip_px]
        out = np.zeros((self.ip_px, self.ip_px, 3), np.uint8)
        sx0, sy0 = max(x0, 0), max(y0, 0)
        sx1, sy1 = min(x0 + self.ip_px, w), min(y0 + self.ip_px, h)
        if sx1 <= sx0 or sy1 <= sy0:
            raise ValueError(f"the {self.ip_px} px crop lies outside the {w}x{h} frame")
        out[sy0 - y0 : sy1 - y0, sx0 - x0 : sx1 - x0] = frame_bgr[sy0:sy1, sx0:sx1]
        return out

    def field_mask(self, crop_bgr: U8Image) -> U8Image:
        """0/255 mask: the largest convex hull of the (closed) green area, inside the ring."""
        hsv = cv2.cvtColor(crop_bgr, cv2.COLOR_BGR2HSV)
        green = cv2.inRange(hsv, self.green_min, self.green_max)
        green = cv2.bitwise_and(green, self._ring)
        if self._kernel is not None:
            green = cv2.morphologyEx(green, cv2.MORPH_CLOSE, self._kernel)
        contours, _ = cv2.findContours(green, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        mask = np.zeros_like(green)
        if contours:
            hulls = [cv2.convexHull(c) for c in contours]
            best = max(hulls, key=cv2.contourArea)
            cv2.fillConvexPoly(mask, best, 255)
        return np.asarray(cv2.bitwise_and(mask, self._ring), dtype=np.uint8)

    def run(self, frame_bgr: U8Image) -> Preprocessed:
        """Io -> Ip (``out_px`` square). Raises ValueError for a malformed frame."""
        crop = self.crop(frame_bgr)
        mask = self.field_mask(crop)
        ip = cv2.bitwise_and(crop, crop, mask=mask)
        if self.out_px != self.ip_px:
            ip = cv2.resize(ip, (self.out_px, self.out_px), interpolation=cv2.INTER_AREA)
        fraction = float(np.count_nonzero(mask)) / self._ring_area
        return Preprocessed(image=np.ascontiguousarray(ip), field_fraction=fraction)
