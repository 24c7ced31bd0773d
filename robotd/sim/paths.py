"""Planar paths parametrised by arc length, and a trapezoid motion profile (frame F, SI).

A :class:`Path` is a chain of straight lines and circular arcs; :meth:`Path.polyline`
builds one from waypoints, rounding each corner with an arc tangent to both legs (a
fillet), so the tangent is continuous and the curvature is piecewise constant.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from robotd.angles import wrap_angle


@dataclass(frozen=True)
class _Piece:
    """A line (curvature 0) or an arc: start point, start tangent (rad), curvature (1/m)."""

    x: float
    y: float
    tangent: float
    curvature: float
    length: float

    def at(self, s: float) -> tuple[float, float, float]:
        k, t0 = self.curvature, self.tangent
        if abs(k) < 1e-12:
            return (self.x + s * math.cos(t0), self.y + s * math.sin(t0), t0)
        t = t0 + k * s
        return (
            self.x + (math.sin(t) - math.sin(t0)) / k,
            self.y - (math.cos(t) - math.cos(t0)) / k,
            t,
        )


class Path:
    """Lines and arcs end to end; ``at(s)`` gives (x, y, tangent, curvature) at arc length s."""

    def __init__(self, pieces: Sequence[_Piece], start: tuple[float, float, float]) -> None:
        self._pieces = [p for p in pieces if p.length > 1e-12]
        self._start = start
        self._ends = np.cumsum([p.length for p in self._pieces]) if self._pieces else np.zeros(0)
        self.length = float(self._ends[-1]) if self._pieces else 0.0

    @classmethod
    def polyline(cls, points: Sequence[tuple[float, float]], *, fillet_m: float = 0.0) -> Path:
        """Through ``points`` (m), corners rounded with arcs of radius up to ``fillet_m``.

        The radius shrinks where legs are too short for it (each arc uses at most half of
        each adjacent leg). Raises ValueError for fewer than two distinct points.
        """
        pts = [np.asarray(p, dtype=np.float64) for p in points]
        pts = [p for i, p in enumerate(pts) if i == 0 or np.linalg.norm(p - pts[i - 1]) > 1e-9]
        if len(pts) < 2:
            raise ValueError(f"a path needs two distinct points, got {list(points)}")
        legs = [pts[i + 1] - pts[i] for i in range(len(pts) - 1)]
        lengths = [float(np.linalg.norm(v)) for v in legs]
        dirs = [math.atan2(v[1], v[0]) for v in legs]
        # Corner i sits between leg i-1 and leg i: its turn, and how far it cuts each leg.
        cut = [0.0] * (len(pts))
        turn = [0.0] * (len(pts))
        radius = [0.0] * (len(pts))
        for i in range(1, len(pts) - 1):
            turn[i] = wrap_angle(dirs[i] - dirs[i - 1])
            half = abs(turn[i]) / 2.0
            if half < 1e-9 or fillet_m <= 0 or abs(half - math.pi / 2) < 1e-9:
                continue  # straight on, no rounding asked, or a full reversal
            limit = min(lengths[i - 1], lengths[i]) / 2.0
            radius[i] = min(fillet_m, limit / math.tan(half))
            cut[i] = radius[i] * math.tan(half)
        pieces: list[_Piece] = []
        for i, (p, leg_len, d) in enumerate(zip(pts[:-1], lengths, dirs, strict=True)):
            s0, s1 = cut[i], leg_len - cut[i + 1]
            pieces.append(_Piece(p[0] + s0 * math.cos(d), p[1] + s0 * math.sin(d), d, 0.0, s1 - s0))
            j = i + 1
            if radius[j] > 0:
                ex, ey, _ = pieces[-1].at(pieces[-1].length)
                k = math.copysign(1.0 / radius[j], turn[j])
                pieces.append(_Piece(ex, ey, d, k, abs(turn[j]) * radius[j]))
        return cls(pieces, (float(pts[0][0]), float(pts[0][1]), dirs[0]))

    def at(self, s: float) -> tuple[float, float, float, float]:
        """(x, y, tangent rad, curvature 1/m) at arc length ``s``, clamped to [0, length]."""
        if not self._pieces:
            x, y, t = self._start
            return (x, y, t, 0.0)
        s = min(max(s, 0.0), self.length)
        i = min(int(np.searchsorted(self._ends, s, side="right")), len(self._pieces) - 1)
        p = self._pieces[i]
        local = s - (float(self._ends[i]) - p.length)
        x, y, t = p.at(min(local, p.length))
        return (x, y, t, p.curvature)


@dataclass(frozen=True)
class Profile:
    """Trapezoid profile over ``distance``: accelerate, cruise at ``speed``, decelerate to rest.

    Units are whatever ``distance`` is in (m or rad), per second. When the distance is too
    short to reach ``speed`` the profile is a triangle.
    """

    distance: float
    speed: float
    accel: float

    def __post_init__(self) -> None:
        if not (self.speed > 0 and self.accel > 0 and self.distance >= 0):
            raise ValueError(
                f"profile needs speed > 0, accel > 0, distance >= 0; got {self.speed}, "
                f"{self.accel}, {self.distance}"
            )

    @property
    def peak(self) -> float:
        """Top speed reached."""
        return min(self.speed, math.sqrt(self.accel * self.distance))

    @property
    def ramp_s(self) -> float:
        """Duration of the acceleration (and of the deceleration)."""
        return self.peak / self.accel

    @property
    def duration_s(self) -> float:
        """Total duration."""
        if self.distance == 0:
            return 0.0
        ramp_d = self.peak * self.ramp_s  # both ramps together
        return 2 * self.ramp_s + (self.distance - ramp_d) / self.peak

    def at(self, t_s: float) -> tuple[float, float]:
        """(distance covered, speed) at time ``t_s`` (clamped to the profile)."""
        total = self.duration_s
        if total == 0 or t_s <= 0:
            return (0.0, 0.0)
        if t_s >= total:
            return (self.distance, 0.0)
        a, v, ramp = self.accel, self.peak, self.ramp_s
        if t_s < ramp:
            return (0.5 * a * t_s**2, a * t_s)
        if t_s > total - ramp:
            left = total - t_s
            return (self.distance - 0.5 * a * left**2, a * left)
        return (0.5 * a * ramp**2 + v * (t_s - ramp), v)
