"""The four test routes of the angle-of-arrival report (section 6, "TESTS"), 10 x 10 m room.

The report gives each route's first and last coordinates (x, y, z in metres; z is the
camera height, 4.00 at the start and 3.99 at the end) and its shape; we join them with
straight legs and circular turns driven at a constant speed, the camera's forward axis
along the path (yaw = the path's heading):

- straight: (5.02, 8.48) -> (5.05, 4.78), heading south;
- right: (4.45, 3.93) north, a right turn, east to (5.24, 8.39) (an "L");
- left: (4.46, 3.51) north, a left turn, west to (3.57, 8.16);
- u: (3.69, 3.42) north, a right U-turn, south to (6.05, 3.58).

The vehicle is not perfectly rigid on its floor: a seeded, small roll/pitch wobble
(a few tenths of a degree) and a few millimetres of z bounce ride on every route, as the
report's non-zero roll and pitch errors suggest its simulated robot had.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robotd.angles import wrap_angle
from robotd.markers.resection import Pose6

ROUTE_NAMES = ("straight", "right", "left", "u")
SPEED_M_S = 0.5
L_TURN_RADIUS_M = 0.6  # the right route's last leg is 0.79 m long: the turn must fit in it
START_Z_M, END_Z_M = 4.00, 3.99  # the report's first and last camera heights


# The report's figures for each route (L-BFGS-B and BFGS agree to the digit).
@dataclass(frozen=True)
class ReportFigures:
    """One route's results in the report: total RMSE (cm), max |error| per axis (cm), yaw RMSE."""

    rmse_cm: float
    max_cm: tuple[float, float, float]
    yaw_rmse_deg: float


REPORT_FIGURES = {
    "straight": ReportFigures(2.45, (6.56, 20.35, 4.35), 0.29),
    "right": ReportFigures(8.12, (29.81, 9.53, 7.20), 1.24),
    "left": ReportFigures(6.32, (26.04, 12.16, 8.78), 1.46),
    # the report's second, "improved" U run; its first failed by 358.49 deg of yaw
    "u": ReportFigures(7.07, (18.30, 21.69, 6.89), 1.76),
}
REPORT_POSITIONS_PER_S = (2.1, 3.0)


@dataclass(frozen=True)
class _Leg:
    kind: str  # "line" or "arc"
    length_m: float
    turn_rad: float = 0.0  # arcs: signed total heading change (+ = left)


