"""The 108-cell grid, the paper's literal eq. 13-15, and the field markings."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from robotd.field import Grid, field_preset, krsbi_field, paper_class_to_xy, paper_xy_to_class

grid = Grid()


def test_grid_shape_and_corners() -> None:
    assert grid.n_cells == 108
    assert (grid.width_m, grid.height_m) == (6.75, 9.0)
    assert grid.cell_of(0.0, 0.0) == 0
    assert grid.cell_of(6.75, 9.0) == 107  # the far edges belong to the last cell
    assert grid.cell_of(0.8, 0.1) == 1
    assert grid.cell_of(0.1, 0.8) == 9
    assert grid.cell_center(0) == (0.375, 0.375)
    assert grid.cell_center(107) == (6.375, 8.625)


@pytest.mark.parametrize(("x", "y"), [(-0.01, 1.0), (1.0, -0.01), (6.76, 1.0), (1.0, 9.01)])
def test_off_grid_is_value_error(x: float, y: float) -> None:
    with pytest.raises(ValueError, match="off the 9x12 grid"):
        grid.cell_of(x, y)


@pytest.mark.parametrize("cell", [-1, 108, 1.5, True])
def test_bad_cell_numbers(cell: object) -> None:
    with pytest.raises(ValueError):
        grid.cell_center(cell)  # type: ignore[arg-type]


@given(st.integers(0, 107))
def test_cell_of_center_round_trips(cell: int) -> None:
    assert grid.cell_of(*grid.cell_center(cell)) == cell


def test_vectorised_cells_agree() -> None:
    rng = np.random.default_rng(3)
    xs, ys = rng.uniform(0, 6.75, 500), rng.uniform(0, 9.0, 500)
    assert list(grid.cells_of(xs, ys)) == [grid.cell_of(x, y) for x, y in zip(xs, ys, strict=True)]
    assert grid.cells_of([-1.0], [1.0])[0] == -1


def test_mirror_cells() -> None:
    assert grid.mirror_cells(0) == {"x": 8, "y": 99, "xy": 107}
    assert grid.mirror_cells(49)["xy"] == 58


@given(st.integers(0, 107))
def test_paper_equations_invert_at_their_reference_points(cell: int) -> None:
    assert paper_xy_to_class(*paper_class_to_xy(cell)) == cell


def test_paper_eq13_has_no_half_cell_on_x() -> None:
    x, y = paper_class_to_xy(10)  # row 1, col 1
    assert (x, y) == pytest.approx((0.75, 1.125))
    cx, cy = grid.cell_center(10)
    assert x == pytest.approx(cx - 0.375) and y == pytest.approx(cy)


def test_where_literal_eq15_and_the_clean_grid_differ() -> None:
    """At the centre of every cell, the clean grid is right by construction; eq. 15 is not.

    (y - 37.5)/75 * 9 is not floored before the column is added, so half a row of
    y leaks 4.5 columns into the class. The literal equation returns the clean cell at
    the row's reference line only.
    """
    agree, differ = [], []
    for cell in range(108):
        cx, cy = grid.cell_center(cell)
        try:
            literal = paper_xy_to_class(cx, cy)
        except ValueError:
            differ.append(cell)
            continue
        (agree if literal == cell else differ).append(cell)
    # At the cell centre y equals eq. 14's y, so only the x half-cell matters: x/75 adds 0.5,
    # which the floor discards; the two agree at every centre.
    assert agree == list(range(108))
    # Off the reference line they part: a point a quarter cell above the centre of cell 10.
    x, y = grid.cell_center(10)
    assert grid.cell_of(x, y + 0.1875) == 10
    assert paper_xy_to_class(x, y + 0.1875) == 12
    # and below the first reference line eq. 15 leaves the class range entirely.
    with pytest.raises(ValueError, match=r"outside 0\.\.107"):
        paper_xy_to_class(0.1, 0.1)


def test_field_markings_distance() -> None:
    f = krsbi_field()
    cx, cy = f.center
    assert (cx, cy) == pytest.approx((3.375, 4.5))
    d = f.distance_to_lines(
        np.array([cx, cx + 1.0, cx + 0.5]), np.array([cy, cy + 0.0001, cy + 0.3])
    )
    assert d[0] == pytest.approx(0.0)  # centre spot / halfway line
    assert d[1] == pytest.approx(0.0, abs=1e-3)  # on the centre circle and halfway line
    assert d[2] == pytest.approx(min(0.3, abs(math.hypot(0.5, 0.3) - 1.0)), abs=1e-9)
    assert f.on_carpet(-0.5, 0.0) and not f.on_carpet(-2.0, 0.0)


def test_corner_arc_only_sweeps_inside_the_field() -> None:
    f = krsbi_field()
    x0, y0, _, _ = f.playing_area
    # 0.5 m from the corner, inside the field: on the corner arc.
    assert f.distance_to_lines(x0 + 0.3536, y0 + 0.3536) < 0.01
    # 0.5 m from the corner outside the field (behind the goal line): not on the arc.
    assert f.distance_to_lines(x0 - 0.3536, y0 - 0.3536) > 0.3


def test_presets() -> None:
    assert field_preset("msl").playing_area == (0.0, 0.0, 12.0, 18.0)
    with pytest.raises(ValueError, match="choose one of"):
        field_preset("nope")
