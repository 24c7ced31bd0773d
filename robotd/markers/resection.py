"""Resection: the camera's position and orientation from bearings to surveyed markers.

The surveyor's problem (three-point resection) with a 360-degree camera, in three steps:

1. **Hypotheses (RANSAC).** With the camera about level, the azimuths of three markers fix
   x, y and yaw. We solve that *linearly*: in the camera frame a marker's horizontal
   position ``q = Rᵀ(p − C)`` is parallel to its measured bearing b, so
   ``b × q = 0`` is one linear equation in ``(cos ψ, sin ψ, t_x, t_y)`` with ``t = −RᵀC``,
   and the null vector of three such rows, scaled to ``cos² + sin² = 1``, is the pose.
   z follows from the elevations. Every triple of distinct markers is one hypothesis; each
   is scored by how many markers it explains (MSAC), so one wrong detection — a misread id,
   a decoy, a marker partly hidden — cannot choose the answer.
2. **Refinement.** All six parameters (x, y, z, roll, pitch, yaw) by nonlinear least
   squares on every corner of every inlier marker: the residual is the difference of unit
   direction vectors, projected on the tangent plane of the measured bearing (radians,
   smooth everywhere: azimuth never wraps, so there is no 358-degree failure at the seam).
   ``scipy.optimize.least_squares`` (Levenberg-Marquardt) is the default; the report's
   BFGS and L-BFGS-B minimise the same sum of squares.
3. **Verification.** While the worst marker's corners miss by more than the gate it is
   rejected and the pose re-solved (one at a time); too few markers left is a failure with
   its reason, never a guess.
   The covariance is ``σ² (JᵀJ)⁻¹`` at the solution with σ the larger of the nominal
   bearing noise and the residuals' own.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares, minimize

from robotd.markers.detect import Observation
from robotd.markers.geometry import FloatArray
from robotd.markers.map import MarkerMap
from robotd.markers.model import CornerResiduals, Pose6

__all__ = ["SOLVERS", "Pose6", "Resection", "solve"]

SOLVERS = ("lsq", "bfgs", "lbfgsb")
MRAD = 1000.0  # rad -> mrad for the scalar cost of BFGS / L-BFGS-B
HYPOTHESIS_GATE_RAD = math.radians(3.0)  # level-camera hypotheses ignore roll/pitch
MAX_TRIPLES = 120  # all triples of up to 10 markers; a random subset beyond
POSITION_SANITY_MARGIN_M = 0.5  # a solution this far outside the room box is not believed


@dataclass(frozen=True)
class Resection:
    """The solver's answer. ``ok`` False means no pose: ``reason`` says why."""

    ok: bool
    reason: str
    pose: Pose6 | None = None
    cov6: FloatArray | None = None  # x, y, z (m) and roll, pitch, yaw (rad), 6x6
    ids: tuple[int, ...] = ()  # markers used (inliers)
    rejected_ids: tuple[int, ...] = ()
    rms_rad: float = math.nan  # RMS angular residual of the used corners
    nfev: int = 0
    extra: dict[str, float] = field(default_factory=dict)

    @property
    def cov_xy_yaw(self) -> FloatArray | None:
        """The EKF's block: x, y (m) and yaw (rad), 3x3."""
        if self.cov6 is None:
            return None
        idx = np.array([0, 1, 5])
        return np.asarray(self.cov6[np.ix_(idx, idx)])


def _level_hypotheses(
    obs: Sequence[Observation], marker_map: MarkerMap, rng: np.random.Generator
) -> FloatArray:
    """Poses (K, 6) [x, y, z, 0, 0, yaw] from triples of distinct markers (linear, level)."""
    centres = np.array([ob.center for ob in obs])
    pts = np.array([marker_map.get(ob.id).center for ob in obs])  # type: ignore[union-attr]
    b = centres[:, :2] / np.maximum(1e-12, np.linalg.norm(centres[:, :2], axis=1, keepdims=True))
    rows = np.stack(
        [
            b[:, 0] * pts[:, 1] - b[:, 1] * pts[:, 0],
            -b[:, 0] * pts[:, 0] - b[:, 1] * pts[:, 1],
            -b[:, 1],
            b[:, 0],
        ],
        axis=1,
    )
    triples = [
        t for t in itertools.combinations(range(len(obs)), 3) if len({obs[i].id for i in t}) == 3
    ]
    if len(triples) > MAX_TRIPLES:
        pick = rng.choice(len(triples), MAX_TRIPLES, replace=False)
        triples = [triples[i] for i in pick]
    if not triples:
        return np.empty((0, 6))
    idx = np.array(triples)
    u = np.linalg.svd(rows[idx])[2][:, -1, :]  # null vectors, (K, 4)
    scale = np.hypot(u[:, 0], u[:, 1])
    good = scale > 1e-9
    u, idx = u[good] / scale[good, None], idx[good]
    c, s, tx, ty = u.T
    cx, cy = -(c * tx - s * ty), -(s * tx + c * ty)
    q = pts[idx, :2] - np.stack([cx, cy], axis=1)[:, None, :]  # (K, 3, 2)
    fwd_x = c[:, None] * q[..., 0] + s[:, None] * q[..., 1]
    fwd_y = -s[:, None] * q[..., 0] + c[:, None] * q[..., 1]
    in_front = (fwd_x * b[idx, 0] + fwd_y * b[idx, 1] > 0).sum(axis=1)
    flip = np.where(in_front < 2, -1.0, 1.0)  # -u: the same position, looking the other way
    c, s = c * flip, s * flip
    rho = np.hypot(pts[idx, 0] - cx[:, None], pts[idx, 1] - cy[:, None])
    el = np.arctan2(centres[idx, 2], np.hypot(centres[idx, 0], centres[idx, 1]))
    z = np.median(pts[idx, 2] - rho * np.tan(el), axis=1)
    zeros = np.zeros_like(c)
    return np.stack([cx, cy, z, zeros, zeros, np.arctan2(s, c)], axis=1)


