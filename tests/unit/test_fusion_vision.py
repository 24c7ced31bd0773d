"""CellFixer: the local mode of the CNN's probabilities, and what the EKF does with it."""

from __future__ import annotations

import numpy as np
import pytest

from robotd.config import load_config
from robotd.config.schema import Config
from robotd.field import CELL_M, Grid
from robotd.fusion import PoseEkf
from robotd.fusion.vision import OPEN_AXIS_VAR_M2, CellFixer, open_at_grid_edge
from robotd.vision.estimate import ProbabilityToPosition

GRID = Grid()


def probs_with(cells: dict[int, float], floor: float = 0.0) -> np.ndarray:
    p = np.full(GRID.n_cells, floor)
    for c, v in cells.items():
        p[c] = v
    return p / p.sum()


def test_certain_cell_gives_its_centre_and_the_quantisation_variance() -> None:
    fix = CellFixer()(probs_with({40: 1.0}))
    assert fix.cell == 40
    np.testing.assert_allclose(fix.xy, GRID.cell_center(40))
    np.testing.assert_allclose(fix.cov, np.eye(2) * CELL_M**2 / 12)
    assert fix.p_local == pytest.approx(1.0)


def test_split_between_neighbours_moves_the_mean_and_widens_along_the_split() -> None:
    fix = CellFixer()(probs_with({40: 0.5, 41: 0.5}))  # 41 is the next column (+x)
    cx = (GRID.cell_center(40)[0] + GRID.cell_center(41)[0]) / 2
    assert fix.xy[0] == pytest.approx(cx)
    assert fix.cov[0, 0] > fix.cov[1, 1]


def test_far_mass_does_not_widen_the_local_covariance_but_lowers_p_local() -> None:
    # 40 % of the mass on the mirror cell: the vision module's full second moment blows up
    # (m² of spread), the local one stays cell-sized and p_local says how sure it is.
    p = probs_with({40: 0.6, 107 - 40: 0.4})
    local = CellFixer()(p)
    full = ProbabilityToPosition(GRID)(p)
    np.testing.assert_allclose(local.xy, full.xy)
    assert np.trace(full.cov) > 10 * np.trace(local.cov)
    assert local.p_local == pytest.approx(0.6)


def test_bad_probabilities_raise() -> None:
    with pytest.raises(ValueError, match="108"):
        CellFixer()(np.ones(10))
    with pytest.raises(ValueError, match="zero"):
        CellFixer()(np.zeros(108))


def test_ekf_refuses_unsure_results_and_gates_wrong_cells() -> None:
    ekf = PoseEkf.from_config(Config())
    x, y = GRID.cell_center(40)
    ekf.set_pose(0, x, y, 0.0)
    assert ekf.update_cnn(1_000_000, probs_with({40: 0.9}, floor=0.001))
    assert not ekf.update_cnn(2_000_000, probs_with({40: 0.2}, floor=0.0075))  # p_local < 0.3
    assert ekf.stats.unsure == 1
    assert not ekf.update_cnn(3_000_000, probs_with({107 - 40: 0.9}, floor=0.001))  # mirror cell
    assert ekf.stats.rejected["cnn"] == 2
    e = ekf.estimate()
    assert np.hypot(e.x - x, e.y - y) < 0.05


def test_a_fix_at_the_grid_edge_says_nothing_about_how_far_out() -> None:
    fixer = CellFixer()
    edge = 4 * GRID.cols + GRID.cols - 1  # row 4, the outer column at +x
    fix = fixer(probs_with({edge: 1.0}))
    cx, cy = GRID.cell_center(edge)
    out = open_at_grid_edge(fix, GRID, (cx + 0.3, cy + 0.1))  # the filter: further out
    assert out.xy[0] == pytest.approx(cx + 0.3) and out.xy[1] == pytest.approx(cy)
    assert out.cov[0, 0] == OPEN_AXIS_VAR_M2 and out.cov[0, 1] == out.cov[1, 0] == 0.0
    assert out.cov[1, 1] == pytest.approx(fix.cov[1, 1])
    assert open_at_grid_edge(fix, GRID, (cx - 0.1, cy)) is fix  # inside it: a normal fix
    interior = fixer(probs_with({40: 1.0}))
    assert open_at_grid_edge(interior, GRID, (20.0, 20.0)) is interior
    corner = fixer(probs_with({0: 1.0}))  # both axes at the origin's corner
    both = open_at_grid_edge(corner, GRID, (-0.2, -0.1))
    np.testing.assert_allclose(both.xy, (-0.2, -0.1))
    np.testing.assert_allclose(both.cov, np.eye(2) * OPEN_AXIS_VAR_M2)


def _edge_run(
    start_x: float, *overrides: str, x_sigma: float | None = None
) -> tuple[PoseEkf, float, float]:
    """A standing robot at ``start_x`` in row 4, 0.2 m off the row's centre, given ten
    certain fixes of that row's outer +x cell; (filter, x, y) after."""
    ekf = PoseEkf.from_config(load_config(None, overrides=list(overrides)))
    edge = 4 * GRID.cols + GRID.cols - 1
    _cx, cy = GRID.cell_center(edge)
    ekf.set_pose(0, start_x, cy + 0.2, 0.0)
    ekf._kalman.P[1, 1] = 0.3**2  # unsure along the row, sure along x (unless x_sigma)
    if x_sigma is not None:
        ekf._kalman.P[0, 0] = x_sigma**2
    for k in range(1, 11):
        for j in range(10):  # the wheels say it stands (100 Hz)
            ekf.update_odometry(k * 100_000_000 - 90_000_000 + j * 10_000_000, 0.0, 0.0, 0.0)
        ekf.update_cnn(k * 100_000_000, probs_with({edge: 1.0}))
    e = ekf.estimate()
    return ekf, e.x, e.y - cy


def test_ekf_keeps_a_robot_beyond_the_outer_cells_where_it_is() -> None:
    # 0.25 m beyond the outer cells' centres (the grid ends 0.375 m beyond them)
    cx = GRID.cell_center(4 * GRID.cols + GRID.cols - 1)[0]
    ekf, x, dy = _edge_run(cx + 0.25)
    assert x == pytest.approx(cx + 0.25, abs=0.01)  # not pulled in
    assert dy < 0.1  # the other axis still corrected
    assert ekf.stats.edge_opened == 10 and ekf.stats.accepted["cnn"] == 10
    _ekf, x_old, _dy = _edge_run(cx + 0.25, "fusion.vision_open_edges=false", x_sigma=0.3)
    assert x_old < cx + 0.15  # the old way: dragged towards the cell's centre
    _ekf, x_in, _dy = _edge_run(cx - 0.25, x_sigma=0.3)  # inside the centre: pulled out to it
    assert x_in > cx - 0.15
