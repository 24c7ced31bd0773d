"""The simulated world, clock and trajectories."""

from __future__ import annotations

import asyncio
import math
import time

import numpy as np
import pytest

from robotd.angles import wrap_angle
from robotd.config import load_config
from robotd.sim import trajectories as tr
from robotd.sim.clock import SimClock
from robotd.sim.world import World


@pytest.fixture(scope="module")
def cfg():
    return load_config(env={}, overrides=["sim.opponents=0"])


def _drive(world: World, vx: float, vy: float, om: float, seconds: float, dt: float = 0.01) -> None:
    for _ in range(round(seconds / dt)):
        world.step(dt, world.drive.wheel_speeds(vx, vy, om, world.pose[2]))


def test_wheels_move_the_body_less_slip(cfg):
    w = World(cfg, seed=0, start=(2.0, 2.0, 0.3))
    _drive(w, 0.6, 0.2, 0.0, 2.0)
    x, y, th = w.pose
    # Two seconds at (0.6, 0.2) m/s, minus the traction ramp and 3 % slip.
    assert x - 2.0 == pytest.approx(1.2 * (1 - cfg.sim.slip_frac), rel=0.06)
    assert y - 2.0 == pytest.approx(0.4 * (1 - cfg.sim.slip_frac), rel=0.1)
    assert th == pytest.approx(0.3, abs=0.02)
    vx, _vy, _ = w.velocity
    assert vx == pytest.approx(0.6 * (1 - cfg.sim.slip_frac), rel=0.1)
    assert w.t_s == pytest.approx(2.0)


def test_turning_in_place_and_odometry_disagrees_with_truth(cfg):
    w = World(cfg, seed=1, start=(3.0, 4.0, 0.0))
    _drive(w, 0.0, 0.0, 1.0, math.pi / 2)
    assert w.pose[2] == pytest.approx(math.pi / 2 * (1 - 2 * cfg.sim.slip_frac), abs=0.05)
    assert math.hypot(w.pose[0] - 3.0, w.pose[1] - 4.0) < 0.01


def test_traction_limits_acceleration(cfg):
    w = World(cfg, seed=0, start=(1.0, 1.0, math.pi / 2))
    wheels = w.drive.wheel_speeds(0.0, 3.0, 0.0, w.pose[2])
    w.step(0.05, wheels)
    speed = math.hypot(*w.velocity[:2])
    assert speed <= cfg.sim.traction_accel_m_s2 * 0.05 * 1.2  # not 3 m/s at once


def test_spinning_while_driving_straight_needs_no_traction(cfg):
    # 1.8 m/s along +y_f while spinning at 4 rad/s: the wheels' robot-frame command turns at
    # 7.2 m/s² (over the 6 m/s² traction limit), but the body's momentum needs no force to
    # keep its course, so it goes straight (it used to lag and curve with the spin).
    w = World(cfg, seed=2, start=(3.0, 1.0, 0.0))
    _drive(w, 0.0, 1.8, 0.0, 1.0, dt=0.005)  # up to speed
    x0, y0 = w.pose[:2]
    _drive(w, 0.0, 1.8, 4.0, 1.0, dt=0.005)
    x1, y1 = w.pose[:2]
    assert abs(x1 - x0) < 0.05
    assert y1 - y0 == pytest.approx(1.8 * (1 - cfg.sim.slip_frac), rel=0.05)
    vx, vy, _ = w.velocity
    assert math.hypot(vx, vy - 1.8 * (1 - cfg.sim.slip_frac)) < 0.1


def test_carpet_edge_and_kidnap(cfg):
    w = World(cfg, seed=0, start=(1.0, 1.0, math.pi / 2))
    _drive(w, -1.5, 0.0, 0.0, 3.0)
    assert w.pose[0] >= w.field.carpet[0] + w.radius_m - 1e-9
    assert w.contacts > 0
    w.kidnap(5.0, 7.0, 4.0)
    assert w.pose == pytest.approx((5.0, 7.0, 4.0 - 2 * math.pi))
    assert w.velocity == (0.0, 0.0, 0.0)


def test_opponents_move_and_block(cfg):
    w = World(load_config(env={}, overrides=["sim.opponents=3"]), seed=2)
    before = w.obstacles
    _drive(w, 0.0, 0.0, 0.0, 1.0)
    after = w.obstacles
    assert len(after) == 3 and after != before
    ox, oy, r = after[0]
    w.kidnap(ox + 2 * r + 0.3, oy, 0.0)
    for _ in range(100):  # drive at it along -x
        w.step(0.01, w.drive.wheel_speeds(-1.0, 0.0, 0.0, w.pose[2]))
        ox, oy, r = w.obstacles[0]
        assert math.hypot(w.pose[0] - ox, w.pose[1] - oy) >= 2 * r - 1e-6


def test_ball_rolls_slows_and_is_pushed(cfg):
    w = World(cfg, seed=0, start=(1.0, 1.0, 0.0))
    w.place_ball(3.0, 4.0, 1.0, 0.0)
    _drive(w, 0.0, 0.0, 0.0, 1.0)
    bx, by = w.ball
    assert 3.7 < bx < 4.0 and by == pytest.approx(4.0)  # 1 m/s less 0.4 m/s² friction
    w.place_ball(w.pose[0] + w.radius_m + 0.12, w.pose[1])
    _drive(w, 0.5, 0.0, 0.0, 0.5)
    assert w.ball[0] > w.pose[0] + w.radius_m  # still ahead: pushed, not run over