def _centre_errors(
    hyps: FloatArray, obs: Sequence[Observation], marker_map: MarkerMap
) -> FloatArray:
    """Angle (rad) between predicted and measured centre directions, (K hypotheses, n obs)."""
    pts = np.array([marker_map.get(ob.id).center for ob in obs])  # type: ignore[union-attr]
    meas = np.array([ob.center for ob in obs])
    hyps = np.atleast_2d(hyps)
    cr, sr = np.cos(hyps[:, 3]), np.sin(hyps[:, 3])
    cp, sp = np.cos(hyps[:, 4]), np.sin(hyps[:, 4])
    cy, sy = np.cos(hyps[:, 5]), np.sin(hyps[:, 5])
    r = np.empty((len(hyps), 3, 3))  # Rz(yaw) Ry(pitch) Rx(roll), batched
    r[:, 0, 0], r[:, 0, 1], r[:, 0, 2] = cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr
    r[:, 1, 0], r[:, 1, 1], r[:, 1, 2] = sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr
    r[:, 2, 0], r[:, 2, 1], r[:, 2, 2] = -sp, cp * sr, cp * cr
    d = np.einsum("kni,kij->knj", pts[None, :, :] - hyps[:, None, :3], r)
    cosang = np.sum(d * meas[None], axis=2) / np.linalg.norm(d, axis=2)
    out = np.arccos(np.clip(cosang, -1.0, 1.0))
    return out


def _refine(problem: CornerResiduals, p0: FloatArray, method: str) -> tuple[FloatArray, int]:
    """Least squares of the corner residuals from ``p0``: (pose vector, evaluations)."""
    if method == "lsq":
        # Levenberg-Marquardt (MINPACK): 4 evaluations from a hypothesis or a prior, about
        # a fifth of the trust-region solver's time with a robust loss (measured).
        res = least_squares(problem.residuals, p0, jac=problem.jacobian, method="lm", x_scale="jac")
        return np.asarray(res.x), int(res.nfev)

    def cost(p: FloatArray) -> float:
        r = problem.residuals(p) * MRAD
        return float(r @ r)

    def grad(p: FloatArray) -> FloatArray:
        return np.asarray(2.0 * MRAD**2 * problem.jacobian(p).T @ problem.residuals(p))

    # The report's optimisers on the same sum of squares, in mrad² so that the cost is of
    # order one per corner and scipy's tolerances mean what they say.
    scipy_method = {"bfgs": "BFGS", "lbfgsb": "L-BFGS-B"}[method]
    opts = {"gtol": 1e-8, "maxiter": 500}
    if method == "lbfgsb":
        opts["ftol"] = 1e-14
    res = minimize(cost, p0, jac=grad, method=scipy_method, options=opts)
    return np.asarray(res.x), int(res.nfev)


