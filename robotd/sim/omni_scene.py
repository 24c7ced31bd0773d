"""Scene variants for the omni renderer: what the world looks like, drawn once, sampled per frame.

A variant is a top-down floor texture of the whole hall (green carpet, white lines from
:mod:`robotd.field`, the goals' floor frames, the hall floor with clutter, lamp light),
with its mip levels; the four walls as a texture over (perimeter, height); static
furniture; the robot's own body as seen in the centre of the mirror; and what the camera
sees outside the mirror. The plain variant (``rng=None``) is neutral and free of clutter:
the reference the geometry tests use.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from robotd.angles import wrap_angle
from robotd.field import FieldGeometry
from robotd.sim.omni_paint import Colour, Cylinder, Uint8Array

MIP_LEVELS = 5  # 2, 4, 8, 16, 32 cm at the default 2 cm texture: enough for the rim's footprint
WALL_RES_S_M = 0.02  # wall texture pixel along the wall
WALL_RES_Z_M = 0.01  # wall texture pixel in height
GOAL_POST_RADIUS_M = 0.05
GOAL_HEIGHT_M = 1.0  # taller than the camera: posts hide what is behind them

_HALL_FLOORS: tuple[Colour, ...] = (
    (118, 120, 116),  # concrete
    (62, 104, 150),  # wood
    (140, 104, 66),  # blue tiles
    (58, 66, 132),  # red-brown sports floor
    (52, 52, 56),  # dark rubber
    (170, 172, 170),  # light linoleum
)
_WALLS: tuple[Colour, ...] = (
    (226, 228, 222),
    (186, 212, 228),
    (160, 160, 160),
    (172, 124, 82),
    (62, 72, 140),
    (150, 186, 150),
    (90, 90, 96),
)


@dataclass(frozen=True)
class SceneVariant:
    """One look of the world; see the module docstring. Textures are BGR uint8.

    ``floor[k]`` has pixels of ``res_m * 2**k`` metres; pixel (col i, row m) of level 0
    is centred on field point ``origin + (i, m) * res_m``. ``wall_tex[z_row, s_col]`` is the
    wall at height ``z_row * WALL_RES_Z_M`` and perimeter position ``s_col * WALL_RES_S_M``
    (counter-clockwise from the corner ``(walls[0], walls[1])``).
    """

    res_m: float
    origin: tuple[float, float]
    floor: tuple[Uint8Array, ...]
    walls: tuple[float, float, float, float]
    wall_tex: Uint8Array
    props: tuple[Cylinder, ...]
    body: Uint8Array
    rim: Colour
    background: Uint8Array


def _rand_colour(rng: np.random.Generator, base: Colour, spread: float) -> Colour:
    c = np.clip(np.asarray(base, dtype=np.float64) + rng.normal(0.0, spread, 3), 0, 255)
    return (int(c[0]), int(c[1]), int(c[2]))


def _smooth_noise(
    rng: np.random.Generator, shape: tuple[int, int], cells: int, amplitude: float
) -> np.ndarray:
    """Low-frequency noise: a coarse random grid blown up with cubic interpolation."""
    small = rng.normal(0.0, amplitude, (max(2, shape[0] // cells), max(2, shape[1] // cells)))
    return cv2.resize(small.astype(np.float32), (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC)


def _outside_carpet_point(
    rng: np.random.Generator, walls: tuple[float, float, float, float], carpet: tuple[float, ...]
) -> tuple[float, float]:
    wx0, wy0, wx1, wy1 = walls
    for _ in range(100):
        px, py = rng.uniform(wx0 + 0.2, wx1 - 0.2), rng.uniform(wy0 + 0.2, wy1 - 0.2)
        if not (carpet[0] <= px <= carpet[2] and carpet[1] <= py <= carpet[3]):
            return float(px), float(py)
    return wx0 + 0.2, wy0 + 0.2  # the walls hug the carpet: a corner is still outside


@functools.lru_cache(maxsize=4)
def _line_cover(fg: FieldGeometry, res: float) -> np.ndarray:
    """Line coverage (0-1) of the carpet's texels; the same for every variant, so cached."""
    cx0, cy0, cx1, cy1 = fg.carpet
    gx = (cx0 + np.arange(math.floor((cx1 - cx0) / res + 1e-9) + 1) * res)[None, :]
    gy = (cy0 + np.arange(math.floor((cy1 - cy0) / res + 1e-9) + 1) * res)[:, None]
    dist = fg.distance_to_lines(*np.broadcast_arrays(gx, gy))
    cover = np.clip((fg.line_width_m / 2.0 - dist) / res + 0.5, 0.0, 1.0).astype(np.float32)
    cover.flags.writeable = False
    return cover


