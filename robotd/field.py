"""Field geometry, markings and the paper's 108-cell grid (Dikairono et al. 2020, eq. 13-15).

Frame F (what the paper's eq. 13-15 imply; every module uses it): origin at the field
corner of cell 0, x_f across the 9 columns of cells, y_f along the 12 rows, metres. Cells
are 0.75 m squares: ``class = row * 9 + col``.

The grid covers 6.75 m x 9 m. The paper's national wheeled-soccer field has a
6 m x 9 m playing area; we centre it on the grid (x_f from 0.375 to 6.375 m),
with 1 m of carpet around it. The paper gives no marking dimensions; ours are
scaled from the RoboCup MSL rules and marked as approximate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Final

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

CELL_M: Final = 0.75
GRID_COLS: Final = 9
GRID_ROWS: Final = 12


@dataclass(frozen=True)
class Segment:
    """A straight line marking from (x0, y0) to (x1, y1), metres, frame F."""

    x0: float
    y0: float
    x1: float
    y1: float


@dataclass(frozen=True)
class Arc:
    """A circular marking: centre, radius (m), from start to end angle (rad, CCW from +x_f)."""

    cx: float
    cy: float
    radius: float
    start: float = 0.0
    end: float = 2.0 * math.pi


@dataclass(frozen=True)
class FieldGeometry:
    """One field: the carpet, the white markings and the goals, all in frame F (metres)."""

    name: str
    carpet: tuple[float, float, float, float]  # x_min, y_min, x_max, y_max
    playing_area: tuple[float, float, float, float]
    line_width_m: float
    segments: tuple[Segment, ...]
    arcs: tuple[Arc, ...]
    penalty_marks: tuple[tuple[float, float], ...]
    goal_width_m: float
    goal_depth_m: float
    notes: str = ""
    goal_posts: tuple[tuple[float, float], ...] = field(default=())

    @property
    def center(self) -> tuple[float, float]:
        """The centre spot (m)."""
        x0, y0, x1, y1 = self.playing_area
        return ((x0 + x1) / 2.0, (y0 + y1) / 2.0)

    def distance_to_lines(self, x: npt.ArrayLike, y: npt.ArrayLike) -> FloatArray:
        """Distance (m) from each ground point to the nearest marking's centre line.

        Vectorised over any array shape; penalty marks count as points. The renderer
        paints white where this is below half the line width.
        """
        px = np.asarray(x, dtype=np.float64)
        py = np.asarray(y, dtype=np.float64)
        best = np.full(np.broadcast(px, py).shape, np.inf)
        for s in self.segments:
            dx, dy = s.x1 - s.x0, s.y1 - s.y0
            length2 = dx * dx + dy * dy
            t = np.clip(((px - s.x0) * dx + (py - s.y0) * dy) / length2, 0.0, 1.0)
            d = np.hypot(px - (s.x0 + t * dx), py - (s.y0 + t * dy))
            np.minimum(best, d, out=best)
        for a in self.arcs:
            rx, ry = px - a.cx, py - a.cy
            ring = np.abs(np.hypot(rx, ry) - a.radius)
            if a.end - a.start < 2.0 * math.pi - 1e-9:
                ang = np.mod(np.arctan2(ry, rx) - a.start, 2.0 * math.pi)
                inside = ang <= (a.end - a.start)
                # Outside the arc's sweep the nearest point is one of its end points.
                ex0, ey0 = a.cx + a.radius * math.cos(a.start), a.cy + a.radius * math.sin(a.start)
                ex1, ey1 = a.cx + a.radius * math.cos(a.end), a.cy + a.radius * math.sin(a.end)
                ends = np.minimum(np.hypot(px - ex0, py - ey0), np.hypot(px - ex1, py - ey1))
                ring = np.where(inside, ring, ends)
            np.minimum(best, ring, out=best)
        for mx, my in self.penalty_marks:
            np.minimum(best, np.hypot(px - mx, py - my), out=best)
        return best

    def on_carpet(self, x: npt.ArrayLike, y: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """True where a ground point (m) lies on the green carpet."""
        x0, y0, x1, y1 = self.carpet
        px, py = np.asarray(x), np.asarray(y)
        return (px >= x0) & (px <= x1) & (py >= y0) & (py <= y1)


def _rect(x0: float, y0: float, x1: float, y1: float) -> list[Segment]:
    return [
        Segment(x0, y0, x1, y0),
        Segment(x1, y0, x1, y1),
        Segment(x1, y1, x0, y1),
        Segment(x0, y1, x0, y0),
    ]


def _soccer_field(
    name: str,
    *,
    origin: tuple[float, float],
    width: float,
    length: float,
    margin: float,
    center_radius: float,
    goal_area: tuple[float, float],
    penalty_area: tuple[float, float],
    penalty_mark_m: float,
    goal_width: float,
    corner_radius: float,
    line_width: float,
    notes: str,
) -> FieldGeometry:
    """Build a field whose goals sit on the two short sides (y_f = ends).

    ``goal_area`` and ``penalty_area`` are (width across x_f, depth along y_f), metres.
    """
    ox, oy = origin
    x0, y0, x1, y1 = ox, oy, ox + width, oy + length
    cx, cy = (x0 + x1) / 2.0, (y0 + y1) / 2.0
    segs = _rect(x0, y0, x1, y1)
    segs.append(Segment(x0, cy, x1, cy))  # halfway line
    for gy, sign in ((y0, 1.0), (y1, -1.0)):
        for w, d in (goal_area, penalty_area):
            ax0, ax1 = cx - w / 2.0, cx + w / 2.0
            ay = gy + sign * d
            segs += [
                Segment(ax0, gy, ax0, ay),
                Segment(ax0, ay, ax1, ay),
                Segment(ax1, ay, ax1, gy),
            ]
    arcs = [Arc(cx, cy, center_radius)]
    half = math.pi / 2.0
    arcs += [
        Arc(x0, y0, corner_radius, 0.0, half),
        Arc(x1, y0, corner_radius, half, 2 * half),
        Arc(x1, y1, corner_radius, 2 * half, 3 * half),
        Arc(x0, y1, corner_radius, 3 * half, 4 * half),
    ]
    marks = ((cx, y0 + penalty_mark_m), (cx, y1 - penalty_mark_m), (cx, cy))
    posts = (
        (cx - goal_width / 2, y0),
        (cx + goal_width / 2, y0),
        (cx - goal_width / 2, y1),
        (cx + goal_width / 2, y1),
    )
    return FieldGeometry(
        name=name,
        carpet=(x0 - margin, y0 - margin, x1 + margin, y1 + margin),
        playing_area=(x0, y0, x1, y1),
        line_width_m=line_width,
        segments=tuple(segs),
        arcs=tuple(arcs),
        penalty_marks=marks,
        goal_width_m=goal_width,
        goal_depth_m=0.5,
        notes=notes,
        goal_posts=posts,
    )


def krsbi_field() -> FieldGeometry:
    """The paper's national wheeled-soccer field: 6 m x 9 m playing area on the 108-cell grid."""
    return _soccer_field(
        "krsbi",
        origin=((GRID_COLS * CELL_M - 6.0) / 2.0, 0.0),
        width=6.0,
        length=9.0,
        margin=1.0,
        center_radius=1.0,
        goal_area=(2.5, 0.5),
        penalty_area=(4.0, 1.5),
        penalty_mark_m=2.0,
        goal_width=2.0,
        corner_radius=0.5,
        line_width=0.08,
        notes="6 x 9 m playing area (the paper); marking sizes scaled from MSL, approximate.",
    )


