"""The gyrocompass line mark (the paper, sections 3.2-3.3, eq. 7-9) and its alternatives.

Eq. 8: the line starts at the image centre (x_c, y_c) and ends at
``(x_e, y_e) = (x_c, y_c) - l_vm * (cos θ_f, sin θ_f)``, in pixel coordinates (u right,
v down). Eq. 9 draws it with ``cv2.line(Ip, start, end, (0, 0, 255), w_vm)``.

With the omni image convention of robotd.sim.omni (a field direction φ appears at image
angle φ - θ + 90°, CCW with v up), the end point lies at image angle 180° - θ_f, which is
where the field's +y_f direction appears: the line mark is a compass needle that always
points along +y_f, whatever the robot's heading. The tests check exactly that.

Beyond the paper (the ablation), two other ways to give the CNN the heading:

* ``derotate``: rotate Ip about its centre by (θ_f - 90°) counter-clockwise, so the image
  looks as if the robot faced +y_f: field +x_f to the right, +y_f up, at any heading;
* ``heading``: no mark; (cos θ_f, sin θ_f) is a second network input.

``none`` is the paper's conventional CNN (l_vm = 0 in Table 2).

Sizes: the paper's w_vm and l_vm are pixels of the 360 px Ip. A smaller CNN input scales
them by ``input_px / ip_px`` (recorded in the model's metadata).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import cv2
import numpy as np
import numpy.typing as npt

U8Image = npt.NDArray[np.uint8]

ENCODINGS: Final = ("linemark", "none", "derotate", "heading")
LINE_COLOR_BGR: Final = (0, 0, 255)  # eq. 9: Scalar(0, 0, 255), red
_SHIFT: Final = 4  # cv2.line fixed-point bits: sub-pixel end points at small input sizes


def line_mark_points(
    theta_f: float, center: tuple[float, float], length_px: float
) -> tuple[tuple[float, float], tuple[float, float]]:
    """Eq. 8: ((x_c, y_c), (x_e, y_e)) in pixels for heading θ_f (rad, CCW from +x_f)."""
    xc, yc = center
    return (xc, yc), (xc - length_px * math.cos(theta_f), yc - length_px * math.sin(theta_f))


def draw_line_mark(image: U8Image, theta_f: float, width_px: float, length_px: float) -> U8Image:
    """Eq. 9 on a copy of ``image``: the red line from the centre per eq. 8.

    The centre of an N px image is ((N - 1)/2, (N - 1)/2), the mirror centre after the
    pre-processing crop. ``width_px`` is rounded to at least 1 px.
    """
    out = image.copy()
    h, w = out.shape[:2]
    start, end = line_mark_points(theta_f, ((w - 1) / 2.0, (h - 1) / 2.0), length_px)
    scale = 1 << _SHIFT
    p0 = (round(start[0] * scale), round(start[1] * scale))
    p1 = (round(end[0] * scale), round(end[1] * scale))
    cv2.line(out, p0, p1, LINE_COLOR_BGR, max(1, round(width_px)), cv2.LINE_8, _SHIFT)
    return out


def derotate(image: U8Image, theta_f: float) -> U8Image:
    """Rotate about the centre by (θ_f - 90°) CCW: the view the robot would have facing +y_f.

    OpenCV's ``getRotationMatrix2D`` takes a counter-clockwise angle as seen on screen
    (v down), which is CCW in the v-up sense of the image convention.
    """
    h, w = image.shape[:2]
    m = cv2.getRotationMatrix2D(((w - 1) / 2.0, (h - 1) / 2.0), math.degrees(theta_f) - 90.0, 1.0)
    out = cv2.warpAffine(
        image, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0
    )
    return np.asarray(out, dtype=np.uint8)


@dataclass(frozen=True)
class Encoding:
    """How the heading reaches the CNN; sizes in pixels of the ``ip_px`` Ip (the paper's units)."""

    mode: str = "linemark"
    width_px: float = 20.0
    length_px: float = 160.0
    ip_px: int = 360

    def __post_init__(self) -> None:
        if self.mode not in ENCODINGS:
            raise ValueError(f"encoding {self.mode!r} unknown; choose one of {ENCODINGS}")
        if self.mode == "linemark" and not (self.width_px > 0 and self.length_px > 0):
            raise ValueError(
                f"a line mark needs width and length > 0 px, got {self.width_px} x {self.length_px}"
            )

    @property
    def takes_heading_input(self) -> bool:
        """True when the network has the second (N, 2) heading input."""
        return self.mode == "heading"

    @property
    def tag(self) -> str:
        """Short name for tables and file names: ``lm20x160``, ``none``, ``derotate``, ``heading``."""
        if self.mode == "linemark":
            return f"lm{self.width_px:g}x{self.length_px:g}"
        return self.mode

    def apply(self, image: U8Image, theta_f: float) -> U8Image:
        """The image the CNN sees (Ivm for the line mark), at ``image``'s own size."""
        if self.mode == "linemark":
            scale = image.shape[1] / float(self.ip_px)
            return draw_line_mark(image, theta_f, self.width_px * scale, self.length_px * scale)
        if self.mode == "derotate":
            return derotate(image, theta_f)
        return image


def heading_features(theta_f: npt.ArrayLike) -> npt.NDArray[np.float32]:
    """(N, 2) float32 (cos θ_f, sin θ_f), the ``heading`` encoding's second input."""
    t = np.atleast_1d(np.asarray(theta_f, dtype=np.float64))
    return np.stack([np.cos(t), np.sin(t)], axis=1).astype(np.float32)
