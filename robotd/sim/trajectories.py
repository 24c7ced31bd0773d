"""Trajectory generators for datasets, tests and benchmarks (frame F, SI units).

Every generator returns a :class:`Trajectory`: ``duration_s``, ``pose_at(t_s) -> (x, y, θ)``
and ``velocity_at(t_s) -> (vx_f, vy_f, ω)`` in m, rad, m/s, rad/s; θ CCW from +x_f,
wrapped to (-π, π]. Poses and velocities are analytic (velocity is the exact derivative of
the pose, except at a kidnapping jump). Times outside [0, duration_s] clamp to the ends.

Generators: :func:`straight`, :func:`turns`, :func:`lawn_mower` (the paper's Fig. 13
data-collection sweep), :func:`match_random`, :func:`kidnapping`, and the report's four
routes in its 10 x 10 m room (:func:`report_route`: straight, right, left, u).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from robotd.angles import wrap_angle
from robotd.sim.paths import Path, Profile

Pose = tuple[float, float, float]
Velocity = tuple[float, float, float]


class Trajectory(ABC):
    """A robot motion over ``[0, duration_s]``; see the module docstring."""

    duration_s: float

    @abstractmethod
    def pose_at(self, t_s: float) -> Pose:
        """(x, y, θ) at time ``t_s`` (m, m, rad)."""

    @abstractmethod
    def velocity_at(self, t_s: float) -> Velocity:
        """(vx_f, vy_f, ω) at time ``t_s`` (m/s, m/s, rad/s)."""

    def sample(self, dt_s: float) -> np.ndarray:
        """Poses every ``dt_s`` from 0 to the end as an (n, 4) array of (t, x, y, θ)."""
        ts = np.arange(0.0, self.duration_s + 1e-9, dt_s)
        return np.array([(t, *self.pose_at(float(t))) for t in ts])


class PathTrajectory(Trajectory):
    """Follow a :class:`Path` with a trapezoid speed profile (start and end at rest).

    Heading modes: ``"tangent"`` (face along the motion, plus ``heading_offset``),
    ``"constant"`` (keep ``heading0``), ``"spin"`` (``heading0 + spin_rad_s * t``) or
    ``"blend"`` (from ``heading0`` to ``heading1`` in proportion to the distance covered).
    """

    def __init__(
        self,
        path: Path,
        *,
        speed_m_s: float,
        accel_m_s2: float = 2.0,
        heading: str = "tangent",
        heading0: float = 0.0,
        heading1: float = 0.0,
        heading_offset: float = 0.0,
        spin_rad_s: float = 0.0,
    ) -> None:
        if heading not in ("tangent", "constant", "spin", "blend"):
            raise ValueError(f"heading mode {heading!r}: use tangent, constant, spin or blend")
        self.path = path
        self.profile = Profile(path.length, speed_m_s, accel_m_s2)
        self.duration_s = self.profile.duration_s
        self.heading = heading
        self.heading0, self.heading1 = heading0, heading1
        self.heading_offset, self.spin_rad_s = heading_offset, spin_rad_s

    def pose_at(self, t_s: float) -> Pose:
        s, _ = self.profile.at(t_s)
        x, y, tangent, _ = self.path.at(s)
        return (x, y, wrap_angle(self._theta(t_s, s, tangent)))

    def velocity_at(self, t_s: float) -> Velocity:
        s, v = self.profile.at(t_s)
        _, _, tangent, curvature = self.path.at(s)
        if self.heading == "tangent":
            omega = v * curvature
        elif self.heading == "spin":
            omega = self.spin_rad_s if 0.0 <= t_s < self.duration_s else 0.0
        elif self.heading == "blend":
            omega = (self.heading1 - self.heading0) * v / max(self.path.length, 1e-12)
        else:
            omega = 0.0
        return (v * math.cos(tangent), v * math.sin(tangent), omega)

    def _theta(self, t_s: float, s: float, tangent: float) -> float:
        if self.heading == "tangent":
            return tangent + self.heading_offset
        if self.heading == "spin":
            return self.heading0 + self.spin_rad_s * min(max(t_s, 0.0), self.duration_s)
        if self.heading == "blend":
            frac = s / self.path.length if self.path.length > 0 else 1.0
            return self.heading0 + (self.heading1 - self.heading0) * frac
        return self.heading0


class TurnInPlace(Trajectory):
    """Rotate by ``delta_rad`` at (x, y) with a trapezoid turn-rate profile."""

    def __init__(
        self, x: float, y: float, theta0: float, delta_rad: float, rate_rad_s: float = 2.0,
        accel_rad_s2: float = 8.0,
    ) -> None:  # fmt: skip
        self.x, self.y, self.theta0, self.delta = x, y, theta0, delta_rad
        self.profile = Profile(abs(delta_rad), rate_rad_s, accel_rad_s2)
        self.duration_s = self.profile.duration_s

    def pose_at(self, t_s: float) -> Pose:
        a, _ = self.profile.at(t_s)
        return (self.x, self.y, wrap_angle(self.theta0 + math.copysign(a, self.delta)))

    def velocity_at(self, t_s: float) -> Velocity:
        _, w = self.profile.at(t_s)
        return (0.0, 0.0, math.copysign(w, self.delta))


@dataclass
class Hold(Trajectory):
    """Stand still at a pose for ``duration_s``."""

    x: float
    y: float
    theta: float
    duration_s: float

    def pose_at(self, t_s: float) -> Pose:
        return (self.x, self.y, wrap_angle(self.theta))

    def velocity_at(self, t_s: float) -> Velocity:
        return (0.0, 0.0, 0.0)


class Chain(Trajectory):
    """Trajectories one after another; ``starts_s[i]`` is when piece i begins."""

    def __init__(self, pieces: Sequence[Trajectory]) -> None:
        if not pieces:
            raise ValueError("Chain needs at least one trajectory")
        self.pieces = list(pieces)
        self.starts_s = np.concatenate([[0.0], np.cumsum([p.duration_s for p in self.pieces])])
        self.duration_s = float(self.starts_s[-1])

    def _piece(self, t_s: float) -> tuple[Trajectory, float]:
        i = int(np.searchsorted(self.starts_s, t_s, side="right")) - 1
        i = min(max(i, 0), len(self.pieces) - 1)
        return self.pieces[i], t_s - float(self.starts_s[i])

    def pose_at(self, t_s: float) -> Pose:
        piece, local = self._piece(t_s)
        return piece.pose_at(local)

    def velocity_at(self, t_s: float) -> Velocity:
        piece, local = self._piece(t_s)
        return piece.velocity_at(local)


# --- generators -------------------------------------------------------------------------


def straight(
    start: tuple[float, float], end: tuple[float, float], *, speed_m_s: float = 1.0,
    heading: float | None = None, accel_m_s2: float = 2.0,
) -> PathTrajectory:  # fmt: skip
    """A straight line from ``start`` to ``end``; faces along it unless ``heading`` is given."""
    path = Path.polyline([start, end])
    if heading is None:
        return PathTrajectory(path, speed_m_s=speed_m_s, accel_m_s2=accel_m_s2)
    return PathTrajectory(
        path, speed_m_s=speed_m_s, accel_m_s2=accel_m_s2, heading="constant", heading0=heading
    )


def turns(
    start: Pose = (1.5, 1.5, math.pi / 2), *, leg_m: float = 1.5, radius_m: float = 0.4,
    speed_m_s: float = 0.8,
) -> Chain:  # fmt: skip
    """Drive a zig-zag with a left and a right arc turn, then a half turn (180°) in place."""
    x, y, th = start
    pts = [(x, y)]
    heading = th
    for turn in (math.pi / 2, -math.pi / 2, -math.pi / 2):
        x, y = x + leg_m * math.cos(heading), y + leg_m * math.sin(heading)
        pts.append((x, y))
        heading += turn
    x, y = x + leg_m * math.cos(heading), y + leg_m * math.sin(heading)
    pts.append((x, y))
    drive = PathTrajectory(Path.polyline(pts, fillet_m=radius_m), speed_m_s=speed_m_s)
    end = drive.pose_at(drive.duration_s)
    return Chain([drive, TurnInPlace(end[0], end[1], end[2], math.pi)])


def lawn_mower(
    area: tuple[float, float, float, float] = (0.2, 0.2, 6.55, 8.8),
    *,
    spacing_m: float = 0.375,
    speed_m_s: float = 0.5,
    along: str = "x",
    heading: str = "spin",
    spin_rad_s: float = 0.6,
    heading0: float = math.pi / 2,
) -> PathTrajectory:
    """The paper's Fig. 13 data-collection sweep: parallel lanes joined by half circles.

    ``area`` = (x_min, y_min, x_max, y_max) in metres; lanes run along ``along`` ("x" or
    "y") ``spacing_m`` apart. With ``heading="spin"`` the omni robot turns steadily while
    it sweeps, so every cell is seen under many headings (the line mark varies).
    """
    x0, y0, x1, y1 = area
    if not (x1 > x0 and y1 > y0 and spacing_m > 0):
        raise ValueError(f"lawn_mower: bad area {area} or spacing {spacing_m}")
    pts: list[tuple[float, float]] = []
    if along == "x":
        lanes = np.arange(y0, y1 + 1e-9, spacing_m)
        for i, yl in enumerate(lanes):
            a, b = (x0, x1) if i % 2 == 0 else (x1, x0)
            pts += [(a, float(yl)), (b, float(yl))]
    elif along == "y":
        lanes = np.arange(x0, x1 + 1e-9, spacing_m)
        for i, xl in enumerate(lanes):
            a, b = (y0, y1) if i % 2 == 0 else (y1, y0)
            pts += [(float(xl), a), (float(xl), b)]
    else:
        raise ValueError(f"lawn_mower: along must be 'x' or 'y', got {along!r}")
    path = Path.polyline(pts, fillet_m=spacing_m / 2.0)
    return PathTrajectory(
        path, speed_m_s=speed_m_s, heading=heading, heading0=heading0, spin_rad_s=spin_rad_s
    )


def match_random(
    seed: int,
    duration_s: float = 60.0,
    *,
    area: tuple[float, float, float, float] = (0.5, 0.5, 6.25, 8.5),
    max_speed_m_s: float = 2.0,
    start: Pose | None = None,
) -> Chain:
    """Match-like motion: dashes to random points, pauses, turns in place, curved runs."""
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = area
    if start is None:
        start = (float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1)), float(rng.uniform(-3, 3)))
    x, y, th = start
    pieces: list[Trajectory] = []
    total = 0.0
    while total < duration_s:
        kind = rng.choice(["dash", "curve", "turn", "pause"], p=[0.45, 0.25, 0.15, 0.15])
        if kind == "pause":
            piece: Trajectory = Hold(x, y, th, float(rng.uniform(0.2, 1.0)))
        elif kind == "turn":
            piece = TurnInPlace(x, y, th, float(rng.uniform(-math.pi, math.pi)), 3.0)
        else:
            tx, ty = float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1))
            if math.hypot(tx - x, ty - y) < 0.3:
                continue
            pts = [(x, y), (tx, ty)]
            if kind == "curve":
                mx, my = (x + tx) / 2 + rng.normal(0, 0.8), (y + ty) / 2 + rng.normal(0, 0.8)
                mx, my = float(np.clip(mx, x0, x1)), float(np.clip(my, y0, y1))
                pts.insert(1, (mx, my))
            speed = float(rng.uniform(0.4, max_speed_m_s))
            if rng.random() < 0.5:  # omni drive: keep facing somewhere while running
                piece = PathTrajectory(
                    Path.polyline(pts, fillet_m=0.5), speed_m_s=speed, heading="blend",
                    heading0=th, heading1=th + float(rng.uniform(-2.0, 2.0)),
                )  # fmt: skip
            else:
                path = Path.polyline(pts, fillet_m=0.5)
                lead = TurnInPlace(x, y, th, wrap_angle(path.at(0.0)[2] - th), 4.0)
                pieces.append(lead)
                total += lead.duration_s
                piece = PathTrajectory(path, speed_m_s=speed)
        pieces.append(piece)
        total += piece.duration_s
        x, y, th = piece.pose_at(piece.duration_s)
    return Chain(pieces)


class Kidnapping(Chain):
    """Two trajectories with a jump between them at ``jump_t_s`` (the robot was carried)."""

    def __init__(self, before: Trajectory, after: Trajectory, jump_t_s: float) -> None:
        super().__init__([_Truncated(before, jump_t_s), after])
        self.jump_t_s = jump_t_s


def kidnapping(
    before: Trajectory, after: Trajectory, *, t_jump_s: float | None = None
) -> Kidnapping:
    """``before`` until ``t_jump_s`` (default: its end), then ``after`` from wherever it starts.

    The pose jumps at ``t_jump_s`` (the robot was picked up and put down elsewhere); the
    attribute ``jump_t_s`` of the result says when.
    """
    cut = before.duration_s if t_jump_s is None else min(t_jump_s, before.duration_s)
    return Kidnapping(before, after, cut)


class _Truncated(Trajectory):
    def __init__(self, inner: Trajectory, duration_s: float) -> None:
        self.inner, self.duration_s = inner, duration_s

    def pose_at(self, t_s: float) -> Pose:
        return self.inner.pose_at(min(t_s, self.duration_s))

    def velocity_at(self, t_s: float) -> Velocity:
        return self.inner.velocity_at(min(t_s, self.duration_s))


# The angle-of-arrival report's routes (section 6, "Test scenario 1-4"): first and last
# (x, y) of each in its 10 x 10 m room, camera 0.4 m up; the shapes between are our reading of its
# figures (straight; drive up then turn right / left; up, across, back down).
REPORT_ROOM_M = 10.0
REPORT_CAMERA_HEIGHT_M = 0.4
_REPORT_ROUTES: dict[str, list[tuple[float, float]]] = {
    "straight": [(5.02, 8.48), (5.05, 4.78)],
    "right": [(4.45, 3.93), (4.45, 8.39), (5.24, 8.39)],
    "left": [(4.46, 3.51), (4.46, 8.16), (3.57, 8.16)],
    "u": [(3.69, 3.42), (3.69, 7.2), (6.05, 7.2), (6.05, 3.58)],
}


def report_route(name: str, *, speed_m_s: float = 0.5, fillet_m: float = 0.6) -> PathTrajectory:
    """One of the report's four routes: ``"straight"``, ``"right"``, ``"left"`` or ``"u"``.

    The vehicle faces along its motion (the report's robot steers like a car).
    """
    try:
        pts = _REPORT_ROUTES[name]
    except KeyError:
        raise ValueError(
            f"unknown report route {name!r}; choose one of {sorted(_REPORT_ROUTES)}"
        ) from None
    return PathTrajectory(Path.polyline(pts, fillet_m=fillet_m), speed_m_s=speed_m_s)
