"""The omni camera's mirror calibration: image radius (px) <-> ground distance (m).

Shared by the renderer (robotd.sim.omni) and the vision code that measures on the real
frame (robotd.vision.compass): both must use the one table the camera was calibrated with.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any, overload

import numpy as np
import numpy.typing as npt

from robotd.config.schema import OmniSection
from robotd.errors import ConfigError

FloatArray = npt.NDArray[np.float64]


class MirrorCalibration:
    """The radial mapping of the mirror: image radius (px) <-> ground distance (m).

    A table of increasing pairs, interpolated linearly (monotonic, and the two directions
    are exact inverses); values beyond the table clamp to its ends.

    Raises:
        ConfigError: tables of different lengths, fewer than two points, or not strictly
            increasing.
    """

    def __init__(
        self,
        radius_px: Iterable[float],
        ground_m: Iterable[float],
        *,
        mirror_radius_px: float,
        robot_mask_radius_px: float,
    ) -> None:
        r = np.asarray(list(radius_px), dtype=np.float64)
        g = np.asarray(list(ground_m), dtype=np.float64)
        if r.size != g.size or r.size < 2:
            raise ConfigError(
                f"[omni] calib_radius_px and calib_ground_m need the same length >= 2, "
                f"got {r.size} and {g.size}"
            )
        for name, arr in (("calib_radius_px", r), ("calib_ground_m", g)):
            if not (np.all(np.isfinite(arr)) and np.all(np.diff(arr) > 0) and arr[0] >= 0):
                raise ConfigError(
                    f"[omni] {name} = {arr.tolist()}: must be finite, >= 0 and strictly increasing"
                )
        self.radius_px = r
        self.ground_m = g
        self.mirror_radius_px = float(mirror_radius_px)
        self.robot_mask_radius_px = float(robot_mask_radius_px)

    @classmethod
    def from_config(cls, omni: OmniSection) -> MirrorCalibration:
        """The calibration from the ``[omni]`` config section."""
        return cls(
            omni.calib_radius_px,
            omni.calib_ground_m,
            mirror_radius_px=omni.mirror_radius_px,
            robot_mask_radius_px=omni.robot_mask_radius_px,
        )

    @overload
    def ground_to_radius(self, d_m: float) -> float: ...
    @overload
    def ground_to_radius(self, d_m: npt.NDArray[Any]) -> FloatArray: ...
    def ground_to_radius(self, d_m: float | npt.NDArray[Any]) -> float | FloatArray:
        """Image radius (px from the mirror centre) of the floor ``d_m`` metres away."""
        out = np.interp(d_m, self.ground_m, self.radius_px)
        return float(out) if np.ndim(out) == 0 else np.asarray(out)

    @overload
    def radius_to_ground(self, r_px: float) -> float: ...
    @overload
    def radius_to_ground(self, r_px: npt.NDArray[Any]) -> FloatArray: ...
    def radius_to_ground(self, r_px: float | npt.NDArray[Any]) -> float | FloatArray:
        """Ground distance (m) of the floor seen at image radius ``r_px``."""
        out = np.interp(r_px, self.radius_px, self.ground_m)
        return float(out) if np.ndim(out) == 0 else np.asarray(out)
