"""Sub-pixel marker corners from the square's four edges, fitted on the sphere.

ArUco's corner refinement (``cv2.cornerSubPix``) looks at a window around each corner; a
marker's outer corner is an L-shaped corner, and on a blurred, 20 px marker that window
settles about 0.35 px *inside* the true corner (measured on the renderer's frames;
tests/unit/test_markers_detect.py keeps it honest). That bias shrinks every marker, which
the resection turns into centimetres. The edges are not biased: the mid-grey crossing of
a blurred straight step is where the step is.

A straight edge in the room is a great circle on the camera's sphere (its points and the
camera centre span a plane), whatever the projection. So we work on the sphere, straight
from the equirectangular image (no second interpolation through a pinhole view): sample
intensity profiles across each edge, perpendicular to its great circle, find the mid-grey
crossings, fit a plane through the origin to each edge's crossings (the great circle),
and intersect neighbouring planes: each corner is the cross product of two edge normals.
All markers of a frame are refined together (a handful of numpy calls, not a loop).
"""

from __future__ import annotations

import cv2
import numpy as np

from robotd.markers.geometry import FloatArray, bearing_to_equirect, cross3, vector_to_bearing

SAMPLES_PER_EDGE = 16
EDGE_END_SKIP = 0.15  # stay away from the corners, where two edges blur into each other
PROFILE_REACH_CELLS = 0.7  # inside: the black border is one cell; outside: the quiet zone
PROFILE_STEPS = 15
MIN_CONTRAST = 20.0  # grey levels between the black border and the white quiet zone
MAX_CORNER_MOVE = 0.25  # of the side: further means the profiles found something else
_T = np.linspace(EDGE_END_SKIP, 1.0 - EDGE_END_SKIP, SAMPLES_PER_EDGE)
_S = np.linspace(-1.0, 1.0, PROFILE_STEPS)
_BGR_TO_GRAY = np.array([0.114, 0.587, 0.299], np.float32)  # ITU-R BT.601, as cvtColor


def _unit(v: FloatArray) -> FloatArray:
    return np.asarray(v / np.linalg.norm(v, axis=-1, keepdims=True))


def _sample(src: np.ndarray, dirs: FloatArray) -> FloatArray:
    """Bilinear gray samples of an equirectangular image at unit directions (..., 3)."""
    h, w = src.shape[:2]
    az, el = vector_to_bearing(dirs.reshape(-1, 3))
    u, v = bearing_to_equirect(az, el, w, h)
    out = cv2.remap(
        src,
        u.astype(np.float32)[None],
        v.astype(np.float32)[None],
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_WRAP,
    )
    out = out.astype(np.float32)
    if out.ndim == 3 and src.ndim == 3:
        out = out @ _BGR_TO_GRAY
    return np.asarray(out.reshape(dirs.shape[:-1]), dtype=np.float64)


def refine_corners(
    src: np.ndarray, corners: FloatArray, cells: int, iterations: int = 2
) -> tuple[FloatArray, np.ndarray]:
    """Refined corner directions (M, 4, 3) and which markers refined cleanly (M,) bool.

    ``src``: the equirectangular frame (gray or BGR); ``corners``: unit camera-frame
    directions (M, 4, 3) in ArUco order (TL, TR, BR, BL); ``cells``: cells across the black
    square (bits + 2). Markers whose edges are not clean (low contrast, crossings missing,
    corners moving too far) keep their input corners and are flagged False.
    """
    c = np.asarray(corners, dtype=np.float64).reshape(-1, 4, 3)
    ok = np.ones(len(c), bool)
    if len(c) == 0:
        return c, ok
    for _ in range(iterations):
        a, b = c, np.roll(c, -1, axis=1)  # edge k runs from corner k to corner k + 1
        centre = _unit(c.sum(axis=1))  # (M, 3), close enough to orient the normals
        normal = _unit(cross3(a, b))  # great-circle normals of the edges, (M, 4, 3)
        sign = -np.sign(np.sum(normal * centre[:, None, :], axis=-1, keepdims=True))
        out_dir = normal * sign  # tangent to the sphere, across the edge, away from the centre
        side = np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0))  # (M, 4) rad
        reach = np.maximum(PROFILE_REACH_CELLS * side.mean(axis=1) / cells, 1e-5)  # (M,)
        base = _unit(a[:, :, None, :] + _T[None, None, :, None] * (b - a)[:, :, None, :])
        s = reach[:, None, None, None] * _S[None, None, None, :]  # (M, 1, 1, P)
        pts = base[:, :, :, None, :] + s[..., None] * out_dir[:, :, None, None, :]
        prof = _sample(src, pts)  # (M, 4, S, P)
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
        offset = (_S[jm] + frac * (_S[1] - _S[0])) * reach[:, None, None]  # rad, (M, 4, S)
        edge = _unit(base + offset[..., None] * out_dir[:, :, None, :])
        ok &= np.all(good.sum(axis=-1) >= SAMPLES_PER_EDGE // 2, axis=-1)
        # Great circle per edge: the plane through the origin that the crossings fit best.
        wgt = good.astype(np.float64)[..., None]
        scatter = np.einsum("mksi,mksj->mkij", edge * wgt, edge)
        _, vecs = np.linalg.eigh(scatter)
        plane = vecs[..., 0]  # smallest eigenvalue: the normal, (M, 4, 3)
        new = cross3(np.roll(plane, 1, axis=1), plane)  # corner k joins edges k-1 and k
        norm = np.linalg.norm(new, axis=-1, keepdims=True)
        ok &= np.all(norm[..., 0] > 1e-9, axis=-1)
        new = new / np.maximum(norm, 1e-12)
        new *= np.sign(np.sum(new * c, axis=-1, keepdims=True))
        moved = np.arccos(np.clip(np.sum(new * c, axis=-1), -1.0, 1.0))
        ok &= np.all(moved < MAX_CORNER_MOVE * side.mean(axis=1, keepdims=True), axis=-1)
        c = np.where(ok[:, None, None], new, c)
    return c, ok


def diagonal_centre(corners: FloatArray) -> FloatArray:
    """Direction (..., 3) of the square's centre: where its diagonals' great circles meet.

    The diagonals are straight lines through the centre in the room, so this is exact
    under any projection (the projective invariant, on the sphere).
    """
    c = np.asarray(corners, dtype=np.float64)
    d1 = cross3(c[..., 0, :], c[..., 2, :])
    d2 = cross3(c[..., 1, :], c[..., 3, :])
    x = cross3(d1, d2)
    x = _unit(x)
    return np.asarray(x * np.sign(np.sum(x * c.sum(axis=-2), axis=-1, keepdims=True)))
