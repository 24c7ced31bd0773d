"""What the filter carries besides x and P, and the snapshot of all of it after each event.

:class:`Bookkeeping` is the live part that the per-kind updates share (one per filter,
mutable, public fields; each says who writes it); :class:`Snapshot` holds x, P, the
bookkeeping and the parts' own states (:class:`robotd.fusion.slip.SlipState`,
:class:`robotd.fusion.accel_zero.AccelZeroState`, :class:`robotd.fusion.vouch.VouchState`)
right after an event, for history + replay (robotd.fusion.history). The kidnap test and
the traction check are fed in arrival order and are not part of it.

The turn-rate and accelerometer inputs of the prediction are the latest samples held
until the next (:func:`rate_input`, :func:`accel_input`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TypeAlias

import numpy as np
import numpy.typing as npt

import robotd.fusion.model as m
from robotd.fusion.accel_zero import AccelZeroState
from robotd.fusion.measurements import FieldOdometrySample, GyroSample, OdometrySample
from robotd.fusion.slip import SlipState
from robotd.fusion.vouch import VouchState

FloatArray = npt.NDArray[np.float64]

GYRO_STALE_NS = 100_000_000  # no gyro for 0.1 s: the wheels' turn rate turns the heading
ACCEL_STALE_NS = 100_000_000  # no accelerometer for 0.1 s: constant-velocity prediction

WheelTurn: TypeAlias = OdometrySample | FieldOdometrySample  # odometry held for its turn rate


@dataclass(frozen=True, slots=True)
class VisionMark:
    """A vision source's last accepted fix: its capture time and the distance driven
    then (|Δx_f|, |Δy_f| per axis, m), for the correlated-error inflation."""

    t_ns: int
    odometer: FloatArray


@dataclass(slots=True)
class Bookkeeping:
    """The live bookkeeping the per-kind updates share; snapshotted with x and P."""

    # The latest usable gyro sample (robotd.fusion.gyro): the turn-rate input.
    gyro_in: GyroSample | None = None
    # The latest odometry sample (robotd.fusion.odometry): the turn rate without a gyro.
    wheel_in: WheelTurn | None = None
    # The latest accelerometer input (robotd.fusion.gyro), used while slipping: its time
    # (None: none yet) and the reading minus the learned zero (m/s², robot frame), zero
    # after a reading at the rail.
    accel_t_ns: int | None = None
    accel_m_s2: tuple[float, float] = (0.0, 0.0)
    # Consecutive odometry samples without a tick (robotd.fusion.odometry).
    still: int = 0
    # Distance driven per field axis (m); the prediction adds to it in place.
    odometer: FloatArray = field(default_factory=lambda: np.zeros(2))
    # wrap_angle(gyro heading − θ) at the last gyro sample with a heading (None: none
    # yet, or set_pose/set_heading since).
    gyro_offset: float | None = None
    # The last absolute source that moved the position (PoseEstimate.source).
    source: str = "init"
    # Per vision source, its last accepted fix (robotd.fusion.vision_fix); a kidnap
    # re-initialisation and set_pose clear it.
    vision: dict[str, VisionMark] = field(default_factory=dict)


@dataclass(slots=True)
class Snapshot:
    """The filter right after an event at ``t_ns``: state ``x``, covariance ``p``, the
    :class:`Bookkeeping` fields and the parts' states.

    Read-only once made (the filter copies what it restores). Not frozen: one is made per
    event, and a frozen dataclass's ``__init__`` costs about twice the copies it holds.
    """

    t_ns: int
    x: FloatArray
    p: FloatArray
    gyro_in: GyroSample | None
    wheel_in: WheelTurn | None
    accel_t_ns: int | None
    accel_m_s2: tuple[float, float]
    still: int
    odometer: FloatArray
    gyro_offset: float | None
    source: str
    vision: dict[str, VisionMark]
    slip: SlipState
    accel_zero: AccelZeroState
    vouch: VouchState


def rate_input(
    t_ns: int, gyro_in: GyroSample | None, wheel_in: WheelTurn | None, x: FloatArray
) -> tuple[float, bool]:
    """The turn-rate input at ``t_ns``: (raw gyro rad/s, True) if fresh, else (the wheels'
    rate over c_w, False); (0, False) with neither."""
    if gyro_in is not None and t_ns - gyro_in.t_ns <= GYRO_STALE_NS:
        return gyro_in.rate_rad_s, True
    if wheel_in is not None:
        return wheel_in.omega_rad_s / max(float(x[m.CW]), 0.5), False
    return 0.0, False


def accel_input(
    t_ns: int, accel_t_ns: int | None, accel_m_s2: tuple[float, float]
) -> tuple[float, float] | None:
    """The accelerometer velocity input at ``t_ns``: ``accel_m_s2`` (m/s², robot frame),
    held from ``accel_t_ns``, if fresh; else None."""
    if accel_t_ns is not None and t_ns - accel_t_ns <= ACCEL_STALE_NS:
        return accel_m_s2
    return None
