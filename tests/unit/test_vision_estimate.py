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


def test_calibrated_floor_covers_95_percent_and_tracks_noise() -> None:
    from robotd.vision.estimate import CHI2_2DOF_95, calibrate_floor

    rng = np.random.default_rng(0)
    n = 2000
    xy = np.stack([rng.uniform(0, G.width_m, n), rng.uniform(0, G.height_m, n)], axis=1)
    cells = G.cells_of(xy[:, 0], xy[:, 1])
    probs = np.zeros((n, G.n_cells))
    probs[np.arange(n), cells] = 1.0  # certain of the cell: the error is the in-cell offset
    floor = calibrate_floor(probs, xy, G)
    conv = ProbabilityToPosition(G, floor_m2=floor)
    _, est, cov = conv.batch(probs)
    d = est - xy
    nees = np.einsum("ni,nij,nj->n", d, np.linalg.inv(cov), d)
    assert (nees <= CHI2_2DOF_95).mean() == pytest.approx(0.95, abs=0.01)
    # Uniform offsets in a 0.75 m cell: 95 % within |d| ≈ 0.48 m -> floor ≈ 0.48²/5.99.
    assert 0.02 < floor < 0.06
    # Exact positions need (almost) no floor.
    probs_exact = probs.copy()
    near = calibrate_floor(probs_exact, np.asarray(G.centers()[cells]), G)
    assert near < 1e-4
    with pytest.raises(ValueError, match="floor"):
        ProbabilityToPosition(G, floor_m2=0.0)
