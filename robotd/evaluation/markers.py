"""Evaluate marker positioning on the report's routes (``robotd markers-eval``).

Each route is rendered frame by frame with :class:`robotd.sim.equirect.EquirectRenderer`
(rendering is not timed), and every frame goes through the whole pipeline a robot would
run: BGR equirectangular image -> gray -> views -> ArUco -> bearings -> resection. The
localizer starts each route with no prior. ``solutions_per_s`` is frames divided by the
pipeline's wall time over the route (tracking where it can, searching where it must);
``cold_solutions_per_s`` times a ring search on a handful of the same frames;
``solutions_per_cpu_s`` divides by the process's CPU time instead of wall time, which a
machine shared with other work inflates.

Position errors: ``pos_rmse_cm`` is the RMS of the 3D (x, y, z) error vector's length, the
strict measure; ``report_rmse_cm`` is the report's "Total Root Mean Square Error", the mean
of the three per-axis mean squares under one root (smaller by √3 for isotropic errors),
printed beside the report's own figures.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from robotd.angles import wrap_angle
from robotd.errors import ConfigError
from robotd.markers.localizer import MarkerFix, MarkerLocalizer
from robotd.markers.map import Marker, MarkerMap
from robotd.markers.routes import REPORT_FIGURES, REPORT_POSITIONS_PER_S, report_route
from robotd.sim.equirect import EquirectRenderer, Pillar

COLD_SAMPLES = 4  # frames per route timed again with a forced ring search
YAW_FAILURE_DEG = 5.0  # a yaw error beyond this is a failure, not noise


@dataclass(frozen=True)
class EvalOptions:
    """What to render and how often (seconds between frames along the route)."""

    dt_s: float = 0.2
    seed: int = 0
    clutter: int = 0  # random pillars that may hide markers
    decoy: bool = False  # one extra marker on a wall carrying a mapped marker's id
    survey_sigma_m: float = 0.0  # the localizer's map is off the rendered truth by this


def _clutter(rng: np.random.Generator, n: int, route_xy: np.ndarray) -> list[Pillar]:
    """Pillars somewhere in the room, at least 0.8 m from the route."""
    out: list[Pillar] = []
    while len(out) < n:
        x, y = rng.uniform(1.0, 9.0, 2)
        if np.min(np.hypot(route_xy[:, 0] - x, route_xy[:, 1] - y)) > 0.8:
            out.append(
                Pillar(
                    float(x), float(y), float(rng.uniform(0.15, 0.35)), float(rng.uniform(3.0, 5.5))
                )
            )
    return out


def _decoy(marker_map: MarkerMap, rng: np.random.Generator) -> Marker:
    """A copy of one mapped marker's code hung on another wall (a wrong detection)."""
    src = marker_map.markers[int(rng.integers(len(marker_map)))]
    room = marker_map.room
    assert room is not None
    # The opposite wall, mirrored: it reads as the right id in the wrong place.
    c = np.array([room.size_x_m, room.size_y_m, 0.0]) * (np.abs(src.normal) > 0.5) - src.center
    c = np.abs(c)
    c[2] = src.center[2] + 0.3
    return Marker(src.id, c, -src.normal, src.up, src.size_m)


def _surveyed(marker_map: MarkerMap, rng: np.random.Generator, sigma_m: float) -> MarkerMap:
    """The map as a surveyor would have written it: each centre off by N(0, σ) per axis."""
    if sigma_m <= 0:
        return marker_map
    moved = tuple(
        Marker(m.id, m.center + rng.normal(0.0, sigma_m, 3), m.normal, m.up, m.size_m)
        for m in marker_map.markers
    )
    return MarkerMap(
        marker_map.name,
        marker_map.dictionary,
        moved,
        marker_map.room,
        f"{marker_map.source} (surveyed, sigma {sigma_m * 100:.1f} cm)",
    )


