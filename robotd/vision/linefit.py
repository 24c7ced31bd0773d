"""Position from the field lines near the robot: a local fit of the markings under it.

The CNN names one of 108 cells of 0.75 m, a resolution that a shove by another robot
outruns (docs/FUSION.md: a clipped hit leaves the velocity wrong by a metre a second and
the cell-level fixes see it only when the cell changes). The white markings the omni
camera sees within ~2.5 m fix the position to centimetres across each line, given a prior
good to a few decimetres: the method of the RoboCup middle-size teams (the Tribots' "perfect
match", Lauer, Lange and Riedmiller 2005), here in its simplest form. This is a tracker,
not a global localizer: the CNN and the kidnap test stay in charge of *where on the field*;
the lines only refine a prior that is already near. Not in either seed paper.

Method, per frame (robot frame x_r right, y_r forward; field frame F; heading θ is the
direction of +y_r in F, so a robot-frame vector turns into F by θ - 90°):

1. line points: the compass's top-down whiteness grid (:meth:`LineCompass.whiteness`),
   minus its blur (a top-hat: thin bright structures only), over a threshold relative to
   its 99.5th percentile inside the compass's ring (exposure varies);
2. the points go into F through the prior pose; the heading is the filter's (gyro and
   compass know it to a fraction of a degree, so it is not fitted);
3. a coarse search over translations within ``search_m`` of the prior scores each with
   a robust (Cauchy) cost of the points' distances to the nearest marking, read from a
   distance map of the field precomputed at ``MAP_RES_M`` (on at most
   ``SEARCH_POINTS`` of the points);
4. Gauss-Newton with iteratively reweighted least squares refines the best translation on
   the bilinearly sampled map and its gradient;
5. the covariance is the inverse information of the inliers, scaled by ``sigma_m`` per
   independent point (neighbouring points of one line share their error), plus
   ``floor_m`` per axis that all points share (the mirror centre's error moves them
   alike); along a direction no visible line constrains it is large, as it should be;
6. refused (None) with too few inliers or too small an inlier share, when the refinement
   left the coarse basin across the lines, or when a second basin of the coarse search
   lies further than ``alias_m`` from the best one *across* the lines and scores nearly
   as well (two parallel markings the prior cannot tell apart).

The covariance is calibrated, not assumed: on match-like rendered frames the normalised
squared error averages 1.67 (2 for a right covariance; scripts/linefit_accuracy.py 1 150
0.12; tests/unit/test_vision_linefit.py keeps it within 1-3.5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
import numpy.typing as npt

from robotd.config.schema import Config
from robotd.field import FieldGeometry, field_preset
from robotd.vision.compass import CompassReading, LineCompass, U8Image

FloatArray = npt.NDArray[np.float64]
F32Array = npt.NDArray[np.float32]

MAP_MARGIN_M = 0.5  # the distance map reaches this far past the carpet
MAP_CLIP_M = 0.5  # distances beyond this are all "far" (the robust cost is flat there)
MAP_RES_M = 0.02  # the distance map's cell (m)
SEARCH_POINTS = 160  # the coarse search scores at most this many of the points
REMAP_ROW = 4096  # sample points per row of the remap maps


@dataclass(frozen=True)
class LineFix:
    """One frame's position from the lines.

    ``xy``: field-frame position (m); ``cov``: its 2x2 covariance (m²); ``inliers``: points
    within ``inlier_m`` of a marking after the fit; ``share``: their fraction of the points;
    """

    xy: tuple[float, float]
    cov: FloatArray
    inliers: int
    share: float


@dataclass(frozen=True)
class DistanceMap:
    """Distance (m, clipped at MAP_CLIP_M) to the nearest marking's centre line on a grid
    over the carpet, and its gradient; cell (i, j) centre at (x0 + (j+0.5)·res, y0 + (i+0.5)·res).

    ``d``: the distance (rows along y); ``stack``: distance, d/dx and d/dy as one 3-channel
    image, so that one remap reads all three."""

    x0: float
    y0: float
    res: float
    d: F32Array
    stack: F32Array

    @classmethod
    def of(cls, fld: FieldGeometry, res_m: float) -> DistanceMap:
        """The map of field ``fld`` at ``res_m`` per cell (computed once; ~0.3 s)."""
        cx0, cy0, cx1, cy1 = fld.carpet
        x0, y0 = cx0 - MAP_MARGIN_M, cy0 - MAP_MARGIN_M
        nx = math.ceil((cx1 - cx0 + 2 * MAP_MARGIN_M) / res_m)
        ny = math.ceil((cy1 - cy0 + 2 * MAP_MARGIN_M) / res_m)
        xs = x0 + (np.arange(nx) + 0.5) * res_m
        ys = y0 + (np.arange(ny) + 0.5) * res_m
        d = np.empty((ny, nx), dtype=np.float32)
        for i in range(0, ny, 64):  # in bands: the full outer product would be ~0.5 GB
            gx_, gy_ = np.meshgrid(xs, ys[i : i + 64])
            d[i : i + 64] = np.minimum(fld.distance_to_lines(gx_, gy_), MAP_CLIP_M)
        gy, gx = np.gradient(d, res_m)
        stack = cv2.merge([d, gx.astype(np.float32), gy.astype(np.float32)])
        return cls(x0, y0, res_m, d, np.asarray(stack, dtype=np.float32))

    def _maps(self, x: FloatArray, y: FloatArray) -> tuple[F32Array, F32Array, int]:
        n = int(np.size(x))
        # cv2.remap wants maps under 32767 a side: the points as rows of REMAP_ROW.
        rows = -(-n // REMAP_ROW)
        mx = np.full(rows * REMAP_ROW, -1e4, dtype=np.float32)
        my = np.full(rows * REMAP_ROW, -1e4, dtype=np.float32)
        mx[:n] = (np.ravel(x) - self.x0) / self.res - 0.5
        my[:n] = (np.ravel(y) - self.y0) / self.res - 0.5
        return mx.reshape(rows, REMAP_ROW), my.reshape(rows, REMAP_ROW), n

    def distance(self, x: FloatArray, y: FloatArray) -> F32Array:
        """Bilinear distance (m) at field points (m); MAP_CLIP_M off the map."""
        mx, my, n = self._maps(x, y)
        v = cv2.remap(
            self.d, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
            borderValue=MAP_CLIP_M,
        )  # fmt: skip
        return np.asarray(v, dtype=np.float32).reshape(-1)[:n]

    def sample(self, x: FloatArray, y: FloatArray) -> tuple[F32Array, F32Array, F32Array]:
        """Bilinear (distance, d/dx, d/dy) at field points (m); (MAP_CLIP_M, 0, 0) off the map."""
        mx, my, n = self._maps(x, y)
        v = cv2.remap(
            self.stack, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
            borderValue=(MAP_CLIP_M, 0.0, 0.0),
        )  # fmt: skip
        flat = np.asarray(v, dtype=np.float32).reshape(-1, 3)[:n]
        return flat[:, 0], flat[:, 1], flat[:, 2]


@lru_cache(maxsize=4)
def _distance_map(preset: str, res_m: float) -> DistanceMap:
    return DistanceMap.of(field_preset(preset), res_m)


class LinePositionFit:
    """Measures :class:`LineFix` es from the compass's whiteness grid; see the module docstring.

    Args:
        compass: the line compass whose top-down grid (cells, ring mask) the points come from.
        dmap: the field's distance map.
        search_m: half-width of the coarse search square around the prior (m).
        step_m: the coarse search's step (m).
        kernel_m: the Cauchy cost's scale (m): points further off count less and less.
        inlier_m: a point this near a marking after the fit is an inlier (m).
        sigma_m: the error of one independent point across its line (m).
        correlated: how many neighbouring points share one error (the point term of the
            covariance is multiplied by it).
        floor_m: an error every point shares (m, per axis): the mirror centre's offset in
            the frame moves all of them alike, and more points do not average it out.
        min_inliers: fewer inliers and the frame is refused.
        min_share: a smaller inlier share and the frame is refused.
        alias_m: a second basin this far across the lines from the best one is an alias.
        alias_ratio: ... and refused when its cost is within this fraction of the best's
            gain over the prior's worst.
        max_points: the points are thinned to at most this many (speed).
    """

    def __init__(
        self,
        compass: LineCompass,
        dmap: DistanceMap,
        *,
        search_m: float = 0.32,
        step_m: float = 0.04,
        kernel_m: float = 0.08,
        inlier_m: float = 0.06,
        sigma_m: float = 0.03,
        correlated: float = 8.0,
        floor_m: float = 0.045,
        min_inliers: int = 60,
        min_share: float = 0.5,
        alias_m: float = 0.15,
        alias_ratio: float = 0.25,
        max_points: int = 400,
    ) -> None:
        if not (0 < step_m <= search_m and kernel_m > 0 and sigma_m > 0 and max_points > 0):
            raise ValueError(
                "line fit: need 0 < step_m <= search_m, kernel_m > 0, sigma_m > 0 and "
                f"max_points > 0; got {step_m}, {search_m}, {kernel_m}, {sigma_m}, {max_points}"
            )
        self.compass = compass
        self.dmap = dmap
        c = compass.cell_centres_m
        self._xr, self._yr = np.meshgrid(c, c)  # same layout as the whiteness grid
        self._ring = compass.ring_mask > 0
        k = round(search_m / step_m)
        off = np.arange(-k, k + 1) * step_m
        ox, oy = np.meshgrid(off, off)
        self._offsets = np.stack([ox.ravel(), oy.ravel()], axis=1)
        self._side = 2 * k + 1
        self._step = float(step_m)
        self.kernel_m = float(kernel_m)
        self.inlier_m = float(inlier_m)
        self.sigma_m = float(sigma_m)
        self.correlated = float(correlated)
        self.floor_m = float(floor_m)
        self.min_inliers = int(min_inliers)
        self.min_share = float(min_share)
        self.alias_m = float(alias_m)
        self.alias_ratio = float(alias_ratio)
        self.max_points = int(max_points)

    def points(self, white: F32Array) -> tuple[FloatArray, FloatArray]:
        """Robot-frame line points (x_r, y_r; m) of one whiteness grid, thinned."""
        top = white - cv2.GaussianBlur(white, (0, 0), 4.0)
        inside = top[self._ring]
        if inside.size == 0:
            return np.empty(0), np.empty(0)
        thr = max(12.0, 0.35 * float(np.percentile(inside, 99.5)))
        iy, ix = np.nonzero((top > thr) & self._ring)
        if iy.size > self.max_points:
            keep = np.linspace(0, iy.size - 1, self.max_points).astype(np.intp)
            iy, ix = iy[keep], ix[keep]
        return self._xr[iy, ix].astype(np.float64), self._yr[iy, ix].astype(np.float64)

    def _cost(self, d: npt.ArrayLike) -> FloatArray:
        d2 = np.square(np.asarray(d, dtype=np.float64)) / self.kernel_m**2
        return np.log1p(d2)

    def fit(self, white: F32Array, prior_xy: tuple[float, float], theta: float) -> LineFix | None:
        """The position fix for one whiteness grid, from the prior position (m, frame F) and
        heading θ (rad); None when the lines do not fix it (see the module docstring)."""
        xr, yr = self.points(white)
        if xr.size < self.min_inliers:
            return None
        a = theta - math.pi / 2
        ca, sa = math.cos(a), math.sin(a)
        px = prior_xy[0] + ca * xr - sa * yr  # the points in F at the prior
        py = prior_xy[1] + sa * xr + ca * yr
        best, second = self._search(px, py)
        t = self._refine(px, py, best)
        d, gx, gy = self.dmap.sample(px + t[0], py + t[1])
        inl = np.abs(d) < self.inlier_m
        n_in = int(inl.sum())
        share = n_in / xr.size
        if n_in < self.min_inliers or share < self.min_share:
            return None
        j = np.stack([gx[inl], gy[inl]], axis=1).astype(np.float64)
        info = j.T @ j  # unit-gradient rows: how many points constrain each direction
        evals, evecs = np.linalg.eigh(info)
        across = evecs[:, 1]  # the best-constrained direction
        if abs(float(np.dot(t - best, across))) > 2.0 * self._step:
            return None  # the refinement left the coarse basin across the lines
        if second is not None and abs(float(np.dot(second - best, across))) > self.alias_m:
            return None
        var = self.sigma_m**2 * self.correlated
        cov = evecs @ np.diag(var / np.maximum(evals, 1e-3) + self.floor_m**2) @ evecs.T
        xy = (prior_xy[0] + float(t[0]), prior_xy[1] + float(t[1]))
        return LineFix(xy, cov, n_in, share)

    def _search(self, px: FloatArray, py: FloatArray) -> tuple[FloatArray, FloatArray | None]:
        """The coarse search: the best offset and, if any, a rival basin's (m)."""
        ox, oy = self._offsets[:, 0], self._offsets[:, 1]
        if px.size > SEARCH_POINTS:  # a coarse score needs fewer points than the fit
            keep = np.linspace(0, px.size - 1, SEARCH_POINTS).astype(np.intp)
            px, py = px[keep], py[keep]
        d = self.dmap.distance(
            (px[None, :] + ox[:, None]).ravel(), (py[None, :] + oy[:, None]).ravel()
        )
        cost = self._cost(d).reshape(len(ox), -1).sum(axis=1)
        i_best = int(np.argmin(cost))
        grid = cost.reshape(self._side, self._side)
        # Basins: cells no neighbour beats (3x3), other than the best one.
        pad = np.pad(grid, 1, constant_values=np.inf)
        neigh = np.min(
            [pad[1 + di : 1 + di + self._side, 1 + dj : 1 + dj + self._side]
             for di in (-1, 0, 1) for dj in (-1, 0, 1) if (di, dj) != (0, 0)],
            axis=0,
        )  # fmt: skip
        minima = np.flatnonzero((grid <= neigh).ravel())
        worst = float(cost.max())
        gain = worst - float(cost[i_best])
        rivals = [
            i for i in minima
            if i != i_best and cost[i] - cost[i_best] <= self.alias_ratio * gain
        ]  # fmt: skip
        best = self._offsets[i_best]
        if not rivals:
            return best, None
        far = max(rivals, key=lambda i: float(np.hypot(*(self._offsets[i] - best))))
        return best, self._offsets[far]

    def _refine(self, px: FloatArray, py: FloatArray, start: FloatArray) -> FloatArray:
        """Gauss-Newton with Cauchy weights from ``start``; the offset (m)."""
        t = start.astype(np.float64).copy()
        c2 = self.kernel_m**2
        for _ in range(8):
            d, gx, gy = self.dmap.sample(px + t[0], py + t[1])
            d64 = d.astype(np.float64)
            w = 1.0 / (1.0 + d64 * d64 / c2)
            j = np.stack([gx, gy], axis=1).astype(np.float64)
            h = (j * w[:, None]).T @ j + 1e-3 * np.eye(2)
            g = (j * w[:, None]).T @ d64
            step = -np.linalg.solve(h, g)
            norm = float(np.hypot(*step))
            if norm > 0.1:
                step *= 0.1 / norm
            t += step
            if norm < 1e-4:
                break
        return t


