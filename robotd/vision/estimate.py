"""From the CNN's 108 class probabilities to a position and an honest covariance.

The paper (section 3.5) reports the arg-max cell's coordinates. For the EKF we want a
sub-cell estimate and an uncertainty that is large when the network hesitates, above all
when it splits its belief between a cell and its mirror cells (the paper's symmetry
problem), where a plain probability-weighted mean would land between two modes:

* ``xy``: the probability-weighted mean of the cell centres in the 3 x 3 neighbourhood of
  the arg-max cell (the local mode);
* ``cov``: the second moment of the whole predicted distribution about that mean,
  ``Σ_i p_i (c_i - xy)(c_i - xy)ᵀ``, plus a floor on each axis. Probability mass on far
  cells (a mirror cell 4 m away with p = 0.2 adds 0.2·16 m²) inflates it, so the EKF's
  gate rejects or down-weights such fixes instead of being dragged to the wrong half of
  the field.

The floor defaults to the variance of a uniform position inside a cell, ``cell²/12``
(right for a network trained on hard labels, whose probabilities say nothing about where
in the cell it is). A network trained on soft labels spreads its probabilities by the
sub-cell position, and that default would double-count: :func:`calibrate_floor` fits
the floor on validation frames so that 95 % of the errors fall inside the 95 % ellipse,
and the model stores it in its metadata (``cov_floor_m2``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from robotd.field import Grid

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class PositionEstimate:
    """Arg-max ``cell`` with probability ``p``; ``xy`` (m, frame F); ``cov`` (2x2, m²)."""

    cell: int
    p: float
    xy: FloatArray
    cov: FloatArray


class ProbabilityToPosition:
    """Vectorised conversion of class probabilities on ``grid`` to positions."""

    def __init__(self, grid: Grid | None = None, floor_m2: float | None = None) -> None:
        self.grid = grid or Grid()
        self.centers = self.grid.centers()  # (n, 2) m
        n = self.grid.n_cells
        rows, cols = np.divmod(np.arange(n), self.grid.cols)
        # neighbour[i, j]: cell j is within one row and one column of cell i.
        self._neighbour = (np.abs(rows[:, None] - rows[None, :]) <= 1) & (
            np.abs(cols[:, None] - cols[None, :]) <= 1
        )
        self.floor_m2 = self.grid.cell_m**2 / 12.0 if floor_m2 is None else float(floor_m2)
        if not self.floor_m2 > 0:
            raise ValueError(f"covariance floor must be > 0 m², got {floor_m2}")

    def batch(self, probs: npt.ArrayLike) -> tuple[npt.NDArray[np.int64], FloatArray, FloatArray]:
        """(cells (N,), xy (N, 2), cov (N, 2, 2)) for probabilities (N, n_cells).

        Raises ValueError if the last axis is not the grid's number of cells.
        """
        p = np.asarray(probs, dtype=np.float64)
        if p.ndim == 1:
            p = p[None, :]
        if p.shape[-1] != self.grid.n_cells:
            raise ValueError(f"expected {self.grid.n_cells} class probabilities, got {p.shape[-1]}")
        p = np.clip(p, 0.0, None)
        total = p.sum(axis=1, keepdims=True)
        p = p / np.where(total > 0, total, 1.0)
        cells = np.argmax(p, axis=1)
        local = p * self._neighbour[cells]
        w = local / np.maximum(local.sum(axis=1, keepdims=True), 1e-12)
        xy = w @ self.centers
        d = self.centers[None, :, :] - xy[:, None, :]  # (N, n, 2)
        cov = np.einsum("nk,nki,nkj->nij", p, d, d) + self.floor_m2 * np.eye(2)
        return cells.astype(np.int64), xy, cov

    def __call__(self, probs: npt.ArrayLike) -> PositionEstimate:
        """The estimate for one probability vector (n_cells,)."""
        p = np.asarray(probs, dtype=np.float64).reshape(-1)
        cells, xy, cov = self.batch(p)
        c = int(cells[0])
        return PositionEstimate(cell=c, p=float(p[c] / max(p.sum(), 1e-12)), xy=xy[0], cov=cov[0])


CHI2_2DOF_95: float = 5.991  # 95 % quantile of chi-square with 2 degrees of freedom


def calibrate_floor(
    probs: npt.ArrayLike, xy_true: npt.ArrayLike, grid: Grid, *, coverage: float = 0.95
) -> float:
    """The covariance floor (m²) at which ``coverage`` of the errors lie inside the 95 %
    ellipse (bisection on a log scale between 1e-5 and 1 m²; the share is monotonic in it).
    """
    xy = np.asarray(xy_true, dtype=np.float64)
    base = ProbabilityToPosition(grid, floor_m2=1e-12)
    _, est, cov0 = base.batch(probs)
    d = est - xy

    def inside(floor: float) -> float:
        inv = np.linalg.inv(cov0 + floor * np.eye(2))
        return float((np.einsum("ni,nij,nj->n", d, inv, d) <= CHI2_2DOF_95).mean())

    lo, hi = math.log(1e-5), math.log(1.0)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if inside(math.exp(mid)) < coverage else (lo, mid)
    return math.exp(hi)