def evaluate_route(
    name: str,
    marker_map: MarkerMap,
    make_localizer: Callable[[MarkerMap], MarkerLocalizer],
    opts: EvalOptions,
    *,
    width: int = 2048,
    height: int = 1024,
) -> dict[str, Any]:
    """Render one route, localize every frame, return its figures (cm, deg, per s)."""
    route = report_route(name, seed=opts.seed)
    rng = np.random.default_rng([opts.seed, len(name), ord(name[0])])
    markers = list(marker_map.markers)
    if opts.decoy:
        markers.append(_decoy(marker_map, rng))
    if marker_map.room is None:
        raise ConfigError(
            f"marker map {marker_map.source} has no [room]: markers-eval renders the room, "
            "add [room] size_x_m / size_y_m / height_m"
        )
    renderer = EquirectRenderer(
        marker_map.room,
        marker_map.dictionary,
        markers,
        width=width,
        height=height,
        seed=int(rng.integers(1 << 31)),
    )
    times = np.arange(0.0, route.duration_s + 1e-9, opts.dt_s)
    route_xy = np.array([route.xy_heading_at(t)[:2] for t in times])
    clutter = _clutter(rng, opts.clutter, route_xy)
    believed = _surveyed(marker_map, rng, opts.survey_sigma_m)
    loc = make_localizer(believed)
    errs, yaw_errs, roll_errs, pitch_errs, modes = [], [], [], [], []
    failures: list[str] = []
    used: list[int] = []
    rejected = 0
    pipeline_s = cpu_s = 0.0
    cold_s: list[float] = []
    cold_at = set(np.linspace(0, len(times) - 1, COLD_SAMPLES).round().astype(int).tolist())
    for i, t in enumerate(times):
        truth = route.pose_at(float(t))
        img = renderer.render(
            truth.x, truth.y, truth.z, truth.roll, truth.pitch, truth.yaw, clutter=clutter, rng=rng
        )
        t0, c0 = time.perf_counter(), time.process_time()
        fix: MarkerFix = loc.locate(img, t_ns=round(float(t) * 1e9))  # the frame's sim time
        pipeline_s += time.perf_counter() - t0
        cpu_s += time.process_time() - c0
        if i in cold_at:
            cold = make_localizer(believed)
            t1 = time.perf_counter()
            cold.locate(img, force_search=True)
            cold_s.append(time.perf_counter() - t1)
        if not fix.ok:
            failures.append(f"t={t:.1f}s: {fix.reason}")
            continue
        errs.append([fix.x - truth.x, fix.y - truth.y, fix.z - truth.z])
        yaw_errs.append(float(wrap_angle(fix.yaw - truth.yaw)))
        roll_errs.append(float(wrap_angle(fix.roll - truth.roll)))
        pitch_errs.append(float(wrap_angle(fix.pitch - truth.pitch)))
        modes.append(fix.mode)
        used.append(fix.n_markers)
        rejected += len(fix.rejected_ids)
    return _summary(
        name,
        len(times),
        np.array(errs).reshape(-1, 3),
        np.array(yaw_errs),
        np.array(roll_errs),
        np.array(pitch_errs),
        failures,
        {
            "wall_s": pipeline_s,
            "cpu_s": cpu_s,
            "markers_used": float(np.mean(used or [0])),
            "rejections": float(rejected),
        },
        cold_s,
        modes,
        loc,
    )


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(a**2))) if a.size else math.nan


def _summary(
    name: str,
    frames: int,
    e: np.ndarray,
    yaw: np.ndarray,
    roll: np.ndarray,
    pitch: np.ndarray,
    failures: list[str],
    timing: dict[str, float],
    cold_s: list[float],
    modes: list[str],
    loc: MarkerLocalizer,
) -> dict[str, Any]:
    cm, deg = 100.0, math.degrees(1.0)
    norm = np.linalg.norm(e, axis=1) if e.size else np.array([])
    yaw_abs = np.abs(yaw) * deg
    report = REPORT_FIGURES[name]
    return {
        "frames": frames,
        "solved": len(e),
        "failed": len(failures),
        "failures": failures[:5],
        "pos_rmse_cm": _rms(norm) * cm,
        "pos_max_cm": float(norm.max()) * cm if norm.size else math.nan,
        "report_rmse_cm": float(np.sqrt(np.mean(e**2))) * cm if e.size else math.nan,
        "xy_rmse_cm": _rms(np.linalg.norm(e[:, :2], axis=1)) * cm if e.size else math.nan,
        "axis_rmse_cm": [_rms(e[:, k]) * cm for k in range(3)],
        "axis_max_cm": [
            float(np.abs(e[:, k]).max()) * cm if e.size else math.nan for k in range(3)
        ],
        "yaw_rmse_deg": _rms(yaw) * deg,
        "yaw_max_deg": float(yaw_abs.max()) if yaw.size else math.nan,
        "yaw_failures": int(np.sum(yaw_abs > YAW_FAILURE_DEG)),
        "roll_rmse_deg": _rms(roll) * deg,
        "pitch_rmse_deg": _rms(pitch) * deg,
        "solutions_per_s": frames / timing["wall_s"] if timing["wall_s"] > 0 else math.nan,
        "ms_per_frame": 1000.0 * timing["wall_s"] / max(1, frames),
        # CPU seconds of this process (all its threads) per frame: what the pipeline costs
        # whatever else the machine is doing; wall time on a busy machine is longer.
        "cpu_ms_per_frame": 1000.0 * timing["cpu_s"] / max(1, frames),
        "solutions_per_cpu_s": frames / timing["cpu_s"] if timing["cpu_s"] > 0 else math.nan,
        "cold_solutions_per_s": len(cold_s) / sum(cold_s) if cold_s else math.nan,
        "tracked_frames": modes.count("track"),
        "mean_markers_used": timing["markers_used"],
        "rejected_markers": int(timing["rejections"]),
        "searches": loc.counts["searches"],
        "report": {
            "rmse_cm": report.rmse_cm,
            "max_cm": list(report.max_cm),
            "yaw_rmse_deg": report.yaw_rmse_deg,
            "positions_per_s": list(REPORT_POSITIONS_PER_S),
        },
    }
