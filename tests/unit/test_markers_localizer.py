"""MarkerLocalizer end to end on rendered frames, the report's routes, and markers-eval."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from robotd.angles import wrap_angle
from robotd.cli import main
from robotd.config import load_config
from robotd.errors import ConfigError
from robotd.evaluation.markers import _surveyed
from robotd.markers.localizer import MarkerLocalizer
from robotd.markers.map import Marker, load_marker_map
from robotd.markers.resection import Pose6
from robotd.markers.routes import ROUTE_NAMES, report_route
from robotd.sim.equirect import EquirectRenderer

MAP = load_marker_map()


@pytest.fixture(scope="module")
def renderer() -> EquirectRenderer:
    return EquirectRenderer.from_map(MAP, seed=2)


def frame(renderer: EquirectRenderer, pose: Pose6, seed: int = 0) -> np.ndarray:
    return renderer.render(*pose.vector(), rng=np.random.default_rng(seed))


def assert_close(fix: object, truth: Pose6, cm: float = 1.0, deg: float = 0.05) -> None:
    assert fix.ok, fix.reason  # type: ignore[attr-defined]
    p = fix.pose  # type: ignore[attr-defined]
    assert np.linalg.norm(p.position - truth.position) < cm / 100
    assert abs(wrap_angle(p.yaw - truth.yaw)) < math.radians(deg)


def test_first_fix_searches_then_tracks(renderer: EquirectRenderer) -> None:
    loc = MarkerLocalizer.from_config(load_config())
    route = report_route("u", seed=1)
    for i, t in enumerate((9.0, 9.2, 9.4)):  # in the U-turn: the seam sweeps the markers
        truth = route.pose_at(t)
        fix = loc.locate(frame(renderer, truth, i), t_ns=i)
        assert_close(fix, truth)
        assert fix.mode == ("search" if i == 0 else "track")
        assert fix.n_markers == 8 and fix.ids == tuple(range(8)) and fix.t_ns == i
        cov = fix.cov_xy_yaw
        assert cov is not None and cov.shape == (3, 3)
        assert np.all(np.linalg.eigvalsh(cov) > 0) and np.sqrt(cov[0, 0]) < 0.01
    assert loc.counts["searches"] == 1 and loc.counts["tracked"] == 2


def test_a_prior_from_the_ekf_is_tracked_from(renderer: EquirectRenderer) -> None:
    truth = Pose6(6.0, 4.0, 4.0, 0.002, 0.001, -2.0)
    loc = MarkerLocalizer(MAP)
    loc.set_prior(Pose6(6.05, 3.97, 4.0, 0.0, 0.0, -2.03), t_ns=0)  # 6 cm and 2 deg off
    fix = loc.locate(frame(renderer, truth), t_ns=100_000_000)
    assert_close(fix, truth)
    assert fix.mode == "track" and loc.last_fix == fix.pose


def test_lost_track_falls_back_to_a_search(renderer: EquirectRenderer) -> None:
    loc = MarkerLocalizer(MAP)
    a, b = Pose6(3.0, 3.0, 4.0, 0, 0, 0.0), Pose6(7.0, 7.5, 4.0, 0, 0, 2.5)
    assert loc.locate(frame(renderer, a)).ok
    fix = loc.locate(frame(renderer, b))  # kidnapped: the patches look in the wrong places
    assert_close(fix, b)
    assert fix.mode == "search" and loc.counts["fallbacks"] == 1


def test_no_markers_is_not_a_guess() -> None:
    loc = MarkerLocalizer(MAP)
    fix = loc.locate(np.full((1024, 2048, 3), 128, np.uint8))
    assert not fix.ok and fix.reason.startswith("not enough markers: 0")
    assert math.isnan(fix.x) and fix.cov_xy_yaw is None


def test_two_visible_markers_is_not_enough() -> None:
    assert MAP.room is not None
    two = [m for m in MAP.markers if m.id in (1, 5)]  # the others are gone (or covered)
    r = EquirectRenderer(MAP.room, MAP.dictionary, two, seed=3)
    fix = MarkerLocalizer(MAP).locate(r.render(5.0, 5.0, 4.0, 0.0, 0.0, 0.3))
    assert not fix.ok and "not enough markers: 2" in fix.reason and "need 3" in fix.reason


def test_decoy_marker_does_not_move_the_fix() -> None:
    assert MAP.room is not None
    m2 = MAP.get(2)
    assert m2 is not None
    # marker 2's code also hangs on the west wall: a wrong detection with a valid id
    decoy = Marker(2, np.array([0.0, 5.0, 4.2]), np.array([1.0, 0.0, 0.0]), m2.up, 0.6)
    r = EquirectRenderer(MAP.room, MAP.dictionary, [*MAP.markers, decoy], seed=4)
    truth = Pose6(4.5, 4.0, 4.0, 0.003, -0.002, 1.2)
    fix = MarkerLocalizer(MAP).locate(r.render(*truth.vector()))
    assert_close(fix, truth)
    assert fix.stats["n_observations"] == 9 and 2 in fix.ids


def test_wrong_frame_size_and_bad_map_file(tmp_path: object) -> None:
    loc = MarkerLocalizer(MAP)
    with pytest.raises(ValueError, match="expected 2048x1024"):
        loc.locate(np.zeros((512, 1024, 3), np.uint8))
    with pytest.raises(ConfigError, match="cannot read"):
        MarkerLocalizer.from_config(load_config(overrides=["markers.map_file=/no/such/map.toml"]))


def test_routes_start_and_end_where_the_report_says() -> None:
    ends = {
        "straight": ((5.02, 8.48), (5.05, 4.78)),
        "right": ((4.45, 3.93), (5.24, 8.39)),
        "left": ((4.46, 3.51), (3.57, 8.16)),
        "u": ((3.69, 3.42), (6.05, 3.58)),
    }
    for name in ROUTE_NAMES:
        route = report_route(name, seed=5)
        p0, p1 = route.pose_at(0.0), route.pose_at(route.duration_s)
        assert (p0.x, p0.y) == pytest.approx(ends[name][0], abs=1e-9)
        assert (p1.x, p1.y) == pytest.approx(ends[name][1], abs=1e-9)
        assert p0.z == pytest.approx(4.0, abs=0.004) and p1.z == pytest.approx(3.99, abs=0.004)
    u = report_route("u")
    yaws = [u.pose_at(t).yaw for t in np.linspace(0, u.duration_s, 50)]
    assert max(yaws) == pytest.approx(math.pi / 2) and min(yaws) == pytest.approx(-math.pi / 2)
    with pytest.raises(ValueError, match="unknown route"):
        report_route("zigzag")


def test_surveyed_map_moves_only_the_centres() -> None:
    moved = _surveyed(MAP, np.random.default_rng(0), 0.02)
    assert moved.ids == MAP.ids and "sigma 2.0 cm" in moved.source
    shifts = [
        np.linalg.norm(a.center - b.center) for a, b in zip(moved.markers, MAP.markers, strict=True)
    ]
    assert 0.0 < np.mean(shifts) < 0.1
    assert _surveyed(MAP, np.random.default_rng(0), 0.0) is MAP


def test_markers_eval_json_last_line(capsys: pytest.CaptureFixture[str]) -> None:
    args = ["markers-eval", "--scenario", "straight", "--dt", "4", "--clutter", "2", "--decoy"]
    assert main([*args, "--json"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    result = json.loads(out[-1])
    assert list(result) == ["straight"]
    r = result["straight"]
    assert r["frames"] == 2 and r["solved"] == 2 and r["yaw_failures"] == 0
    assert r["pos_rmse_cm"] < 3.0 and r["yaw_rmse_deg"] < 0.5
    assert r["report"]["rmse_cm"] == 2.45 and r["solutions_per_s"] > 0
    assert r["options"] == {"dt_s": 4.0, "clutter": 2, "decoy": True, "survey_sigma_cm": 0.0}
