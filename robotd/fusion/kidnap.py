"""Kidnapped-robot detection: vision that disagrees with the filter persistently and consistently.

A single wrong CNN cell is an outlier (the gate rejects it); a robot that was picked up
and put down elsewhere — or shoved half a metre by another robot while its wheels stood
still — makes *every* fix disagree, and by the *same* offset, once the motion since each
capture is accounted for. The detector therefore watches the residuals ``z - h(x)`` of
position fixes, each taken at the fix's own capture time against the
odometry-propagated state (so robot motion cancels out). A fix *disagrees* when the
gate rejected it or its residual is at least ``min_offset_m`` along x or y. The verdict comes
when, among the last ``ceil(min_rejects / reject_frac)`` fixes (none older than
``window_s``):

- at least ``min_rejects`` disagreed (so at least ``reject_frac`` of them), and
- the disagreeing residuals agree with each other: their median absolute deviation
  from the median is below ``spread_m`` in both axes, and
- unless the offset is large (``shift_m``, a kidnapping), the disagreeing fixes came
  from more than one cell (their positions span ``min_span_m``) and agree more tightly
  (``push_spread_m``): a cell-level fix is off by the same amount for as long as the
  robot stays in one cell, so one cell's worth of consistent offset is quantisation.

One more test guards against the field's symmetry: a soccer field looks the same turned
by 180° about its centre c, and a CNN that confuses a position p with its mirror
2c − p does so for seconds on end. Such a streak is consistent too, but it fits the
mirror model z ≈ 2c − x̂ at least as well as the offset model z ≈ x̂ + Δ (the mirror
moves the opposite way to the robot); a verdict whose fixes fit the mirror model within
``mirror_tol_m`` and as tightly as the offset model is refused. A robot that was really
put down at the mirror of its estimate is found once it moves.

While the robot is in contact with another one (``slipping``) the evidence needed is
``slip_factor`` times as much: the robot that shoves ours hides a large part of the
omni image, and the CNN can then name the same wrong cell for half a second — consistent,
but not a kidnapping. A real one is still found, ``slip_factor`` times later. The
filter's default is 1 since the CNN was trained with robots in contact, which made such
streaks rare (robotd/config/schema.py ``kidnap_slip_factor``, models/README.md).

Scattered outliers fail the spread test; a kidnapping passes both after about
``min_rejects`` fixes (0.5 s at 12 Hz with the defaults). The answer is the median
offset; the filter moves its position by it when it is large (a kidnapping) and
otherwise widens its position covariance so that the next fixes pull it over (a push).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


class _Row(NamedTuple):
    """One fix observed: capture time, whether it agreed, its residual and the fix (m)."""

    t_ns: int
    agrees: bool
    rx: float
    ry: float
    zx: float
    zy: float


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
        spread_m: maximum median absolute deviation (m) of the disagreeing residuals.
        min_offset_m: an accepted fix this far off along x or y also disagrees (choose it
            above half a cell: a cell-level fix is off by up to that much per axis).
        shift_m: offsets at least this long need no span (a kidnapping).
        min_span_m: the spread of fix positions that shows more than one cell.
        push_spread_m: ``spread_m`` for offsets shorter than ``shift_m``.
        mirror_center: the field's centre of symmetry (m), None to skip the mirror test.
        mirror_tol_m: how close to the mirror model a refused streak is.
        slip_factor: the evidence (fixes) needed while slipping, as a multiple.
    """

    def __init__(
        self, *, window_s: float, min_rejects: int, reject_frac: float, spread_m: float,
        min_offset_m: float = float("inf"), shift_m: float = 0.0, min_span_m: float = 0.5,
        push_spread_m: float = 0.15, mirror_center: tuple[float, float] | None = None,
        mirror_tol_m: float = 0.75, slip_factor: int = 1,
    ) -> None:  # fmt: skip
        if window_s <= 0 or min_rejects < 2 or not 0.0 <= reject_frac <= 1.0 or spread_m <= 0:
            raise ValueError(
                "kidnap detector needs window_s > 0, min_rejects >= 2, 0 <= reject_frac <= 1, "
                f"spread_m > 0; got {window_s}, {min_rejects}, {reject_frac}, {spread_m}"
            )
        self.window_ns = int(window_s * 1e9)
        self.min_rejects = min_rejects
        self.reject_frac = reject_frac
        self.spread_m = spread_m
        self.min_offset_m = min_offset_m
        self.shift_m = shift_m
        self.min_span_m = min_span_m
        self.push_spread_m = push_spread_m
        self.mirror_center = mirror_center
        self.mirror_tol_m = mirror_tol_m
        self.n_recent = math.ceil(min_rejects / max(reject_frac, 1e-9))
        self.slip_factor = max(1, slip_factor)
        self._log: deque[_Row] = deque(maxlen=self.n_recent * self.slip_factor)

    def _mirror_like(self, disagreeing: list[_Row], offset_spread: float) -> bool:
        """True when the disagreeing fixes look like the field's mirror of the estimate."""
        if self.mirror_center is None:
            return False
        c = np.asarray(self.mirror_center)
        rows = [(r.rx, r.ry, r.zx, r.zy) for r in disagreeing]
        zr = np.asarray(rows)
        if not np.isfinite(zr).all():
            return False
        z, r = zr[:, 2:4], zr[:, 0:2]
        mirror = 2.0 * z - r - 2.0 * c  # z + x̂ − 2c with x̂ = z − r
        med = np.median(mirror, axis=0)
        mad = float(np.median(np.abs(mirror - med), axis=0).max())
        return bool(np.hypot(*med) < self.mirror_tol_m and mad <= offset_spread)

    def disputing(self, n: int) -> bool:
        """True when each of the last ``n`` fixes observed (n >= 1, within the window)
        disagreed with the filter: its position is in question (a kidnapping not yet
        found, a push), and a local search from it (the line fit) would look in the wrong place."""
        if n <= 0 or len(self._log) < n:
            return False
        return not any(row.agrees for row in list(self._log)[-n:])

    def reset(self) -> None:
        """Forget the window (after a re-initialisation or ``set_pose``)."""
        self._log.clear()

    def observe(
        self, t_ns: int, residual_xy: FloatArray, accepted: bool, z_xy: FloatArray | None = None,
        *, slipping: bool = False,
    ) -> KidnapVerdict | None:  # fmt: skip
        """Record one fix: residual (m) at capture time ``t_ns``, the fix itself ``z_xy`` (m).

        ``slipping``: in contact now: ``slip_factor`` times the evidence is needed.
        """
        rx, ry = float(residual_xy[0]), float(residual_xy[1])
        zx, zy = (math.nan, math.nan) if z_xy is None else (float(z_xy[0]), float(z_xy[1]))
        agrees = accepted and max(abs(rx), abs(ry)) < self.min_offset_m
        self._log.append(_Row(t_ns, agrees, rx, ry, zx, zy))
        newest = max(t_ns, self._log[-1].t_ns)
        while self._log and self._log[0].t_ns < newest - self.window_ns:
            self._log.popleft()
        if agrees:
            return None
        factor = self.slip_factor if slipping else 1
        recent = list(self._log)[-self.n_recent * factor :]
        disagreeing = [row for row in recent if not row.agrees]
        rejected = [(row.rx, row.ry) for row in disagreeing]
        n_rej, n_all = len(rejected), len(recent)
        if n_rej < self.min_rejects * factor:
            return None
        r = np.asarray(rejected)
        med = np.median(r, axis=0)
        mad = np.median(np.abs(r - med), axis=0)
        spread = float(mad.max())
        if spread > self.spread_m:
            return None
        if self._mirror_like(disagreeing, spread):
            return None
        if math.hypot(*med) < self.shift_m:  # a push, not a kidnapping: stricter
            z = np.asarray([(row.zx, row.zy) for row in disagreeing])
            span = float(np.nanmax(np.ptp(z, axis=0))) if np.isfinite(z).all() else 0.0
            if span < self.min_span_m or spread > self.push_spread_m:
                return None
        return KidnapVerdict(
            offset_xy=(float(med[0]), float(med[1])),
            n_rejected=n_rej,
            n_total=n_all,
            spread_m=spread,
        )