def test_lighting_drifts_slowly(cfg):
    w = World(cfg, seed=3)
    gains = []
    for _ in range(600):
        w.step(0.1, np.zeros(4))
        gains.append(w.lighting.gain)
    assert min(gains) >= 0.6 and max(gains) <= 1.4
    assert np.max(np.abs(np.diff(gains))) < 0.05 and np.ptp(gains) > 0.01


def test_fast_clock_only_moves_when_ticked():
    c = SimClock(realtime=False, start_ns=1000)
    assert c.now_ns() == 1000
    t0 = time.monotonic()
    for _ in range(100):
        c.tick(1.0)
    assert time.monotonic() - t0 < 0.5
    assert c.now_ns() == 1000 + 100 * 1_000_000_000 and c.t_s == pytest.approx(100.0)
    with pytest.raises(ValueError):
        c.tick(-1.0)


def test_realtime_clock_paces_ticks():
    c = SimClock(realtime=True)
    t0 = time.monotonic()
    for _ in range(5):
        c.tick(0.02)
    assert time.monotonic() - t0 >= 0.095
    assert abs(c.now_ns() - time.monotonic_ns()) < 50_000_000


async def test_async_tick_does_not_block_the_loop():
    c = SimClock(realtime=True)
    other = asyncio.create_task(asyncio.sleep(0.01))
    await c.tick_async(0.05)
    assert other.done()
    fast = SimClock(realtime=False)
    assert await fast.tick_async(2.0) == fast.now_ns()


@pytest.mark.parametrize(
    "make",
    [
        lambda: tr.straight((1, 1), (4, 5), speed_m_s=1.2),
        lambda: tr.turns(),
        lambda: tr.lawn_mower((0.5, 0.5, 3.0, 2.0), spacing_m=0.5),
        lambda: tr.match_random(4, 20.0),
        *[lambda name=name: tr.report_route(name) for name in ("straight", "right", "left", "u")],
    ],
)
def test_velocity_is_the_derivative_of_pose(make):
    traj = make()
    ts = np.linspace(0.0, traj.duration_s, 4001)
    poses = np.array([traj.pose_at(t) for t in ts])
    vels = np.array([traj.velocity_at(t) for t in ts])
    dt = ts[1] - ts[0]
    dxy = np.diff(poses[:, :2], axis=0) / dt
    mid = (vels[1:, :2] + vels[:-1, :2]) / 2
    assert np.max(np.abs(dxy - mid)) < 0.05
    dth = wrap_angle(np.diff(poses[:, 2])) / dt
    # Heading rates jump where an arc begins; away from those the derivative matches.
    assert np.median(np.abs(dth - (vels[1:, 2] + vels[:-1, 2]) / 2)) < 1e-3
    assert traj.velocity_at(traj.duration_s) == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)


def test_report_routes_start_and_end_where_the_report_says():
    ends = {
        "straight": ((5.02, 8.48), (5.05, 4.78)),
        "right": ((4.45, 3.93), (5.24, 8.39)),
        "left": ((4.46, 3.51), (3.57, 8.16)),
        "u": ((3.69, 3.42), (6.05, 3.58)),
    }
    for name, (a, b) in ends.items():
        route = tr.report_route(name)
        assert route.pose_at(0.0)[:2] == pytest.approx(a, abs=1e-6)
        assert route.pose_at(route.duration_s)[:2] == pytest.approx(b, abs=1e-6)
    right = tr.report_route("right")
    assert right.pose_at(right.duration_s)[2] == pytest.approx(0.0, abs=1e-6)  # turned right
    left = tr.report_route("left")
    assert abs(left.pose_at(left.duration_s)[2]) == pytest.approx(math.pi, abs=1e-6)
    with pytest.raises(ValueError, match="choose one of"):
        tr.report_route("zigzag")


def test_lawn_mower_sweeps_every_cell_and_kidnapping_jumps():
    sweep = tr.lawn_mower()
    pts = sweep.sample(0.25)
    from robotd.field import Grid

    cells = set(Grid().cells_of(pts[:, 1], pts[:, 2]).tolist())
    assert cells == set(range(108))
    k = tr.kidnapping(sweep, tr.straight((5.0, 6.0), (5.0, 8.0)), t_jump_s=10.0)
    before, after = k.pose_at(10.0 - 1e-6), k.pose_at(10.0 + 1e-6)
    assert k.jump_t_s == 10.0
    assert math.hypot(after[0] - before[0], after[1] - before[1]) > 1.0
    assert k.duration_s == pytest.approx(10.0 + 2.0 / 1.0 + 0.5, abs=0.1)


def test_moved_velocity_follows_the_displacement_and_stops_at_the_edge(cfg):
    w = World(cfg, seed=0, start=(2.0, 2.0, math.pi / 2))
    _drive(w, -0.8, 0.0, 0.0, 1.0)  # towards the carpet's x0 edge
    vx, vy = w.moved_velocity
    assert vx == pytest.approx(-0.8 * (1 - cfg.sim.slip_frac), rel=0.1) and abs(vy) < 0.05
    _drive(w, -0.8, 0.0, 0.0, 3.0)  # into the edge: stopped, however the wheels turn
    assert w.contacts > 0
    vx, vy = w.moved_velocity  # along the edge only the random slip moves it
    assert vx == pytest.approx(0.0, abs=1e-9) and abs(vy) < 0.05
    w.kidnap(3.0, 3.0, 0.0)
    assert w.moved_velocity == (0.0, 0.0)
