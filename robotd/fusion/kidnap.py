"""Kidnapped-robot detection: vision that disagrees with the filter persistently and consistently.

A single wrong CNN cell is an outlier (the gate rejects it); a robot that was picked up
and put down elsewhere makes *every* fix disagree, and by the *same* offset, once the
motion since each capture is accounted for. The detector therefore watches the
residuals ``z - h(x)`` of position fixes, each taken at the fix's own capture time
against the odometry-propagated state (so robot motion cancels out), and declares a
kidnapping when, among the last ``ceil(min_rejects / reject_frac)`` fixes (none older
than ``window_s``):

- at least ``min_rejects`` were rejected by the gate (so at least ``reject_frac`` of
  them), and
- the rejected residuals agree with each other: their median absolute deviation from
  the median is below ``spread_m`` in both axes.

Scattered outliers fail the last test; a kidnapping passes both after about
``min_rejects`` fixes (0.6 s at 10 Hz with the defaults). The answer is the median offset, which the filter adds to its
position (and inflates the position covariance).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class KidnapVerdict:
    """A detected kidnapping: position offset (m, field frame) to add, and its evidence."""

    offset_xy: tuple[float, float]
    n_rejected: int
    n_total: int
    spread_m: float


class KidnapDetector:
    """Sliding-window test over vision residuals (see the module docstring).

    Args:
        window_s: the oldest fix considered (s before the newest).
        min_rejects: rejected fixes needed inside the window.
        reject_frac: minimum share of rejected fixes among the fixes considered.
        spread_m: maximum median absolute deviation (m) of the rejected residuals.
    """

    def __init__(
        self, *, window_s: float, min_rejects: int, reject_frac: float, spread_m: float
    ) -> None:
        if window_s <= 0 or min_rejects < 2 or not 0.0 <= reject_frac <= 1.0 or spread_m <= 0:
            raise ValueError(
                "kidnap detector needs window_s > 0, min_rejects >= 2, 0 <= reject_frac <= 1, "
                f"spread_m > 0; got {window_s}, {min_rejects}, {reject_frac}, {spread_m}"
            )
        self.window_ns = int(window_s * 1e9)
        self.min_rejects = min_rejects
        self.reject_frac = reject_frac
        self.spread_m = spread_m
        self.n_recent = math.ceil(min_rejects / max(reject_frac, 1e-9))
        self._log: deque[tuple[int, bool, float, float]] = deque(maxlen=self.n_recent)

    def reset(self) -> None:
        """Forget the window (after a re-initialisation or ``set_pose``)."""
        self._log.clear()

    def observe(self, t_ns: int, residual_xy: FloatArray, accepted: bool) -> KidnapVerdict | None:
        """Record one position fix's residual (m) at capture time ``t_ns``; a verdict or None."""
        self._log.append((t_ns, accepted, float(residual_xy[0]), float(residual_xy[1])))
        newest = max(t_ns, self._log[-1][0])
        while self._log and self._log[0][0] < newest - self.window_ns:
            self._log.popleft()
        if accepted:
            return None
        rejected = [(rx, ry) for _, ok, rx, ry in self._log if not ok]
        n_rej, n_all = len(rejected), len(self._log)
        if n_rej < self.min_rejects:
            return None
        r = np.asarray(rejected)
        med = np.median(r, axis=0)
        mad = np.median(np.abs(r - med), axis=0)
        spread = float(mad.max())
        if spread > self.spread_m:
            return None
        return KidnapVerdict(
            offset_xy=(float(med[0]), float(med[1])),
            n_rejected=n_rej,
            n_total=n_all,
            spread_m=spread,
        )
