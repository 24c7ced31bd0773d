"""Sub-pixel marker corners from the square's four edges (line fits, not corner windows).

ArUco's corner refinement (``cv2.cornerSubPix``) looks at a window around each corner; a
marker's outer corner is an L-shaped corner, and on a blurred, 20 px marker that window
settles about 0.35 px *inside* the true corner (we measured it on the renderer's frames;
tests/unit/test_markers_detect.py keeps it honest). That bias shrinks every marker, which
the resection turns into a position error of centimetres. The edges themselves are not
biased: the mid-grey crossing of a blurred straight step is where the step is. So we
sample intensity profiles across each of the four outer edges, locate the crossings to a
fraction of a pixel, fit a straight line per edge (total least squares) and intersect
neighbouring lines. Straight edges are exactly what a pinhole view preserves.
"""

from __future__ import annotations

import cv2
import numpy as np

from robotd.markers.geometry import FloatArray

SAMPLES_PER_EDGE = 16
EDGE_END_SKIP = 0.15  # stay away from the corners, where two edges blur into each other
PROFILE_REACH_CELLS = 0.7  # inside: the black border is one cell; outside: the quiet zone
PROFILE_STEPS = 15
MIN_CONTRAST = 20.0  # grey levels between the black border and the white quiet zone


def _sample(img: np.ndarray, pts: FloatArray) -> FloatArray:
    """Bilinear samples of a gray image at points (..., 2) (x, y), float."""
    shape = pts.shape[:-1]
    flat = pts.reshape(1, -1, 2).astype(np.float32)
    out = cv2.remap(
        img, flat[..., 0], flat[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    )
    return out.reshape(shape).astype(np.float64)


def refine_quad(
    img: np.ndarray, quad: FloatArray, cells: int, iterations: int = 2
) -> FloatArray | None:
    """Corners (4, 2) refined from edge profiles, or None when the edges are not clean
    (low contrast, a crossing not found, degenerate lines): the caller keeps ArUco's.

    ``quad``: ArUco's corners in image pixels (TL, TR, BR, BL, clockwise in the image),
    ``cells``: cells across the black square (bits + 2).
    """
    q = np.asarray(quad, dtype=np.float64).reshape(4, 2)
    for _ in range(iterations):
        side = float(np.mean(np.linalg.norm(q - np.roll(q, -1, axis=0), axis=1)))
        reach = max(1.0, PROFILE_REACH_CELLS * side / cells)
        s = np.linspace(-reach, reach, PROFILE_STEPS)
        t = np.linspace(EDGE_END_SKIP, 1.0 - EDGE_END_SKIP, SAMPLES_PER_EDGE)
        a = q
        b = np.roll(q, -1, axis=0)
        d = (b - a) / np.maximum(1e-9, np.linalg.norm(b - a, axis=1, keepdims=True))
        n = np.stack([d[:, 1], -d[:, 0]], axis=1)  # clockwise quad in y-down px: points out
        base = a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]  # (4, samples, 2)
        pts = base[:, :, None, :] + s[None, None, :, None] * n[:, None, None, :]
        prof = _sample(img, pts)  # (4, samples, steps)
        lo, hi = prof[..., :3].mean(axis=-1), prof[..., -3:].mean(axis=-1)
        mid = (lo + hi) / 2
        above = prof >= mid[..., None]
        j = np.argmax(above, axis=-1)  # first step at or above mid grey, walking outwards
        good = (hi - lo > MIN_CONTRAST) & above.any(axis=-1) & (j > 0)
        jm = np.maximum(j - 1, 0)
        y0 = np.take_along_axis(prof, jm[..., None], axis=-1)[..., 0]
        y1 = np.take_along_axis(prof, j[..., None], axis=-1)[..., 0]
        with np.errstate(invalid="ignore", divide="ignore"):
            frac = np.where(y1 != y0, (mid - y0) / (y1 - y0), 0.5)
        offset = s[jm] + frac * (s[1] - s[0])
        edge_pts = base + offset[..., None] * n[:, None, :]
        if np.any(good.sum(axis=1) < SAMPLES_PER_EDGE // 2):
            return None
        # Weighted total-least-squares line per edge, all four at once (closed-form 2x2).
        w = good.astype(np.float64)
        c = (edge_pts * w[..., None]).sum(axis=1) / w.sum(axis=1, keepdims=True)
        dev = (edge_pts - c[:, None, :]) * np.sqrt(w)[..., None]
        sxx, syy = (dev[..., 0] ** 2).sum(axis=1), (dev[..., 1] ** 2).sum(axis=1)
        sxy = (dev[..., 0] * dev[..., 1]).sum(axis=1)
        theta = 0.5 * np.arctan2(2 * sxy, sxx - syy)  # principal axis of the scatter
        direc = np.stack([np.cos(theta), np.sin(theta)], axis=1)
        # corner k joins edge k-1 and edge k
        p1, d1 = np.roll(c, 1, axis=0), np.roll(direc, 1, axis=0)
        den = d1[:, 0] * direc[:, 1] - d1[:, 1] * direc[:, 0]
        if np.any(np.abs(den) < 1e-6):
            return None
        tt = ((c[:, 0] - p1[:, 0]) * direc[:, 1] - (c[:, 1] - p1[:, 1]) * direc[:, 0]) / den
        refined = p1 + tt[:, None] * d1
        if np.max(np.linalg.norm(refined - q, axis=1)) > 0.25 * side:
            return None  # moved too far: the profiles found something else
        q = refined
    return q