def msl_field() -> FieldGeometry:
    """RoboCup MSL field, 12 m x 18 m playing area (rules 2024), origin at its corner."""
    return _soccer_field(
        "msl",
        origin=(0.0, 0.0),
        width=12.0,
        length=18.0,
        margin=1.0,
        center_radius=2.0,
        goal_area=(3.5, 0.75),
        penalty_area=(6.5, 2.25),
        penalty_mark_m=3.0,
        goal_width=2.0,
        corner_radius=0.75,
        line_width=0.125,
        notes="RoboCup MSL, 18 x 12 m playing area.",
    )


FIELD_PRESETS: Final = {"krsbi": krsbi_field, "msl": msl_field}


def field_preset(name: str) -> FieldGeometry:
    """The named field; raises ValueError naming the presets that exist."""
    try:
        return FIELD_PRESETS[name]()
    except KeyError:
        raise ValueError(
            f"unknown field preset {name!r}; choose one of {sorted(FIELD_PRESETS)}"
        ) from None


@dataclass(frozen=True)
class Grid:
    """The paper's classification grid: ``cols`` x ``rows`` cells of ``cell_m`` metres.

    Cell numbers run row by row from the corner at the origin of frame F:
    ``cell = row * cols + col``; the centre of a cell is ``((col + 0.5), (row + 0.5)) * cell_m``.
    The far edges belong to the last column / row, so every point of the closed
    rectangle [0, width] x [0, height] has a cell.
    """

    cols: int = GRID_COLS
    rows: int = GRID_ROWS
    cell_m: float = CELL_M

    def __post_init__(self) -> None:
        if self.cols < 1 or self.rows < 1 or not self.cell_m > 0:
            raise ValueError(
                f"Grid needs cols >= 1, rows >= 1 and cell_m > 0; got {self.cols}, "
                f"{self.rows}, {self.cell_m}"
            )

    @property
    def n_cells(self) -> int:
        """Number of cells (108 for the paper's grid)."""
        return self.cols * self.rows

    @property
    def width_m(self) -> float:
        """Extent along x_f (m)."""
        return self.cols * self.cell_m

    @property
    def height_m(self) -> float:
        """Extent along y_f (m)."""
        return self.rows * self.cell_m

    def cell_of(self, x: float, y: float) -> int:
        """The cell containing the point (x, y) in metres; ValueError off the grid."""
        fx, fy = float(x), float(y)
        if not (0.0 <= fx <= self.width_m and 0.0 <= fy <= self.height_m):
            raise ValueError(
                f"point ({fx:.3f}, {fy:.3f}) m is off the {self.cols}x{self.rows} grid "
                f"[0, {self.width_m}] x [0, {self.height_m}] m"
            )
        col = min(int(fx // self.cell_m), self.cols - 1)
        row = min(int(fy // self.cell_m), self.rows - 1)
        return row * self.cols + col

    def cells_of(self, x: npt.ArrayLike, y: npt.ArrayLike) -> npt.NDArray[np.int64]:
        """Vectorised :meth:`cell_of` (points off the grid give -1, not an error)."""
        px, py = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        col = np.minimum((px // self.cell_m).astype(np.int64), self.cols - 1)
        row = np.minimum((py // self.cell_m).astype(np.int64), self.rows - 1)
        ok = (px >= 0) & (px <= self.width_m) & (py >= 0) & (py <= self.height_m)
        return np.where(ok, row * self.cols + col, -1)

    def _check_cell(self, cell: int) -> int:
        if isinstance(cell, bool) or not isinstance(cell, int | np.integer):
            raise ValueError(f"cell must be an integer, got {cell!r}")
        c = int(cell)
        if not 0 <= c < self.n_cells:
            raise ValueError(f"cell {c} is outside 0..{self.n_cells - 1}")
        return c

    def cell_center(self, cell: int) -> tuple[float, float]:
        """Centre (x, y) of a cell, metres; ValueError for a cell number off the grid."""
        c = self._check_cell(cell)
        row, col = divmod(c, self.cols)
        return ((col + 0.5) * self.cell_m, (row + 0.5) * self.cell_m)

    def centers(self) -> FloatArray:
        """All cell centres as an (n_cells, 2) array, metres, in cell order."""
        idx = np.arange(self.n_cells)
        return np.stack(
            [(idx % self.cols + 0.5) * self.cell_m, (idx // self.cols + 0.5) * self.cell_m], axis=1
        )

    def mirror_cells(self, cell: int) -> dict[str, int]:
        """The cells that look alike under the field's symmetry (the paper's quadrant problem).

        Keys: ``"x"`` (reflected across the line x = width/2), ``"y"`` (across y = height/2)
        and ``"xy"`` (point reflection through the centre spot).
        """
        c = self._check_cell(cell)
        row, col = divmod(c, self.cols)
        mc, mr = self.cols - 1 - col, self.rows - 1 - row
        return {"x": row * self.cols + mc, "y": mr * self.cols + col, "xy": mr * self.cols + mc}


# --- The paper's equations, literally (Dikairono et al. 2020, sections 3.5 and 4.2) -------

_PAPER_CELL_CM: Final = 75.0
_PAPER_HALF_CM: Final = 37.5


def paper_class_to_xy(cell: int) -> tuple[float, float]:
    """Eq. 13-14 as printed, metres: x = (class mod 9)*75 cm, y = floor(class/9)*75 + 37.5 cm.

    Note the quirk: x has no half-cell offset, so x is the cell's left edge, not its centre.
    """
    c = Grid()._check_cell(cell)
    x_cm = (c % GRID_COLS) * _PAPER_CELL_CM
    y_cm = (c // GRID_COLS) * _PAPER_CELL_CM + _PAPER_HALF_CM
    return (x_cm / 100.0, y_cm / 100.0)


def paper_xy_to_class(x: float, y: float) -> int:
    """Eq. 15 as printed: class = floor((y - 37.5)/75 * 9 + x/75), with x, y given in metres.

    It inverts eq. 13-14 at their reference points only; for a general position the
    fractional row leaks into the column. ValueError when the result is not a class 0..107.
    """
    x_cm, y_cm = float(x) * 100.0, float(y) * 100.0
    value = math.floor((y_cm - _PAPER_HALF_CM) / _PAPER_CELL_CM * GRID_COLS + x_cm / _PAPER_CELL_CM)
    if not 0 <= value < GRID_COLS * GRID_ROWS:
        raise ValueError(
            f"eq. 15 maps ({x:.3f}, {y:.3f}) m to class {value}, outside 0..{GRID_COLS * GRID_ROWS - 1}"
        )
    return value