def solve(
    observations: Sequence[Observation],
    marker_map: MarkerMap,
    *,
    method: str = "lsq",
    initial: Pose6 | None = None,
    min_markers: int = 3,
    bearing_sigma_rad: float = math.radians(0.03),
    outlier_gate_rad: float = math.radians(0.5),
    seed: int = 0,
) -> Resection:
    """Pose from observations of map markers (see the module docstring).

    ``initial``: a prior pose (last fix); it is one more hypothesis, never trusted blindly.
    Raises ValueError for an unknown ``method``; everything else is a Resection.
    """
    if method not in SOLVERS:
        raise ValueError(f"resection method {method!r}: use one of {SOLVERS}")
    obs = [ob for ob in observations if marker_map.get(ob.id) is not None]
    ids = sorted({ob.id for ob in obs})
    if len(ids) < min_markers:
        return Resection(
            False, f"not enough markers: {len(ids)} seen {ids}, need {min_markers}", ids=tuple(ids)
        )
    rng = np.random.default_rng(seed)
    hyps = np.empty((0, 6))
    if initial is not None:
        hyps = initial.vector()[None, :]
    # A prior that explains every marker needs no RANSAC (the tracked case); one that
    # does not is only one hypothesis among the triples'.
    if initial is None or np.any(_centre_errors(hyps, obs, marker_map) >= HYPOTHESIS_GATE_RAD):
        hyps = np.vstack([_level_hypotheses(obs, marker_map, rng), hyps])
    if len(hyps) == 0:
        return Resection(
            False, "no marker geometry to start from (markers in a line?)", ids=tuple(ids)
        )
    err = _centre_errors(hyps, obs, marker_map)  # (K, n)
    # MSAC: inliers count (a duplicate id counts once); truncated error breaks ties.
    id_index = np.array([ids.index(ob.id) for ob in obs])
    inl = err < HYPOTHESIS_GATE_RAD
    per_id = np.zeros((len(hyps), len(ids)), bool)
    for j in range(len(obs)):
        per_id[:, id_index[j]] |= inl[:, j]
    score = per_id.sum(axis=1) - np.minimum(err, HYPOTHESIS_GATE_RAD).sum(axis=1) / (
        HYPOTHESIS_GATE_RAD * (len(obs) + 1)
    )
    k_best = int(np.argmax(score))
    best = hyps[k_best]
    inliers = [ob for ob, ok in zip(obs, inl[k_best], strict=True) if ok]
    p = best.copy()
    nfev = 0
    # Refine, then drop the worst marker while it misses by more than the gate (one at a
    # time: a bad marker drags the others a little), then re-admit markers the level
    # hypothesis misjudged (a tilted camera) once the pose explains them.
    for _ in range(len(obs) + 2):
        if len({ob.id for ob in inliers}) < min_markers:
            break
        p, n = _refine(CornerResiduals(inliers, marker_map), p, method)
        nfev += n
        rms = CornerResiduals(obs, marker_map).per_marker_rms(p)
        member = np.array([any(ob is o for o in inliers) for ob in obs])
        worst = int(np.argmax(np.where(member, rms, -1.0)))
        if rms[worst] > outlier_gate_rad:
            inliers = [ob for ob in inliers if ob is not obs[worst]]
            continue
        extra = [
            ob for ob, e, m in zip(obs, rms, member, strict=True) if not m and e <= outlier_gate_rad
        ]
        if not extra:
            break
        inliers += extra
    used = sorted({ob.id for ob in inliers})
    rejected = sorted({ob.id for ob in obs} - set(used))
    if len(used) < min_markers:
        return Resection(
            False,
            f"inconsistent markers: only {len(used)} of {len(ids)} agree "
            f"(rejected {rejected}), need {min_markers}",
            ids=tuple(used),
            rejected_ids=tuple(rejected),
            nfev=nfev,
        )
    problem = CornerResiduals(inliers, marker_map)
    rms_all = problem.per_marker_rms(p)
    if np.any(rms_all > outlier_gate_rad):
        return Resection(
            False,
            "did not converge to a pose that explains the markers",
            ids=tuple(used),
            rejected_ids=tuple(rejected),
            nfev=nfev,
        )
    r = problem.residuals(p)
    jac = problem.jacobian(p)
    dof = max(1, r.size - 6)
    sigma2 = max(bearing_sigma_rad**2, float(r @ r) / dof)
    try:
        cov = sigma2 * np.linalg.inv(jac.T @ jac)
    except np.linalg.LinAlgError:
        return Resection(
            False,
            "degenerate marker geometry (singular normal matrix)",
            ids=tuple(used),
            rejected_ids=tuple(rejected),
            nfev=nfev,
        )
    cov = (cov + cov.T) / 2
    pose = Pose6.from_vector(p)
    room = marker_map.room
    if room is not None:
        m = POSITION_SANITY_MARGIN_M
        if not (-m <= pose.x <= room.size_x_m + m and -m <= pose.y <= room.size_y_m + m):
            return Resection(
                False,
                f"solution ({pose.x:.2f}, {pose.y:.2f}) m is outside the room",
                ids=tuple(used),
                rejected_ids=tuple(rejected),
                nfev=nfev,
            )
    return Resection(
        True,
        "",
        pose,
        cov,
        tuple(used),
        tuple(rejected),
        float(math.sqrt(float(r @ r) / (r.size / 2))),
        nfev,
    )
