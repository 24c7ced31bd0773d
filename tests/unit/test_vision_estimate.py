"""Probabilities -> position and covariance: sub-cell mean, honest spread, mirror modes."""

from __future__ import annotations

import numpy as np
import pytest

from robotd.field import Grid
from robotd.vision.estimate import ProbabilityToPosition

G = Grid()
CELL_VAR = 0.75**2 / 12


def onehot(cell: int) -> np.ndarray:
    p = np.zeros(G.n_cells)
    p[cell] = 1.0
    return p


def test_certain_cell_gives_its_centre_and_within_cell_variance() -> None:
    est = ProbabilityToPosition(G)(onehot(40))
    assert est.cell == 40 and est.p == 1.0
    assert est.xy == pytest.approx(G.cell_center(40))
    assert est.cov == pytest.approx(CELL_VAR * np.eye(2))


def test_split_between_neighbours_lands_on_the_border() -> None:
    p = onehot(40) * 0.5 + onehot(41) * 0.5
    est = ProbabilityToPosition(G)(p)
    assert est.xy[0] == pytest.approx((G.cell_center(40)[0] + G.cell_center(41)[0]) / 2)
    assert est.cov[0, 0] == pytest.approx(0.25 * 0.75**2 + CELL_VAR)  # Bernoulli spread
    assert est.cov[1, 1] == pytest.approx(CELL_VAR)


def test_mirror_mass_inflates_covariance_but_does_not_move_the_mode() -> None:
    cell = 10
    far = G.mirror_cells(cell)["xy"]
    p = onehot(cell) * 0.7 + onehot(far) * 0.3
    est = ProbabilityToPosition(G)(p)
    assert est.cell == cell
    assert est.xy == pytest.approx(G.cell_center(cell))  # not half-way across the field
    d = np.subtract(G.cell_center(far), G.cell_center(cell))
    assert est.cov == pytest.approx(0.3 * np.outer(d, d) + CELL_VAR * np.eye(2))
    # The plain weighted mean would sit between the modes; ours stays at the local one.
    naive = p @ G.centers()
    assert np.hypot(*(naive - est.xy)) > 1.0


def test_batch_matches_single_and_normalises() -> None:
    rng = np.random.default_rng(3)
    probs = rng.random((5, G.n_cells)) ** 8
    conv = ProbabilityToPosition(G)
    cells, xy, cov = conv.batch(probs * 3.0)  # unnormalised input is normalised
    for i in range(5):
        one = conv(probs[i])
        assert cells[i] == one.cell
        assert xy[i] == pytest.approx(one.xy)
        assert cov[i] == pytest.approx(one.cov)
        assert np.all(np.linalg.eigvalsh(cov[i]) > 0)


def test_wrong_length_raises() -> None:
    with pytest.raises(ValueError, match="108"):
        ProbabilityToPosition(G).batch(np.ones(10))
