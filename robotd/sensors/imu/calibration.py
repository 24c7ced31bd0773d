"""Still-robot gyro bias calibration at start-up (the EKF keeps estimating it).

The robot stands still for ``window_s``; the mean gyro reading per axis is the bias. A
window is accepted only if the robot really was still: the gyro spread must stay under
``GYRO_STILL_STD_DPS`` and the accelerometer under ``ACCEL_STILL_STD_G`` (someone carrying
the robot to the field fails the second even while it does not turn). After
``MAX_WINDOWS`` moving windows the quietest one is used and the result says so, so the
daemon can report a degraded IMU instead of refusing to start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robotd.const import STANDARD_GRAVITY_M_S2

# The chip's white noise at DLPF 42 Hz is ~0.04 °/s rms and ~0.003 g: these are ~10x that,
# well under what a hand or a running motor produces.
GYRO_STILL_STD_DPS = 0.3
ACCEL_STILL_STD_G = 0.02
MAX_WINDOWS = 3


@dataclass(frozen=True)
class CalibrationResult:
    """The bias found (rad/s, chip axes), how still the robot was, and over how much data."""

    bias_rad_s: tuple[float, float, float]
    still: bool
    gyro_std_dps: float
    accel_std_g: float
    samples: int
    windows: int
    temp_c: float | None
    # Mean specific force at rest (m/s², chip axes): gravity plus the accelerometer's
    # offsets; its planar part is the zero the slip detector measures against.
    accel_mean_m_s2: tuple[float, float, float] = (0.0, 0.0, STANDARD_GRAVITY_M_S2)

    def as_dict(self) -> dict[str, object]:
        """For health/stats: bias in °/s (easier to read), the rest as is."""
        return {
            "bias_dps": [math.degrees(b) for b in self.bias_rad_s],
            "still": self.still,
            "gyro_std_dps": self.gyro_std_dps,
            "accel_std_g": self.accel_std_g,
            "samples": self.samples,
            "windows": self.windows,
            "temp_c": self.temp_c,
            "accel_mean_m_s2": list(self.accel_mean_m_s2),
        }


class BiasCalibrator:
    """Feed samples with :meth:`add`; it returns a :class:`CalibrationResult` when done."""

    def __init__(self, window_s: float, *, min_samples: int = 20) -> None:
        self.window_s = window_s
        self.min_samples = min_samples
        self._windows: list[CalibrationResult] = []
        self._start_ns: int | None = None
        self._gyro: list[tuple[float, float, float]] = []
        self._accel: list[tuple[float, float, float]] = []
        self._temp: list[float] = []

    def add(
        self,
        t_ns: int,
        gyro_rad_s: tuple[float, float, float],
        accel_m_s2: tuple[float, float, float],
        temp_c: float | None = None,
    ) -> CalibrationResult | None:
        """One sample; the result once a still window (or the last allowed one) is full."""
        if self._start_ns is None:
            self._start_ns = t_ns
        self._gyro.append(gyro_rad_s)
        self._accel.append(accel_m_s2)
        if temp_c is not None:
            self._temp.append(temp_c)
        if (t_ns - self._start_ns) / 1e9 < self.window_s or len(self._gyro) < self.min_samples:
            return None
        window = self._close_window()
        if window.still:
            return window
        if len(self._windows) >= MAX_WINDOWS:
            best = min(self._windows, key=lambda w: w.gyro_std_dps)
            return CalibrationResult(**{**best.__dict__, "windows": len(self._windows)})
        return None

    def _close_window(self) -> CalibrationResult:
        g = np.degrees(np.asarray(self._gyro))
        a = np.asarray(self._accel) / STANDARD_GRAVITY_M_S2
        gyro_std = float(g.std(axis=0).max())
        accel_std = float(a.std(axis=0).max())
        bias = np.radians(g.mean(axis=0))
        a_mean = a.mean(axis=0) * STANDARD_GRAVITY_M_S2
        result = CalibrationResult(
            bias_rad_s=(float(bias[0]), float(bias[1]), float(bias[2])),
            still=gyro_std < GYRO_STILL_STD_DPS and accel_std < ACCEL_STILL_STD_G,
            gyro_std_dps=gyro_std,
            accel_std_g=accel_std,
            samples=len(self._gyro),
            windows=len(self._windows) + 1,
            temp_c=float(np.mean(self._temp)) if self._temp else None,
            accel_mean_m_s2=(float(a_mean[0]), float(a_mean[1]), float(a_mean[2])),
        )
        self._windows.append(result)
        self._start_ns, self._gyro, self._accel, self._temp = None, [], [], []
        return result
