"""ArUco on re-projections of rendered equirectangular frames: the seam and view boundaries.

The report's U route failed by 358 degrees of yaw when a marker was split across cube
faces. Here a marker is put exactly on the image seam, on a cube-face boundary and in the
overlap of two search views: each must be found exactly once, at the right bearing.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from robotd.angles import wrap_angle
from robotd.markers.detect import MarkerDetector, Observation
from robotd.markers.geometry import (
    angle_between,
    bearing_to_equirect,
    vector_to_bearing,
    world_to_camera_dirs,
)
from robotd.markers.map import load_marker_map
from robotd.markers.resection import Pose6
from robotd.sim.equirect import EquirectRenderer, Pillar

MAP = load_marker_map()
W, H = 2048, 1024
PX_PER_RAD = W / (2 * math.pi)


@pytest.fixture(scope="module")
def renderer() -> EquirectRenderer:
    return EquirectRenderer.from_map(MAP, seed=11)


@pytest.fixture(scope="module")
def detector() -> MarkerDetector:
    return MarkerDetector(MAP, W, H)


def pose_with_marker_at(marker_id: int, az: float, x: float = 5.0, y: float = 5.0) -> Pose6:
    """A level camera at (x, y, 4) turned so that ``marker_id`` is at camera azimuth ``az``."""
    m = MAP.get(marker_id)
    assert m is not None
    world_az = math.atan2(m.center[1] - y, m.center[0] - x)
    return Pose6(x, y, 4.0, 0.0, 0.0, world_az - az)


def corner_errors_px(obs: list[Observation], pose: Pose6) -> np.ndarray:
    errs = []
    for ob in obs:
        m = MAP.get(ob.id)
        assert m is not None
        truth = world_to_camera_dirs(m.corners(), pose.position, pose.r_wc)
        errs.append(angle_between(truth, ob.corners) * PX_PER_RAD)
    return np.concatenate(errs)


def render(renderer: EquirectRenderer, pose: Pose6, **kw: object) -> np.ndarray:
    rng = np.random.default_rng(5)
    v = pose.vector()
    return renderer.render(*v, rng=rng, **kw)  # type: ignore[arg-type]


def test_marker_on_the_seam_is_found_once(
    renderer: EquirectRenderer, detector: MarkerDetector
) -> None:
    pose = pose_with_marker_at(4, math.pi)
    m = MAP.get(4)
    assert m is not None
    # the premise: the marker really is split between the image's left and right edges
    az, el = vector_to_bearing(world_to_camera_dirs(m.corners(), pose.position, pose.r_wc))
    u, _ = bearing_to_equirect(az, el, W, H)
    assert u.min() < 20 and u.max() > W - 20
    img = render(renderer, pose)
    obs = detector.search(img)
    assert sorted(o.id for o in obs) == list(range(8))  # all, each once
    assert corner_errors_px(obs, pose).max() < 0.5
    seam = next(o for o in obs if o.id == 4)
    az_seen, el_seen = seam.bearings()  # centre, then the four corners
    assert abs(az_seen[0]) == pytest.approx(math.pi, abs=0.002)
    assert (az_seen[1:] > 0).sum() == 2  # two corners left of the seam, two right of it
    truth_az, truth_el = vector_to_bearing(
        world_to_camera_dirs(m.center[None], pose.position, pose.r_wc)
    )
    assert abs(wrap_angle(az_seen[0] - truth_az[0])) < 0.3 / PX_PER_RAD
    assert abs(el_seen[0] - truth_el[0]) < 0.3 / PX_PER_RAD


@pytest.mark.parametrize("az_deg", [45.0, 67.5, 135.0, -45.0])
def test_marker_on_a_view_or_cube_face_boundary_is_found_once(
    renderer: EquirectRenderer, detector: MarkerDetector, az_deg: float
) -> None:
    # 45/135/-45: where a cube map's faces meet (and the edges of two ring views);
    # 67.5: the middle of the overlap of two ring views (seen whole in both)
    pose = pose_with_marker_at(2, math.radians(az_deg), x=4.0, y=4.0)
    obs = detector.search(render(renderer, pose))
    ids = [o.id for o in obs]
    assert ids.count(2) == 1 and sorted(set(ids)) == list(range(8)) and len(ids) == 8
    assert corner_errors_px(obs, pose).max() < 0.5


def test_edge_fit_corners_are_unbiased(renderer: EquirectRenderer) -> None:
    pose = Pose6(4.4, 6.1, 4.0, 0.004, -0.006, 0.7)
    img = render(renderer, pose)
    refined = MarkerDetector(MAP, W, H).search(img)
    errs = corner_errors_px(refined, pose)
    assert errs.mean() < 0.15  # ArUco's own corners (cornerSubPix) sit ~0.35 px inside
    radial = []
    for ob in refined:
        m = MAP.get(ob.id)
        assert m is not None
        truth = world_to_camera_dirs(m.corners(), pose.position, pose.r_wc)
        centre = world_to_camera_dirs(m.center[None], pose.position, pose.r_wc)[0]
        out = truth - centre
        out /= np.linalg.norm(out, axis=1, keepdims=True)
        radial.extend(np.sum((ob.corners - truth) * out, axis=1) * PX_PER_RAD)
    assert abs(float(np.mean(radial))) < 0.08


def test_tracking_patches_find_markers_at_the_seam(
    renderer: EquirectRenderer, detector: MarkerDetector
) -> None:
    pose = pose_with_marker_at(6, -math.pi + 0.01)
    img = render(renderer, pose)
    predictions = []
    for m in MAP.markers:
        centre = world_to_camera_dirs(m.center[None], pose.position, pose.r_wc)[0]
        predictions.append((m, centre, math.radians(10.0)))
    obs = detector.track(img, predictions)
    assert sorted(o.id for o in obs) == list(range(8))
    assert corner_errors_px(obs, pose).max() < 0.5
    assert all(o.view.startswith("track") for o in obs)


def test_hidden_markers_are_absent_not_invented(
    renderer: EquirectRenderer, detector: MarkerDetector
) -> None:
    pose = Pose6(5.0, 5.0, 4.0, 0.0, 0.0, 0.0)
    m = MAP.get(3)
    assert m is not None
    # a pillar on the line of sight to marker 3, 1.5 m in front of the camera
    d = (m.center[:2] - pose.position[:2]) / np.linalg.norm(m.center[:2] - pose.position[:2])
    px, py = pose.position[:2] + 1.5 * d
    img = render(renderer, pose, clutter=[Pillar(float(px), float(py), 0.3, 5.5)])
    ids = sorted(o.id for o in detector.search(img))
    assert ids == [0, 1, 2, 4, 5, 6, 7]


def test_gray_and_bgr_frames_and_size_check(
    renderer: EquirectRenderer, detector: MarkerDetector
) -> None:
    img = render(renderer, Pose6(5.5, 4.5, 4.0, 0.0, 0.0, 2.0))
    gray = detector.gray(img)
    assert len(detector.search(gray)) == len(detector.search(img)) == 8
    with pytest.raises(ValueError, match="expected 2048x1024"):
        detector.search(img[:, :1000])
