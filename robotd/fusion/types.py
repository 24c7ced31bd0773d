"""Result and statistics types of the fusion package."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class PoseEstimate:
    """The fused pose at ``t_ns``.

    Position (m) and heading θ (rad, CCW from +x_f, wrapped) in the field frame;
    velocity ``vx``, ``vy`` (m/s) in the field frame and ``omega`` (rad/s); ``cov3`` the
    3x3 covariance of (x, y, θ) (m², m·rad, rad²); ``source`` the last absolute source
    that moved it ("cnn", "markers", "set_pose", "reinit" after a kidnapping, "init"
    while only dead reckoning has run); ``gyro_bias`` the estimated gyro bias (rad/s).
    """

    t_ns: int
    x: float
    y: float
    theta: float
    vx: float
    vy: float
    omega: float
    cov3: FloatArray
    source: str
    gyro_bias: float = 0.0

    @property
    def sigma_xy_m(self) -> float:
        """Largest position standard deviation (m): the major semi-axis of the 1σ ellipse."""
        return float(np.sqrt(max(0.0, float(np.linalg.eigvalsh(self.cov3[:2, :2])[-1]))))


@dataclass
class FusionStats:
    """Counters of what the filter did, for ``health`` and for the match report."""

    accepted: dict[str, int] = field(default_factory=dict)
    rejected: dict[str, int] = field(default_factory=dict)
    replays: int = 0
    replayed_events: int = 0
    too_old: int = 0
    kidnaps: int = 0
    last_kidnap_t_ns: int | None = None
    kidnap_times_ns: list[int] = field(default_factory=list)  # capture times of the verdicts
    heading_resets: int = 0
    pushes: int = 0  # consistent moderate vision offsets answered by widening P
    unsure: int = 0  # CNN results refused for too little local probability
    off_grid: int = 0  # CNN results refused because the robot is off the cell grid
    edge_opened: int = 0  # CNN results at the grid's edge fused along one axis only
    still_updates: int = 0  # odometry samples applied as zero-velocity updates (replays too)
    bumps: int = 0  # saturated accelerometer samples (collisions)
    hits: int = 0  # accelerometer samples over bump_accel_m_s2 within range (collisions)
    slip_events: int = 0  # episodes of odometry disagreeing with the accelerometer
    odo_skipped: int = 0  # odometry samples not used while slipping
    skids: int = 0  # slip episodes started by the traction check (no hit)
    vouched: int = 0  # slip episodes ended because the fixes drifted as the wheels said

    def count(self, source: str, accepted: bool) -> None:
        """Count one measurement of ``source``."""
        book = self.accepted if accepted else self.rejected
        book[source] = book.get(source, 0) + 1

    def reject_fraction(self, source: str) -> float:
        """Share of ``source``'s measurements the gate refused (NaN if none seen)."""
        a, r = self.accepted.get(source, 0), self.rejected.get(source, 0)
        return r / (a + r) if a + r else float("nan")

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {
            "accepted": dict(self.accepted),
            "rejected": dict(self.rejected),
            "replays": self.replays,
            "replayed_events": self.replayed_events,
            "too_old": self.too_old,
            "kidnaps": self.kidnaps,
            "last_kidnap_t_ns": self.last_kidnap_t_ns,
            "kidnap_times_ns": list(self.kidnap_times_ns),
            "heading_resets": self.heading_resets,
            "pushes": self.pushes,
            "unsure": self.unsure,
            "off_grid": self.off_grid,
            "edge_opened": self.edge_opened,
            "still_updates": self.still_updates,
            "bumps": self.bumps,
            "slip_events": self.slip_events,
            "hits": self.hits,
            "odo_skipped": self.odo_skipped,
            "skids": self.skids,
            "vouched": self.vouched,
        }