@dataclass(frozen=True)
class FrameLines:
    """What the field lines of one frame said: the compass reading and the position fix
    (each None when not asked for or when the lines did not tell)."""

    compass: CompassReading | None
    fix: LineFix | None


class FieldLines:
    """The line compass and the line fit on one frame, sharing its top-down warp.

    Args:
        grid: the compass whose top-down grid both read.
        use_compass: read the heading (``vision.line_compass``).
        fit: the position fit, or None (``vision.line_fit`` off).
    """

    def __init__(self, grid: LineCompass, *, use_compass: bool, fit: LinePositionFit | None):
        self.grid = grid
        self.use_compass = use_compass
        self.fit = fit

    @classmethod
    def from_config(cls, cfg: Config) -> FieldLines | None:
        """The readers ``cfg.vision`` asks for, or None when it asks for neither."""
        v = cfg.vision
        if not (v.line_compass or v.line_fit):
            return None
        grid = LineCompass.from_config(cfg)
        fit = None
        if v.line_fit:
            fit = LinePositionFit(
                grid, _distance_map(cfg.field.preset, MAP_RES_M), floor_m=v.line_fit_floor_m
            )
        return cls(grid, use_compass=v.line_compass, fit=fit)

    @property
    def frame_shape(self) -> tuple[int, int] | None:
        """The (height, width) the frames must have (None: not known)."""
        return self.grid.frame_shape

    def read(
        self, frame_bgr: U8Image, prior: tuple[float, float, float] | None, *, compass: bool = True
    ) -> FrameLines:
        """Both readings of one BGR frame; ``prior``: the filter's (x, y, θ) (m, m, rad) at
        the frame's capture, or None (no fit); ``compass``: False skips the heading."""
        want_fit = self.fit is not None and prior is not None
        white, reading = self.look(frame_bgr, compass=compass, keep_white=want_fit)
        fix = None if white is None or prior is None else self.fit_white(white, prior)
        return FrameLines(reading, fix)

    def look(
        self, frame_bgr: U8Image, *, compass: bool, keep_white: bool
    ) -> tuple[F32Array | None, CompassReading | None]:
        """The first half of :meth:`read`: the whiteness grid (when ``keep_white`` or the
        compass needs it; else None) and the compass reading (when ``compass`` and on).
        The daemon publishes the CNN's pose before it runs :meth:`fit_white` on the grid."""
        want_compass = compass and self.use_compass
        if not (want_compass or keep_white):
            return None, None
        white = self.grid.whiteness(frame_bgr)
        reading = self.grid.measure_white(white) if want_compass else None
        return (white if keep_white else None), reading

    def fit_white(self, white: F32Array, prior: tuple[float, float, float]) -> LineFix | None:
        """The second half of :meth:`read`: the line fit on a grid from :meth:`look`."""
        if self.fit is None:
            return None
        return self.fit.fit(white, (prior[0], prior[1]), prior[2])