class Route:
    """A path of legs from a start point and heading, driven at ``speed_m_s``.

    ``pose_at(t_s)`` gives the camera :class:`Pose6` (world frame of the marker map).
    """

    def __init__(
        self,
        name: str,
        start_xy: tuple[float, float],
        heading_rad: float,
        legs: list[_Leg],
        *,
        speed_m_s: float = SPEED_M_S,
        seed: int = 0,
        wobble_deg: float = 0.3,
        bounce_m: float = 0.003,
    ) -> None:
        self.name, self.legs, self.speed_m_s = name, legs, speed_m_s
        self.length_m = sum(leg.length_m for leg in legs)
        self.duration_s = self.length_m / speed_m_s
        # Knots: the start of each leg (x, y, heading, arc length so far).
        self._knots = []
        x, y, h, s = start_xy[0], start_xy[1], heading_rad, 0.0
        for leg in legs:
            self._knots.append((x, y, h, s))
            x, y, h = self._advance(x, y, h, leg, leg.length_m)
            s += leg.length_m
        self._end = (x, y, h)
        rng = np.random.default_rng(seed)
        self._wobble = [
            (
                math.radians(wobble_deg) * rng.uniform(0.5, 1.0),
                rng.uniform(0.4, 1.5),
                rng.uniform(0, 2 * math.pi),
            )
            for _ in range(2)
        ]
        self._bounce = (
            bounce_m * rng.uniform(0.5, 1.0),
            rng.uniform(0.8, 2.0),
            rng.uniform(0, 2 * math.pi),
        )

    @staticmethod
    def _advance(x: float, y: float, h: float, leg: _Leg, d: float) -> tuple[float, float, float]:
        if leg.kind == "line" or leg.turn_rad == 0.0:
            return x + d * math.cos(h), y + d * math.sin(h), h
        radius = leg.length_m / abs(leg.turn_rad)
        dh = math.copysign(d / radius, leg.turn_rad)
        side = math.copysign(1.0, leg.turn_rad)  # centre on the left for a left turn
        cx, cy = x - side * radius * math.sin(h), y + side * radius * math.cos(h)
        h2 = h + dh
        return cx + side * radius * math.sin(h2), cy - side * radius * math.cos(h2), h2

    def xy_heading_at(self, t_s: float) -> tuple[float, float, float]:
        """Planar position (m) and path heading (rad) at time ``t_s`` (clamped to the route)."""
        s = min(max(t_s, 0.0), self.duration_s) * self.speed_m_s
        for leg, (x, y, h, s0) in zip(reversed(self.legs), reversed(self._knots), strict=True):
            if s >= s0:
                x2, y2, h2 = self._advance(x, y, h, leg, min(s - s0, leg.length_m))
                return x2, y2, float(wrap_angle(h2))
        x, y, h, _ = self._knots[0]
        return x, y, h

    def pose_at(self, t_s: float) -> Pose6:
        """The camera pose at ``t_s`` seconds from the start."""
        x, y, yaw = self.xy_heading_at(t_s)
        frac = min(max(t_s / self.duration_s, 0.0), 1.0)
        (ar, fr, pr), (ap, fp, pp) = self._wobble
        ab, fb, pb = self._bounce
        z = START_Z_M + (END_Z_M - START_Z_M) * frac + ab * math.sin(2 * math.pi * fb * t_s + pb)
        roll = ar * math.sin(2 * math.pi * fr * t_s + pr)
        pitch = ap * math.sin(2 * math.pi * fp * t_s + pp)
        return Pose6(x, y, z, roll, pitch, yaw)

    @property
    def end_xy(self) -> tuple[float, float]:
        """Where the route ends (m)."""
        return self._end[0], self._end[1]


def _l_route(
    name: str, start: tuple[float, float], end: tuple[float, float], turn: float, seed: int
) -> Route:
    r = L_TURN_RADIUS_M
    north = end[1] - start[1] - r
    across = abs(end[0] - start[0]) - r
    legs = [_Leg("line", north), _Leg("arc", r * math.pi / 2, turn), _Leg("line", across)]
    return Route(name, start, math.pi / 2, legs, seed=seed)


def report_route(name: str, seed: int = 0) -> Route:
    """One of the report's routes by name (``straight``, ``right``, ``left``, ``u``)."""
    if name == "straight":
        (x0, y0), (x1, y1) = (5.02, 8.48), (5.05, 4.78)
        heading = math.atan2(y1 - y0, x1 - x0)
        return Route(
            name, (x0, y0), heading, [_Leg("line", math.hypot(x1 - x0, y1 - y0))], seed=seed
        )
    if name == "right":
        return _l_route(name, (4.45, 3.93), (5.24, 8.39), -math.pi / 2, seed)
    if name == "left":
        return _l_route(name, (4.46, 3.51), (3.57, 8.16), math.pi / 2, seed)
    if name == "u":
        (x0, y0), (x1, y1) = (3.69, 3.42), (6.05, 3.58)
        radius = (x1 - x0) / 2
        top = 7.0  # the report does not say how far north the U goes; 3.6 m up the room
        legs = [
            _Leg("line", top - y0),
            _Leg("arc", math.pi * radius, -math.pi),
            _Leg("line", top - y1),
        ]
        return Route(name, (x0, y0), math.pi / 2, legs, seed=seed)
    raise ValueError(f"unknown route {name!r}: use one of {ROUTE_NAMES}")
