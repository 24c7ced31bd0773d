"""GoToPoint and VelocityLimiter: limits hold, the goal is reached, the turn is the short way."""

from __future__ import annotations

import math

import pytest

from robotd.config.schema import Config
from robotd.control import FieldVelocity, Goal, GoToPoint, MotionLimits, VelocityLimiter

MS = 1_000_000
LIMITS = MotionLimits(
    max_speed_m_s=2.0, max_accel_m_s2=3.0, max_turn_rate_rad_s=4.0, max_turn_accel_rad_s2=12.0
)


def simulate(nav: GoToPoint, start: tuple[float, float, float], seconds: float, dt_s: float = 0.01):
    """Integrate the commands perfectly (an ideal omni base); yields (t, pose, output)."""
    x, y, th = start
    t = 0
    for _ in range(round(seconds / dt_s)):
        t += round(dt_s * 1e9)
        out = nav.update(t, x, y, th)
        v = out.velocity
        x, y, th = x + v.vx * dt_s, y + v.vy * dt_s, th + v.omega * dt_s
        yield t, (x, y, th), out


def test_reaches_goal_and_stops_within_limits() -> None:
    nav = GoToPoint.from_config(Config().control)
    nav.set_goal(Goal(5.0, 7.0, -math.pi / 2))
    prev = FieldVelocity()
    reached_at = None
    for t, _pose, out in simulate(nav, (1.0, 1.0, math.pi / 2), 8.0):
        v = out.velocity
        lim = nav.limits
        assert v.speed <= lim.max_speed_m_s + 1e-9
        assert abs(v.omega) <= lim.max_turn_rate_rad_s + 1e-9
        assert math.hypot(v.vx - prev.vx, v.vy - prev.vy) <= lim.max_accel_m_s2 * 0.01 + 1e-9
        assert abs(v.omega - prev.omega) <= lim.max_turn_accel_rad_s2 * 0.01 + 1e-9
        prev = v
        if out.reached and reached_at is None:
            reached_at = t / 1e9
    assert reached_at is not None and reached_at < 6.0  # 7.2 m at <= 2 m/s plus ramps
    assert out.distance_m <= nav.tol_m
    assert abs(out.heading_error_rad) <= nav.tol_rad
    assert out.velocity.speed < 1e-6


def test_turns_the_short_way_across_pi() -> None:
    nav = GoToPoint(
        LIMITS, position_gain_1_s=2.0, heading_gain_1_s=4.0, tolerance_m=0.02, tolerance_rad=0.02
    )
    nav.set_goal(Goal(0.0, 0.0, -math.pi + 0.2))
    steps = list(simulate(nav, (0.0, 0.0, math.pi - 0.2), 0.05))
    assert steps[0][2].heading_error_rad == pytest.approx(0.4, abs=1e-9)
    assert steps[0][2].velocity.omega == 0.0  # the first step has no elapsed time to ramp in
    assert all(out.velocity.omega > 0 for _, _, out in steps[1:])  # +0.4 rad through π


def test_decelerates_in_time_to_stop_at_the_goal() -> None:
    nav = GoToPoint(
        LIMITS, position_gain_1_s=100.0, heading_gain_1_s=4.0, tolerance_m=0.02, tolerance_rad=0.05
    )
    nav.set_goal(Goal(3.0, 0.0, 0.0))
    overshoot = 0.0
    for _, (x, _y, _th), _out in simulate(nav, (0.0, 0.0, 0.0), 5.0):
        overshoot = max(overshoot, x - 3.0)
    assert overshoot < 0.05  # even with a huge gain the sqrt(2·a·d) profile brakes in time


def test_limiter_ramps_from_rest_and_clamps() -> None:
    lim = VelocityLimiter(LIMITS)
    lim.reset(0)
    v = lim.limit(100 * MS, FieldVelocity(10.0, 0.0, 10.0))
    assert v.vx == pytest.approx(0.3)  # 3 m/s² for 0.1 s
    assert v.omega == pytest.approx(1.2)
    for k in range(2, 30):
        v = lim.limit(k * 100 * MS, FieldVelocity(10.0, 0.0, 10.0))
    assert v.vx == pytest.approx(2.0)
    assert v.omega == pytest.approx(4.0)


def test_no_goal_means_stop_and_bad_goal_raises() -> None:
    nav = GoToPoint(
        LIMITS, position_gain_1_s=2.0, heading_gain_1_s=4.0, tolerance_m=0.02, tolerance_rad=0.02
    )
    out = nav.update(0, 1.0, 1.0, 0.0)
    assert out.velocity == FieldVelocity() and not out.reached
    with pytest.raises(ValueError, match="finite"):
        nav.set_goal(Goal(math.nan, 0.0, 0.0))
    with pytest.raises(ValueError, match="tolerances"):
        GoToPoint(
            LIMITS, position_gain_1_s=2.0, heading_gain_1_s=4.0, tolerance_m=0.0, tolerance_rad=0.02
        )
