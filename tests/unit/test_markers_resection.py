"""The resection solver on synthetic bearings (no images): exact, noisy, wrong, too few."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robotd.angles import wrap_angle
from robotd.markers.detect import Observation
from robotd.markers.geometry import world_to_camera_dirs
from robotd.markers.map import MarkerMap, load_marker_map
from robotd.markers.resection import Pose6, solve

MAP = load_marker_map()


def observe(
    pose: Pose6,
    marker_map: MarkerMap = MAP,
    *,
    noise_rad: float = 0.0,
    ids: list[int] | None = None,
    rng: np.random.Generator | None = None,
) -> list[Observation]:
    """Bearings a perfect (or noisy) detector would report from ``pose``."""
    rng = rng or np.random.default_rng(0)
    out = []
    for m in marker_map.markers:
        if ids is not None and m.id not in ids:
            continue
        c = world_to_camera_dirs(m.corners(), pose.position, pose.r_wc)
        c = c + rng.normal(0.0, noise_rad, c.shape)
        c /= np.linalg.norm(c, axis=1, keepdims=True)
        centre = world_to_camera_dirs(m.center[None], pose.position, pose.r_wc)[0]
        out.append(Observation(m.id, c, centre, "synthetic", 20.0))
    return out


POSES = [
    Pose6(5.02, 8.48, 4.0, 0.0, 0.0, -math.pi / 2),
    Pose6(3.7, 3.4, 3.99, 0.01, -0.008, math.pi - 1e-3),  # yaw at the wrap
    Pose6(6.05, 7.0, 4.02, -0.02, 0.015, -math.pi + 1e-3),
    Pose6(1.2, 8.7, 3.5, 0.05, 0.04, 0.3),  # near a corner, tilted
]


@pytest.mark.parametrize("method", ["lsq", "bfgs", "lbfgsb"])
@pytest.mark.parametrize("truth", POSES)
def test_exact_bearings_give_the_exact_pose(truth: Pose6, method: str) -> None:
    r = solve(observe(truth), MAP, method=method)
    assert r.ok, r.reason
    assert r.pose is not None
    assert np.linalg.norm(r.pose.position - truth.position) < 1e-4
    for a, b in zip(r.pose.vector()[3:], truth.vector()[3:], strict=True):
        assert abs(wrap_angle(a - b)) < 1e-5
    assert r.ids == tuple(range(8)) and r.rejected_ids == ()


def test_noisy_bearings_and_a_covariance_that_matches_the_scatter() -> None:
    rng = np.random.default_rng(3)
    truth = POSES[0]
    sigma = math.radians(0.03)
    errs, covs = [], []
    for _ in range(40):
        r = solve(observe(truth, noise_rad=sigma, rng=rng), MAP, bearing_sigma_rad=sigma)
        assert r.ok and r.pose is not None and r.cov_xy_yaw is not None
        errs.append([r.pose.x - truth.x, r.pose.y - truth.y, wrap_angle(r.pose.yaw - truth.yaw)])
        covs.append(r.cov_xy_yaw)
    errs_a = np.array(errs)
    cov = np.mean(covs, axis=0)
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    ratio = errs_a.var(axis=0) / np.diag(cov)
    assert np.all((ratio > 0.3) & (ratio < 3.0)), ratio  # honest to a factor of ~2


def test_one_wrong_detection_is_rejected() -> None:
    truth = POSES[1]
    obs = observe(truth)
    wrong = obs[2]  # marker 2's corners reported with marker 6's id (a misread code)
    obs = [o for o in obs if o.id not in (2, 6)]
    obs.append(Observation(6, wrong.corners, wrong.center, "synthetic", 20.0))
    r = solve(obs, MAP)
    assert r.ok, r.reason
    assert r.pose is not None and np.linalg.norm(r.pose.position - truth.position) < 1e-3
    assert r.rejected_ids == (6,)


def test_decoy_with_a_duplicate_id_is_rejected() -> None:
    truth = POSES[0]
    obs = observe(truth)
    # a second "marker 4" seen where marker 0 would be: two sightings of one id
    obs.append(Observation(4, obs[0].corners, obs[0].center, "synthetic", 20.0))
    r = solve(obs, MAP)
    assert r.ok and r.pose is not None
    assert np.linalg.norm(r.pose.position - truth.position) < 1e-3
    assert 4 in r.ids  # the real marker 4 is still used


@pytest.mark.parametrize("n", [0, 1, 2])
def test_too_few_markers_is_a_clear_no(n: int) -> None:
    r = solve(observe(POSES[0], ids=list(range(n))), MAP)
    assert not r.ok and r.pose is None and r.cov6 is None
    assert r.reason.startswith("not enough markers") and "need 3" in r.reason


def test_three_markers_one_wrong_is_refused_not_guessed() -> None:
    truth = POSES[0]
    four = observe(truth, ids=[4])[0]
    # marker 5 "seen" where marker 4 is: with only three markers nothing can outvote it
    obs = [*observe(truth, ids=[0, 3]), Observation(5, four.corners, four.center, "s", 20.0)]
    r = solve(obs, MAP)
    assert not r.ok and r.pose is None
    assert "markers" in r.reason


def test_unknown_ids_do_not_count() -> None:
    obs = observe(POSES[0], ids=[0, 1])
    obs.append(Observation(42, obs[0].corners, obs[0].center, "synthetic", 20.0))
    r = solve(obs, MAP)
    assert not r.ok and "not enough markers: 2" in r.reason


def test_prior_pose_is_only_a_hypothesis() -> None:
    truth = POSES[2]
    bad_prior = Pose6(2.0, 2.0, 4.0, 0.0, 0.0, 0.0)
    r = solve(observe(truth), MAP, initial=bad_prior)
    assert r.ok and r.pose is not None
    assert np.linalg.norm(r.pose.position - truth.position) < 1e-4


def test_unknown_method_is_a_value_error() -> None:
    with pytest.raises(ValueError, match="lsq"):
        solve([], MAP, method="newton")


def test_analytic_jacobian_matches_finite_differences() -> None:
    from robotd.markers.model import CornerResiduals

    truth = POSES[3]
    problem = CornerResiduals(observe(truth, noise_rad=0.001), MAP)
    p = truth.vector() + np.array([0.02, -0.01, 0.03, 0.01, -0.02, 0.05])
    h = 1e-6
    numeric = np.stack(
        [
            (problem.residuals(p + h * e) - problem.residuals(p - h * e)) / (2 * h)
            for e in np.eye(6)
        ],
        axis=1,
    )
    assert np.allclose(problem.jacobian(p), numeric, atol=1e-7)
