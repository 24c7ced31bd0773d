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
snapshots (``state`` / ``restore``, a :class:`VouchState`), so a replay decides as the first
pass did.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np


class VouchEntry(NamedTuple):
    """One accepted fix of the episode (a row of the drift fit: a tuple for numpy)."""

    t_ns: int
    drift_x_m: float  # the fix's residual plus the corrections so far, field frame
    drift_y_m: float
    claim_x_m_s: float  # the wheels' claim at the time: their velocity − the filter's
    claim_y_m_s: float


@dataclass(frozen=True)
class VouchParams:
    """When fixes vouch for the wheels (``fusion.slip_vouch_m_s`` sets ``agree_m_s``)."""

    min_fixes: int = 12  # accepted fixes in the window, at least
    window_s: float = 1.2  # the window the drift is fitted over
    agree_m_s: float = 0.3  # |drift rate − wheels' claim| at most this
    max_scatter_m: float = 0.2  # RMS of the fixes about the fitted drift line, at most


@dataclass(frozen=True, slots=True)
class VouchState:
    """The evidence so far, part of the filter's snapshots."""

    episode_ns: int | None = None  # start of the slip episode the evidence is of
    entries: tuple[VouchEntry, ...] = ()  # the window's fixes, oldest first
    correction: tuple[float, float] = (0.0, 0.0)  # the fixes' pulls on the position, m
    claim: tuple[float, float] | None = None  # wheels − filter velocity, m/s
    vouched: bool = False


class WheelVouch:
    """See the module docstring. The state is one immutable :class:`VouchState`,
    replaced when it changes (only during slip episodes)."""

    def __init__(self, params: VouchParams) -> None:
        if not (params.min_fixes >= 3 and params.window_s > 0 and params.agree_m_s > 0):
            raise ValueError(f"wheel vouch needs min_fixes >= 3 and positive limits: {params}")
        self.params = params
        self._state = VouchState()

    @property
    def vouched(self) -> bool:
        """True once this episode's fixes vouched for the wheels."""
        return self._state.vouched

    def follow(self, episode_ns: int) -> None:
        """The slip episode that started at ``episode_ns`` is on: evidence of an earlier
        one is forgotten."""
        if episode_ns != self._state.episode_ns:
            self._state = VouchState(episode_ns=episode_ns)

    def wheels(self, claim_x: float, claim_y: float) -> None:
        """The latest odometry's velocity minus the filter's (field frame, m/s)."""
        self._state = replace(self._state, claim=(claim_x, claim_y))

    def fix(self, t_ns: int, residual: tuple[float, float], pull: tuple[float, float]) -> bool:
        """An accepted fix at ``t_ns``: its residual before the update and the position
        change the update made (field frame, m). True when the wheels are vouched for."""
        s = self._state
        if s.claim is None:
            return False
        cx, cy = s.correction
        entry = VouchEntry(t_ns, residual[0] + cx, residual[1] + cy, *s.claim)
        oldest = t_ns - round(self.params.window_s * 1e9)
        entries = (*(e for e in s.entries if e.t_ns >= oldest), entry)
        vouched = s.vouched or self._agree(entries)
        self._state = replace(
            s, entries=entries, correction=(cx + pull[0], cy + pull[1]), vouched=vouched
        )
        return vouched

    def _agree(self, entries: tuple[VouchEntry, ...]) -> bool:
        p = self.params
        if len(entries) < p.min_fixes:
            return False
        a = np.asarray(entries, dtype=np.float64)
        t = (a[:, 0] - a[-1, 0]) / 1e9
        if t[-1] - t[0] < 0.6 * p.window_s:
            return False
        design = np.column_stack([t, np.ones_like(t)])
        coef, *_ = np.linalg.lstsq(design, a[:, 1:3], rcond=None)
        scatter = math.sqrt(float(np.mean((a[:, 1:3] - design @ coef) ** 2)) * 2.0)
        rate = coef[0]  # drift rate: true velocity − filter velocity, m/s
        claim = a[:, 3:5].mean(axis=0)
        return bool(scatter <= p.max_scatter_m and math.hypot(*(rate - claim)) <= p.agree_m_s)

    def state(self) -> VouchState:
        """The state (for snapshots)."""
        return self._state

    def restore(self, state: VouchState) -> None:
        """Back to a :meth:`state`."""
        self._state = state