def _draw_floor(
    fg: FieldGeometry,
    walls: tuple[float, float, float, float],
    res: float,
    rng: np.random.Generator | None,
) -> Uint8Array:
    wx0, wy0, wx1, wy1 = walls
    nx = math.ceil((wx1 - wx0) / res) + 1
    ny = math.ceil((wy1 - wy0) / res) + 1
    gx = (wx0 + np.arange(nx) * res)[None, :]
    gy = (wy0 + np.arange(ny) * res)[:, None]
    cx0, cy0, cx1, cy1 = fg.carpet
    carpet = (gx >= cx0) & (gx <= cx1) & (gy >= cy0) & (gy <= cy1)

    if rng is None:
        hall, green, white = (110, 110, 110), (48, 138, 52), (235, 235, 235)
    else:
        hall = _rand_colour(rng, _HALL_FLOORS[rng.integers(len(_HALL_FLOORS))], 10.0)
        hsv = np.array(
            [[[rng.uniform(50, 72), rng.uniform(120, 215), rng.uniform(100, 175)]]], np.uint8
        )
        bgr = np.asarray(cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR))[0, 0]
        green = (int(bgr[0]), int(bgr[1]), int(bgr[2]))
        white = _rand_colour(rng, (228, 232, 232), 8.0)
    tex = np.empty((ny, nx, 3), dtype=np.float32)
    tex[:] = hall
    if rng is not None:
        if rng.random() < 0.5:  # tiles or boards: a grid of darker seams
            step = int(rng.uniform(0.3, 1.2) / res)
            tex[::step, :] *= 0.8
            tex[:, ::step] *= 0.8
        for _ in range(int(rng.integers(4, 16))):  # bags, boxes, cables, tape
            px, py = _outside_carpet_point(rng, walls, fg.carpet)
            centre = (int((px - wx0) / res), int((py - wy0) / res))
            axes = (int(rng.uniform(0.1, 0.8) / res), int(rng.uniform(0.05, 0.5) / res))
            colour = tuple(float(v) for v in rng.integers(0, 256, 3))
            cv2.ellipse(tex, centre, axes, float(rng.uniform(0, 180)), 0, 360, colour, -1)
    tex[carpet] = green
    if rng is not None:  # carpet pile: low-frequency shading
        grain = 1.0 + _smooth_noise(rng, (ny, nx), 40, 0.06)
        tex[carpet] *= grain[carpet][:, None]

    # White markings, anti-aliased: coverage of each texel by the line's width. The walls
    # sit a whole number of texels from the carpet, so the carpet's coverage map fits in.
    cover = np.zeros((ny, nx), np.float32)
    carpet_cover = _line_cover(fg, res)
    i0, j0 = round((cx0 - wx0) / res), round((cy0 - wy0) / res)
    cover[j0 : j0 + carpet_cover.shape[0], i0 : i0 + carpet_cover.shape[1]] = carpet_cover[
        : ny - j0, : nx - i0
    ]
    if rng is not None:
        cover *= np.clip(1.0 + _smooth_noise(rng, (ny, nx), 25, 0.08), 0.7, 1.0)  # worn paint
    tex = tex * (1.0 - cover[..., None]) + np.asarray(white, np.float32) * cover[..., None]

    # Goal frames on the floor: the white tubes that hold the nets behind each goal line.
    x0, y0, x1, y1 = fg.playing_area
    cx = (x0 + x1) / 2.0
    for gline, sign in ((y0, -1.0), (y1, 1.0)):
        back = gline + sign * fg.goal_depth_m
        pts = [
            (cx - fg.goal_width_m / 2, gline),
            (cx - fg.goal_width_m / 2, back),
            (cx + fg.goal_width_m / 2, back),
            (cx + fg.goal_width_m / 2, gline),
        ]
        poly = np.array([[(px - wx0) / res, (py - wy0) / res] for px, py in pts], np.int32)
        cv2.polylines(tex, [poly], False, (225, 225, 225), max(1, round(0.04 / res)), cv2.LINE_AA)

    if rng is not None:  # ceiling lamps: pools of light and darker corners
        light = np.full((ny // 8 + 1, nx // 8 + 1), rng.uniform(0.65, 0.9), np.float32)
        yy, xx = np.mgrid[0 : light.shape[0], 0 : light.shape[1]].astype(np.float32) * (8 * res)
        for _ in range(int(rng.integers(2, 9))):
            lx, ly = rng.uniform(0, wx1 - wx0), rng.uniform(0, wy1 - wy0)
            width = rng.uniform(1.5, 5.0)
            light += rng.uniform(0.1, 0.4) * np.exp(-((xx - lx) ** 2 + (yy - ly) ** 2) / width**2)
        full = np.asarray(cv2.resize(light, (nx, ny), interpolation=cv2.INTER_LINEAR))
        tex *= np.clip(full, 0.5, 1.25)[..., None]
    return np.clip(tex, 0, 255).astype(np.uint8)


def _draw_walls(
    walls: tuple[float, float, float, float], height_m: float, rng: np.random.Generator | None
) -> Uint8Array:
    wx0, wy0, wx1, wy1 = walls
    lx, ly = wx1 - wx0, wy1 - wy0
    ns = math.ceil(2.0 * (lx + ly) / WALL_RES_S_M) + 2
    nz = math.ceil(height_m / WALL_RES_Z_M) + 2
    tex = np.zeros((nz, ns, 3), dtype=np.float32)
    starts = np.array([0.0, lx, lx + ly, 2 * lx + ly, 2 * (lx + ly)]) / WALL_RES_S_M
    for side in range(4):
        a = int(starts[side])
        b = ns if side == 3 else int(starts[side + 1]) + 1  # the last wall runs to the end
        if rng is None:
            tex[:, a:b] = (200, 200, 196)
        else:
            tex[:, a:b] = _rand_colour(rng, _WALLS[rng.integers(len(_WALLS))], 8.0)
    skirting = int((0.1 if rng is None else rng.uniform(0.04, 0.2)) / WALL_RES_Z_M)
    tex[:skirting] *= 0.45
    if rng is not None:
        for _ in range(int(rng.integers(3, 14))):  # doors, banners, benches, cupboards
            s0 = int(rng.uniform(0, ns))
            width = int(rng.uniform(0.4, 3.0) / WALL_RES_S_M)
            z0 = int(rng.uniform(0.0, 0.5) * nz)
            tex[z0:, s0 : s0 + width] = tuple(float(v) for v in rng.integers(0, 256, 3))
        tex *= 1.0 + _smooth_noise(rng, (nz, ns), 16, 0.05)[..., None]
    return np.clip(cv2.GaussianBlur(tex, (3, 3), 0), 0, 255).astype(np.uint8)


def _draw_body(rows: int, cols: int, rng: np.random.Generator | None) -> Uint8Array:
    """The robot seen in the mirror's tip: lens in the middle, top plate, support rods."""
    body = np.empty((rows, cols, 3), dtype=np.float32)
    r = (np.arange(rows, dtype=np.float32) + 0.5)[:, None] / max(rows, 1)
    a = np.arange(cols, dtype=np.float32)[None, :] * (2 * np.pi / max(cols - 1, 1))
    base = 46.0 if rng is None else rng.uniform(25, 80)
    body[:] = base
    body[np.broadcast_to((r > 0.62) & (r < 0.8), (rows, cols))] = base * 1.9  # plate edge
    body[np.broadcast_to(r < 0.28, (rows, cols))] = 8.0  # the camera lens
    n_rods = 3 if rng is None else int(rng.integers(2, 5))
    phase = 0.3 if rng is None else rng.uniform(0, 2 * np.pi)
    rods = np.cos(n_rods * (a - phase)) > 0.97
    body[np.broadcast_to(rods & (r > 0.3), (rows, cols))] = 150.0
    if rng is not None:  # a cable or a sticker of some colour
        centre = rng.uniform(0, 2 * np.pi)
        patch = (np.abs(wrap_angle(a - centre)) < 0.3) & (r > 0.35) & (r < 0.6)
        body[np.broadcast_to(patch, (rows, cols))] = rng.integers(0, 256, 3)
    return np.clip(body, 0, 255).astype(np.uint8)


def _draw_background(height: int, width: int, rng: np.random.Generator | None) -> Uint8Array:
    """What the camera sees around the mirror: the dark tube and its bracket."""
    if rng is None:
        return np.full((height, width, 3), 18, dtype=np.uint8)
    bg = np.empty((height, width, 3), dtype=np.float32)
    bg[:] = rng.uniform(5, 45, 3)
    bg *= np.linspace(rng.uniform(0.6, 1.0), rng.uniform(1.0, 1.6), height, dtype=np.float32)[
        :, None, None
    ]
    for _ in range(int(rng.integers(1, 6))):  # screws, bracket edges, reflections
        p = (int(rng.integers(0, width)), int(rng.integers(0, height)))
        cv2.circle(
            bg,
            p,
            int(rng.integers(3, 30)),
            _rand_colour(rng, (int(rng.uniform(30, 160)),) * 3, 8.0),
            -1,
        )
    return np.clip(bg, 0, 255).astype(np.uint8)


def build_variant(
    fg: FieldGeometry,
    *,
    rng: np.random.Generator | None,
    res_m: float,
    camera_height_m: float,
    frame_hw: tuple[int, int],
    body_rows: int,
    polar_cols: int,
) -> SceneVariant:
    """Draw one scene; ``rng=None`` gives the plain reference scene. Takes ~0.5 s."""
    cx0, cy0, cx1, cy1 = fg.carpet
    if rng is None:
        margins = (1.5, 1.5, 1.5, 1.5)
    else:
        margins = tuple(float(m) for m in rng.uniform(0.4, 3.0, 4))  # type: ignore[assignment]
    margins = tuple(round(m / res_m) * res_m for m in margins)  # type: ignore[assignment]
    walls = (cx0 - margins[0], cy0 - margins[1], cx1 + margins[2], cy1 + margins[3])
    floor0 = _draw_floor(fg, walls, res_m, rng)
    levels = [floor0]
    for _ in range(MIP_LEVELS - 1):
        levels.append(np.asarray(cv2.pyrDown(levels[-1]), dtype=np.uint8))
    props: list[Cylinder] = []
    _x0, y0, _x1, _y1 = fg.playing_area
    for px, py in fg.goal_posts:
        back = py - fg.goal_depth_m if py <= y0 + 1e-9 else py + fg.goal_depth_m
        for qy in (py, back):
            props.append(
                Cylinder(
                    px, qy, GOAL_POST_RADIUS_M, GOAL_HEIGHT_M, (225, 225, 225), (240, 240, 240)
                )
            )
    if rng is not None:
        for _ in range(int(rng.integers(0, 9))):  # chairs, tables, boxes, a team's toolbox
            px, py = _outside_carpet_point(rng, walls, fg.carpet)
            colour = _rand_colour(rng, (90, 90, 90), 50.0)
            props.append(
                Cylinder(
                    px,
                    py,
                    float(rng.uniform(0.15, 0.5)),
                    float(rng.uniform(0.3, 1.2)),
                    colour,
                    _rand_colour(rng, colour, 30.0),
                )
            )
    return SceneVariant(
        res_m=res_m,
        origin=(walls[0], walls[1]),
        floor=tuple(levels),
        walls=walls,
        wall_tex=_draw_walls(walls, camera_height_m, rng),
        props=tuple(props),
        body=_draw_body(body_rows, polar_cols, rng),
        rim=(30, 30, 30) if rng is None else _rand_colour(rng, (40, 40, 40), 12.0),
        background=_draw_background(frame_hw[0], frame_hw[1], rng),
    )
