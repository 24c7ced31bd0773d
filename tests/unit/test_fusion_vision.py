"""CellFixer: the local mode of the CNN's probabilities, and what the EKF does with it."""

from __future__ import annotations

import numpy as np
import pytest

from robotd.config.schema import Config
from robotd.field import CELL_M, Grid
from robotd.fusion import PoseEkf
from robotd.fusion.vision import CellFixer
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
