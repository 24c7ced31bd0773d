"""Benchmark stages of the angle-of-arrival marker localizer (target: >= 30 solutions/s).

All on 2048 x 1024 equirectangular frames of the report's room rendered once in setup
(rendering is not timed), with the daemon's config (``markers.*``, OpenCV threads
included):

* ``markers.locate.track``: ``MarkerLocalizer.locate`` on a frame of the U route with the
  previous frame's fix as prior (patches around the predicted bearings, edge fits,
  resection) - the steady state on a moving robot, end to end from the BGR image;
* ``markers.locate.search``: the same frame with no prior (ring of 8 views);
* ``markers.solve``: the resection alone (RANSAC + least squares + covariance) on the
  detected observations of that frame;
* ``markers.render``: the simulator's renderer, one frame (for sizing the evaluation).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from robotd.bench.core import Stage
from robotd.config import Config
from robotd.markers.localizer import MarkerLocalizer
from robotd.markers.resection import solve
from robotd.markers.routes import report_route
from robotd.sim.equirect import EquirectRenderer

ROUTE_T_S = (9.0, 9.2)  # in the U-turn: markers sweep across the image seam


def _frames() -> tuple[MarkerLocalizer, list[Any]]:
    loc = MarkerLocalizer.from_config(Config())
    renderer = EquirectRenderer.from_map(loc.map, seed=9)
    route = report_route("u", seed=9)
    return loc, [renderer.render(*route.pose_at(t).vector()) for t in ROUTE_T_S]


def _track() -> Callable[[], Any]:
    loc, (first, second) = _frames()
    prior = loc.locate(first, t_ns=0)

    def run() -> Any:
        loc.set_prior(prior.pose, 0)  # the same prior every call
        fix = loc.locate(second, t_ns=200_000_000)
        assert fix.ok and fix.mode == "track", fix.reason
        return fix

    return run


def _search() -> Callable[[], Any]:
    loc, (_, frame) = _frames()
    return lambda: loc.locate(frame, force_search=True)


def _solve() -> Callable[[], Any]:
    loc, (_, frame) = _frames()
    obs = loc.detector.search(frame)
    return lambda: solve(obs, loc.map, method="lsq")


def _render() -> Callable[[], Any]:
    loc, _ = _frames()
    renderer = EquirectRenderer.from_map(loc.map, seed=3)
    pose = report_route("u").pose_at(9.0)
    return lambda: renderer.render(*pose.vector())


def stages() -> list[Stage]:
    """Tracked and cold localization, the solver alone, and one rendered frame."""
    return [
        Stage("markers.locate.track", _track, n=60, warmup=5),
        Stage("markers.locate.search", _search, n=30, warmup=3),
        Stage("markers.solve", _solve, n=100, warmup=5),
        Stage("markers.render", _render, n=10, warmup=1),
    ]
