"""Wheels vouched for by vision: ending a slip episode whose velocity went wrong.

During a slip episode (robotd.fusion.slip) the accelerometer carries the velocity and the
episode ends when the wheels agree with it. If the velocity the episode started from was
already wrong — a hit beyond the sensor's range, a skid whose first tenths of a second
the wheels had already lied through — nothing corrects it: fixes move only the position
while slipping, and wheels that tell the truth again disagree with the wrong velocity, so
the episode runs to its timeout with the estimate trailing the robot.

The fixes can tell which of the two is right. Between fixes the filter's position moves
at the filter's velocity; each fix then pulls it part of the way over. The *drift* of
the fixes from the uncorrected track — residual plus every correction so far — grows at
(true velocity − filter velocity). The wheels claim (wheel velocity − filter velocity).
When the two agree over a second of fixes, the wheels roll with the body again and the
episode ends (the filter widens its velocity so the wheels take over at once). A robot
blocked with its wheels spinning shows no drift while the wheels claim their whole speed,
and is never vouched for.

Field frame throughout; m, m/s, ns. :class:`WheelVouch` is part of the filter's
snapshots (``state`` / ``restore``), so a replay decides as the first pass did.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# (t_ns, drift x, drift y, wheel claim x, wheel claim y) per accepted fix.
Entry = tuple[int, float, float, float, float]
State = tuple[int | None, tuple[Entry, ...], tuple[float, float], tuple[float, float] | None, bool]


@dataclass(frozen=True)
class VouchParams:
    """When fixes vouch for the wheels (``fusion.slip_vouch_m_s`` sets ``agree_m_s``)."""

    min_fixes: int = 12  # accepted fixes in the window, at least
    window_s: float = 1.2  # the window the drift is fitted over
    agree_m_s: float = 0.3  # |drift rate − wheels' claim| at most this
    max_scatter_m: float = 0.2  # RMS of the fixes about the fitted drift line, at most


class WheelVouch:
    """See the module docstring."""

    def __init__(self, params: VouchParams) -> None:
        if not (params.min_fixes >= 3 and params.window_s > 0 and params.agree_m_s > 0):
            raise ValueError(f"wheel vouch needs min_fixes >= 3 and positive limits: {params}")
        self.params = params
        self._episode: int | None = None  # start (ns) of the slip episode the evidence is of
        self._entries: tuple[Entry, ...] = ()
        self._correction = (0.0, 0.0)  # the fixes' pulls on the position this episode, m
        self._claim: tuple[float, float] | None = None  # wheels − filter velocity, m/s
        self.vouched = False

    def follow(self, episode_ns: int) -> None:
        """The slip episode that started at ``episode_ns`` is on: evidence of an earlier
        one is forgotten."""
        if episode_ns != self._episode:
            self._episode = episode_ns
            self._entries, self._correction, self._claim = (), (0.0, 0.0), None
            self.vouched = False

    def wheels(self, claim_x: float, claim_y: float) -> None:
        """The latest odometry's velocity minus the filter's (field frame, m/s)."""
        self._claim = (claim_x, claim_y)

    def fix(self, t_ns: int, residual: tuple[float, float], pull: tuple[float, float]) -> bool:
        """An accepted fix at ``t_ns``: its residual before the update and the position
        change the update made (field frame, m). True when the wheels are vouched for."""
        if self._claim is None:
            return False
        cx, cy = self._correction
        entry = (t_ns, residual[0] + cx, residual[1] + cy, *self._claim)
        self._correction = (cx + pull[0], cy + pull[1])
        oldest = t_ns - round(self.params.window_s * 1e9)
        self._entries = (*(e for e in self._entries if e[0] >= oldest), entry)
        self.vouched = self.vouched or self._agree()
        return self.vouched

    def _agree(self) -> bool:
        p = self.params
        if len(self._entries) < p.min_fixes:
            return False
        a = np.asarray(self._entries, dtype=np.float64)
        t = (a[:, 0] - a[-1, 0]) / 1e9
        if t[-1] - t[0] < 0.6 * p.window_s:
            return False
        design = np.column_stack([t, np.ones_like(t)])
        coef, *_ = np.linalg.lstsq(design, a[:, 1:3], rcond=None)
        scatter = math.sqrt(float(np.mean((a[:, 1:3] - design @ coef) ** 2)) * 2.0)
        rate = coef[0]  # drift rate: true velocity − filter velocity, m/s
        claim = a[:, 3:5].mean(axis=0)
        return bool(scatter <= p.max_scatter_m and math.hypot(*(rate - claim)) <= p.agree_m_s)

    def state(self) -> State:
        """The state (for snapshots)."""
        return (self._episode, self._entries, self._correction, self._claim, self.vouched)

    def restore(self, state: State) -> None:
        """Back to a :meth:`state`."""
        self._episode, self._entries, self._correction, self._claim, self.vouched = state
