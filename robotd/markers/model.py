"""The bearing measurement model shared by the solvers: pose, corner residuals, Jacobian.

A pose is ``[x, y, z, roll, pitch, yaw]`` (m, rad; frames in geometry.py). The residual of
one corner is the difference between the predicted and the measured unit direction,
projected on two tangent vectors of the measured one: two small angles in radians,
smooth everywhere on the sphere (no azimuth wrap, no pole).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from robotd.angles import wrap_angle
from robotd.markers.detect import Observation
from robotd.markers.geometry import (
    FloatArray,
    rot_x,
    rot_y,
    rot_z,
    rpy_to_matrix,
    tangent_basis,
)
from robotd.markers.map import MarkerMap


@dataclass(frozen=True)
class Pose6:
    """Camera pose: position (m, world frame) and roll, pitch, yaw (rad, geometry.py)."""

    x: float
    y: float
    z: float
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0

    @classmethod
    def from_vector(cls, v: Sequence[float] | FloatArray) -> Pose6:
        """From ``[x, y, z, roll, pitch, yaw]``; angles wrapped."""
        return cls(
            float(v[0]),
            float(v[1]),
            float(v[2]),
            float(wrap_angle(v[3])),
            float(wrap_angle(v[4])),
            float(wrap_angle(v[5])),
        )

    def vector(self) -> FloatArray:
        """``[x, y, z, roll, pitch, yaw]``."""
        return np.array([self.x, self.y, self.z, self.roll, self.pitch, self.yaw])

    @property
    def position(self) -> FloatArray:
        """(x, y, z) in metres."""
        return np.array([self.x, self.y, self.z])

    @property
    def r_wc(self) -> FloatArray:
        """Camera-to-world rotation."""
        return rpy_to_matrix(self.roll, self.pitch, self.yaw)


class CornerResiduals:
    """The measurement model of the corners of some observations: their world points,
    measured directions and tangent bases; residuals and Jacobian for a pose vector
    ``[x, y, z, roll, pitch, yaw]`` (m, rad)."""

    def __init__(self, obs: Sequence[Observation], marker_map: MarkerMap) -> None:
        self.obs = list(obs)
        world, meas = [], []
        for ob in self.obs:
            marker = marker_map.get(ob.id)
            assert marker is not None
            world.append(marker.corners())
            meas.append(ob.corners)
        self.world = np.concatenate(world)  # (4n, 3)
        self.meas = np.concatenate(meas)
        self.e1, self.e2 = tangent_basis(self.meas)

    def residuals(self, p: FloatArray) -> FloatArray:
        """Tangent-plane angular errors (rad): all e1 components, then all e2 components."""
        r_wc = rpy_to_matrix(p[3], p[4], p[5])
        d = (self.world - p[:3]) @ r_wc
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        diff = d - self.meas
        return np.concatenate([np.sum(diff * self.e1, axis=1), np.sum(diff * self.e2, axis=1)])

    def jacobian(self, p: FloatArray) -> FloatArray:
        """Analytic d(residuals)/d[x, y, z, roll, pitch, yaw] (the solver calls it often)."""
        roll, pitch, yaw = p[3], p[4], p[5]
        rx, ry, rz = rot_x(roll), rot_y(pitch), rot_z(yaw)
        r_wc = rz @ ry @ rx
        dz = np.array(
            [
                [-math.sin(yaw), -math.cos(yaw), 0.0],
                [math.cos(yaw), -math.sin(yaw), 0.0],
                [0.0, 0.0, 0.0],
            ]
        )
        dy = np.array(
            [
                [-math.sin(pitch), 0.0, math.cos(pitch)],
                [0.0, 0.0, 0.0],
                [-math.cos(pitch), 0.0, -math.sin(pitch)],
            ]
        )
        dx = np.array(
            [
                [0.0, 0.0, 0.0],
                [0.0, -math.sin(roll), -math.cos(roll)],
                [0.0, math.cos(roll), -math.sin(roll)],
            ]
        )
        v = self.world - p[:3]  # (N, 3) world offsets
        d = v @ r_wc  # camera-frame offsets, row form of R^T v
        norm = np.linalg.norm(d, axis=1, keepdims=True)
        u = d / norm
        # d/dp of d: position -> -R^T, angle k -> (dR/dk)^T v
        dd = np.empty((len(v), 3, 6))
        dd[:, :, 0:3] = -r_wc.T[None, :, :]
        dd[:, :, 3] = v @ (rz @ ry @ dx)
        dd[:, :, 4] = v @ (rz @ dy @ rx)
        dd[:, :, 5] = v @ (dz @ ry @ rx)

        # du = (I - u u^T) dd / |d|; project on e1, e2
        def project(e: FloatArray) -> FloatArray:
            eu = np.sum(e * u, axis=1, keepdims=True)
            w = (e - eu * u) / norm  # (N, 3)
            return np.einsum("ni,nij->nj", w, dd)

        return np.concatenate([project(self.e1), project(self.e2)])

    def per_marker_rms(self, p: FloatArray) -> FloatArray:
        """RMS angular miss (rad) of each observation's four corners at pose ``p``."""
        r = self.residuals(p)
        n = len(self.obs)
        sq = (r[: 4 * n] ** 2 + r[4 * n :] ** 2).reshape(n, 4)
        return np.asarray(np.sqrt(sq.mean(axis=1)))
