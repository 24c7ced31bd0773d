"""From the CNN's class probabilities to the measurement the EKF fuses.

The CNN's output is a mixture: most of the time the robot is in (or next to) the arg-max
cell, and now and then the network is simply wrong (a mirror cell, a far cell). An EKF
cannot carry a mixture, so it fuses the *local mode* and lets the Mahalanobis gate throw
out the fixes whose mode is wrong:

- ``xy``: the probability-weighted mean of the cell centres in the 3 x 3 neighbourhood of
  the arg-max cell (the same as :class:`robotd.vision.estimate.ProbabilityToPosition`);
- ``cov``: the spread of that neighbourhood's probabilities about ``xy`` plus the
  variance of a uniform position inside a cell (cell²/12 per axis);
- ``p_local``: the probability mass of the neighbourhood.

The vision module's own ``cov`` is the second moment of the *whole* distribution, which
is the right answer to "how far off might this be", but as an EKF measurement noise it
widens every fix by the far mass (0.1 of mass spread over the field adds ~1.5 m²), so the
gate would pass wrong cells and the right ones would barely correct drift. Far mass is
the gate's business; ``p_local`` below ``min_p_local`` marks a fix not worth using.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from robotd.field import Grid

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class CellFix:
    """A CNN fix for the EKF: ``xy`` (m, frame F), ``cov`` (2x2 m²), arg-max ``cell`` and
    the probability mass ``p_local`` of its 3 x 3 neighbourhood."""

    xy: FloatArray
    cov: FloatArray
    cell: int
    p_local: float


class CellFixer:
    """Vectorised local-mode fixes on ``grid`` (default: the paper's 9 x 12 grid)."""

    def __init__(self, grid: Grid | None = None) -> None:
        self.grid = grid or Grid()
        self.centers = self.grid.centers()
        n = self.grid.n_cells
        rows, cols = np.divmod(np.arange(n), self.grid.cols)
        self._neighbour = (np.abs(rows[:, None] - rows[None, :]) <= 1) & (
            np.abs(cols[:, None] - cols[None, :]) <= 1
        )
        self._cell_var = self.grid.cell_m**2 / 12.0

    def __call__(self, probs: npt.ArrayLike) -> CellFix:
        """The fix for one probability vector (n_cells,).

        Raises ValueError for the wrong number of probabilities or an all-zero vector.
        """
        p = np.clip(np.asarray(probs, dtype=np.float64).reshape(-1), 0.0, None)
        if p.size != self.grid.n_cells:
            raise ValueError(f"expected {self.grid.n_cells} class probabilities, got {p.size}")
        total = float(p.sum())
        if not total > 0:
            raise ValueError("class probabilities sum to zero: not a CNN output")
        p = p / total
        cell = int(np.argmax(p))
        mask = self._neighbour[cell]
        local = p[mask]
        mass = float(local.sum())
        w = local / mass
        c = self.centers[mask]
        xy = w @ c
        d = c - xy
        cov = (w[:, None] * d).T @ d + self._cell_var * np.eye(2)
        return CellFix(xy=xy, cov=cov, cell=cell, p_local=mass)


# Variance (m²) of a fix along an axis it says nothing about: 10 m std, no pull at all.
OPEN_AXIS_VAR_M2 = 100.0


def open_at_grid_edge(
    fix: CellFix,
    grid: Grid,
    est_xy: tuple[float, float],
) -> CellFix:
    """The fix with the axes it cannot tell opened, when its cell lies on the grid's edge.

    The network names a cell, and the local mode is a mean of cell centres, so a fix never
    lies nearer the grid's edge than half a cell: a robot in an outer cell, or on the
    carpet beyond it, reads as that cell's centre or inside it, up to 0.5 m short. So
    where the arg-max cell is in the outer column (row) and the filter's estimate ``est_xy``
    (m, frame F, at the capture time) lies further out than the fix, the fix only says
    "this far out or further", which the estimate already satisfies: along that axis the
    measurement becomes the estimate itself with OPEN_AXIS_VAR_M2 (no pull, no residual for
    the gate or the kidnap test), and the other axis is fused as before.

    """
    col, row = fix.cell % grid.cols, fix.cell // grid.cols
    outer = ((col == 0, col == grid.cols - 1), (row == 0, row == grid.rows - 1))
    xy, cov = fix.xy.copy(), fix.cov.copy()
    opened = False
    for axis, (low, high) in enumerate(outer):
        beyond = est_xy[axis] - xy[axis]
        if (low and beyond < 0) or (high and beyond > 0):
            xy[axis] = est_xy[axis]
            cov[axis, :] = cov[:, axis] = 0.0
            cov[axis, axis] = OPEN_AXIS_VAR_M2
            opened = True
    if not opened:
        return fix
    return CellFix(xy=xy, cov=cov, cell=fix.cell, p_local=fix.p_local)
