"""Rendered training sets in the paper's layout (Dikairono et al. 2020, sections 4.1-4.2).

Layout of a dataset directory::

    meta.json                 seed, n, format, plan version, config digest (for resuming)
    labels.csv                one row per frame: frame, cell, x, y, theta, render_seed,
                              source, obstacles, ball, file
    000/ ... 107/             one folder per cell (class = row * 9 + col, the clean grid)
      f000123_x0.412_y0.287_t1.571.jpg

x, y in metres (frame F), theta in radians (CCW from +x_f, the gyro heading the line
mark is drawn from); images are the raw omni frames Io (640x360 BGR) *without* the line
mark, so a trainer can try every w_vm x l_vm of the paper's Table 2 on one set.

The poses come from a deterministic plan (:func:`plan_frames`): part of them from the
paper's Fig. 13 lawn-mower sweep (the robot spinning slowly while it sweeps, so each cell
is seen under many headings), the rest from short random walks that start at cells and
headings drawn evenly (every cell and every 45° heading sector equally often). Each frame
has its own render seed: the frame is a pure function of (dataset seed, frame number), so a
set is reproducible and an interrupted run resumes where it stopped.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from robotd.angles import wrap_angle
from robotd.config import Config
from robotd.field import Grid
from robotd.sim.omni import OmniRenderer
from robotd.sim.trajectories import lawn_mower

PLAN_VERSION = 1  # bump when plan_frames() changes what a (seed, frame) means
HEADING_SECTORS = 8
WALK_STEPS = 4  # frames per random walk: a short wander from each start
WALK_STEP_M = (0.05, 0.25)
EDGE_MARGIN_M = 0.02  # keep poses strictly inside the grid
MAX_OTHER_ROBOTS = 3
P_CLUTTERED = 0.6  # share of frames with other robots and a ball on the field


class Sample(NamedTuple):
    """One rendered training image and its label (what :func:`iter_samples` yields)."""

    image: np.ndarray  # uint8 BGR, camera.height x camera.width x 3
    x: float  # m, frame F
    y: float  # m
    theta: float  # rad


@dataclass(frozen=True)
class FramePlan:
    """What frame ``frame`` of a dataset shows; ``render_seed`` drives everything random."""

    frame: int
    x: float
    y: float
    theta: float
    cell: int
    render_seed: int
    source: str  # "lawnmower" or "walk"

    def file_name(self, ext: str) -> str:
        """``f000123_x0.412_y0.287_t1.571.<ext>`` (mm and mrad resolution)."""
        return f"f{self.frame:06d}_x{self.x:.3f}_y{self.y:.3f}_t{self.theta:.3f}.{ext}"

    def rel_path(self, ext: str) -> str:
        """Path inside the dataset directory: ``<cell:03d>/<file_name>``."""
        return f"{self.cell:03d}/{self.file_name(ext)}"


def render_seed_of(seed: int, frame: int) -> int:
    """The render seed of one frame: a 32-bit value mixed from (dataset seed, frame)."""
    return int(np.random.SeedSequence([seed, frame, PLAN_VERSION]).generate_state(1)[0])


def _clip_to_grid(grid: Grid, x: float, y: float) -> tuple[float, float]:
    m = EDGE_MARGIN_M
    return (min(max(x, m), grid.width_m - m), min(max(y, m), grid.height_m - m))


def _reflect(offset: float, half: float) -> float:
    """Fold an offset from a cell centre back into [-half, half] (a mirror at each edge)."""
    period = 4.0 * half
    u = (offset + half) % period
    return (u if u <= 2.0 * half else period - u) - half


def _walk_cells(
    grid: Grid, poses: list[tuple[float, float, float, str]], n: int, n_starts: int
) -> np.ndarray:
    """Start cells for the random walks that top every cell up towards n / n_cells frames.

    The sweep covers edge cells a little differently from inner ones; the walks fill the
    difference (largest-remainder apportionment of each cell's deficit).
    """
    have = np.bincount(
        [grid.cell_of(*_clip_to_grid(grid, x, y)) for x, y, _, _ in poses], minlength=grid.n_cells
    ).astype(np.float64)
    deficit = np.maximum(n / grid.n_cells - have, 0.0)
    if n_starts == 0:
        return np.zeros(0, dtype=np.int64)
    if deficit.sum() <= 0:
        deficit = np.ones(grid.n_cells)
    share = deficit / deficit.sum() * n_starts
    alloc = np.floor(share).astype(np.int64)
    order = np.argsort(-(share - alloc), kind="stable")
    alloc[order[: n_starts - int(alloc.sum())]] += 1
    return np.repeat(np.arange(grid.n_cells), alloc)


def plan_frames(
    n: int, seed: int, *, lawnmower_frac: float = 0.5, grid: Grid | None = None
) -> list[FramePlan]:
    """The poses of an ``n``-frame dataset for ``seed`` (deterministic); see the module docs.

    Raises ValueError for n < 1 or a fraction outside [0, 1].
    """
    if n < 1:
        raise ValueError(f"a dataset needs n >= 1 frames, got {n}")
    if not 0.0 <= lawnmower_frac <= 1.0:
        raise ValueError(f"lawnmower_frac must be within [0, 1], got {lawnmower_frac}")
    grid = grid or Grid()
    rng = np.random.default_rng([seed, 0xDA7A, PLAN_VERSION])
    poses: list[tuple[float, float, float, str]] = []
    n_lm = round(n * lawnmower_frac)
    if n_lm:
        # Two lanes per row of cells, each a quarter cell from the row's edge.
        lane = grid.cell_m / 2
        sweep = lawn_mower(
            (lane / 4, lane / 2, grid.width_m - lane / 4, grid.height_m - lane / 2),
            spacing_m=lane,
            heading0=float(rng.uniform(-math.pi, math.pi)),
        )
        for i in range(n_lm):
            x, y, th = sweep.pose_at((i + 0.5) / n_lm * sweep.duration_s)
            poses.append((x, y, th, "lawnmower"))
    n_walk = n - n_lm
    n_starts = math.ceil(n_walk / WALK_STEPS)
    cells = rng.permutation(_walk_cells(grid, poses, n, n_starts))
    sectors = rng.permutation(np.resize(np.arange(HEADING_SECTORS), n_starts))
    sector_rad = 2 * math.pi / HEADING_SECTORS
    for cell, sector in zip(cells, sectors, strict=True):
        cx, cy = grid.cell_center(int(cell))
        half = grid.cell_m / 2 - EDGE_MARGIN_M
        x = cx + rng.uniform(-half, half)
        y = cy + rng.uniform(-half, half)
        th = -math.pi + (sector + rng.random()) * sector_rad
        course = rng.uniform(-math.pi, math.pi)
        for _ in range(WALK_STEPS):
            if len(poses) >= n:
                break
            poses.append((x, y, wrap_angle(th), "walk"))
            course += rng.normal(0.0, 0.6)
            step = rng.uniform(*WALK_STEP_M)
            # The walk wanders inside its cell (reflected at the cell's edges), so the
            # frames land where the balancing put them.
            x = cx + _reflect(x + step * math.cos(course) - cx, half)
            y = cy + _reflect(y + step * math.sin(course) - cy, half)
            th += rng.normal(0.0, 0.3)
    plans = []
    for frame, (x, y, th, source) in enumerate(poses):
        x, y = _clip_to_grid(grid, x, y)
        # Round as the file name does, so the name, the CSV and the render agree exactly.
        x, y, th = round(x, 3), round(y, 3), round(wrap_angle(th), 3)
        plans.append(
            FramePlan(frame, x, y, th, grid.cell_of(x, y), render_seed_of(seed, frame), source)
        )
    return plans


def scene_for(
    plan: FramePlan, cfg: Config, grid: Grid | None = None
) -> tuple[np.random.Generator, list[tuple[float, float, float]], tuple[float, float] | None]:
    """The frame's rng (already used for the scene) plus its other robots and ball.

    Other robots stand at least a robot's width from the camera robot, anywhere on the grid.
    """
    grid = grid or Grid()
    rng = np.random.default_rng(plan.render_seed)
    robots: list[tuple[float, float, float]] = []
    ball = None
    if rng.random() < P_CLUTTERED:
        r = cfg.sim.robot_radius_m
        for _ in range(int(rng.integers(0, MAX_OTHER_ROBOTS + 1))):
            ox, oy = rng.uniform(0, grid.width_m), rng.uniform(0, grid.height_m)
            if math.hypot(ox - plan.x, oy - plan.y) > 2.2 * r:
                robots.append((float(ox), float(oy), r))
        bx, by = rng.uniform(0, grid.width_m), rng.uniform(0, grid.height_m)
        if math.hypot(bx - plan.x, by - plan.y) > r + 0.15:
            ball = (float(bx), float(by))
    return rng, robots, ball


def render_plan(renderer: OmniRenderer, plan: FramePlan) -> np.ndarray:
    """The image of one planned frame (the same bytes every time for the same renderer seed)."""
    rng, robots, ball = scene_for(plan, renderer.cfg)
    return renderer.render(plan.x, plan.y, plan.theta, obstacles=robots, ball=ball, rng=rng)


def iter_samples(
    cfg: Config, n: int, seed: int, *, start: int = 0, lawnmower_frac: float = 0.5
) -> Iterator[Sample]:
    """Render the dataset ``(n, seed)`` in memory, frames ``start .. n-1``, no disk involved.

    Yields :class:`Sample` (image, x, y, theta) — exactly the images ``robotd dataset``
    writes for the same arguments (before JPEG compression).
    """
    renderer = OmniRenderer(cfg, seed=seed)
    for plan in plan_frames(n, seed, lawnmower_frac=lawnmower_frac)[start:]:
        yield Sample(render_plan(renderer, plan), plan.x, plan.y, plan.theta)


def balance(plans: list[FramePlan], grid: Grid | None = None) -> dict[str, float]:
    """How even a plan is: min/max frames per cell and per 45° heading sector."""
    grid = grid or Grid()
    per_cell = np.bincount([p.cell for p in plans], minlength=grid.n_cells)
    sectors = [
        int((p.theta + math.pi) // (2 * math.pi / HEADING_SECTORS)) % HEADING_SECTORS for p in plans
    ]
    per_sector = np.bincount(sectors, minlength=HEADING_SECTORS)
    return {
        "cell_min": int(per_cell.min()),
        "cell_max": int(per_cell.max()),
        "sector_min": int(per_sector.min()),
        "sector_max": int(per_sector.max()),
    }
