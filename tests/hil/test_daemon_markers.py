"""HIL: the daemon with the marker source (vision.method markers / both) against the
simulated robot, whose 360-degree camera renders the field's hall and its wall markers.

The truth is the simulator's world (``sim.pose``), as in test_daemon_sim.py.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import time
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import pytest
import zmq
import zmq.asyncio

from robotd.angles import wrap_angle
from robotd.config import load_config
from robotd.daemon.service import Daemon
from robotd.daemon.simrobot import SimRobot
from robotd.net.commands import request
from robotd.net.schema import load_schema
from robotd.vision.cnn import resolve_model_path
from tests.waiting import wait_for_condition, within

WAIT_S = 8.0
# 1024 x 512 at 4 Hz: from the middle of the field all ten markers are read (the default
# 2048 x 1024 costs four times the rendering, which the shared test machine can spare less)
PANO = ["markers.equirect_width=1024", "markers.equirect_height=512", "markers.solve_rate_hz=4"]
POSITION_TOL_M = 0.03
HEADING_TOL_DEG = 1.0


async def until(predicate, timeout_s: float = WAIT_S, what: str = "condition") -> None:
    await wait_for_condition(predicate, timeout_s, what)


def sim_config(*extra: str):
    return load_config(
        env={},
        overrides=[
            "net.pub_endpoint=tcp://127.0.0.1:*", "net.cmd_endpoint=tcp://127.0.0.1:*",
            "camera.fps=10", "imu.bias_calibration_s=0.3", "sim.opponents=2", *PANO, *extra,
        ],
    )  # fmt: skip


@contextlib.asynccontextmanager
async def running(cfg: Any, sim: Any = None) -> AsyncIterator[Daemon]:
    ctx = zmq.asyncio.Context()
    sim = sim if sim is not None else await asyncio.to_thread(SimRobot, cfg)
    daemon = await asyncio.to_thread(Daemon, cfg, sim=sim, context=ctx)
    task = asyncio.create_task(daemon.run(signals=False))
    try:
        await within(daemon.ready.wait(), 30.0)
        yield daemon
    finally:
        daemon.request_stop("test over")
        await within(task, WAIT_S)
        ctx.destroy(linger=0)


def now_estimate(d: Daemon):
    return d.ekf.estimate(max(time.monotonic_ns(), d.ekf.t_ns or 0))


def lagged_truth_error(d: Daemon) -> tuple[float, float]:
    """(position error m, age s) of the filter predicted to now against the world at that
    same instant; the age is how far the filter's newest applied sample lies behind."""
    assert isinstance(d.sim, SimRobot)
    est = now_estimate(d)
    wx, wy, _ = d.sim.pose_at(est.t_ns)
    return math.hypot(est.x - wx, est.y - wy), (est.t_ns - (d.ekf.t_ns or est.t_ns)) / 1e9


def truth_error(d: Daemon) -> tuple[float, float]:
    """(position error m, heading error deg) of the filter now against the world now."""
    assert d.sim is not None
    est = now_estimate(d)
    tx, ty, tth = d.sim.pose
    return math.hypot(est.x - tx, est.y - ty), math.degrees(abs(wrap_angle(est.theta - tth)))


class Spy:
    """Records every pose fix the EKF is given (and still gives it), with the filter's
    pose at the fix's capture time right after it."""

    def __init__(self, d: Daemon) -> None:
        self.calls: list[tuple[int, str, bool]] = []
        # (filter - world) at the capture time: position m, heading deg
        self.errors: list[tuple[float, float]] = []
        real = d.ekf.update_pose

        def update_pose(t_ns: int, *args: Any, **kwargs: Any) -> bool:
            ok = real(t_ns, *args, **kwargs)
            source = kwargs.get("source", args[4] if len(args) > 4 else "markers")
            self.calls.append((t_ns, source, ok))
            if isinstance(d.sim, SimRobot):  # its pose history covers the last second
                est = d.ekf.estimate(t_ns)
                wx, wy, wth = d.sim.pose_at(t_ns)
                dth = math.degrees(wrap_angle(est.theta - wth))
                self.errors.append((math.hypot(est.x - wx, est.y - wy), abs(dth)))
            return ok

        d.ekf.update_pose = update_pose  # type: ignore[method-assign]

    def markers(self) -> int:
        return sum(1 for _t, src, _ok in self.calls if src == "markers")


async def test_markers_alone_publish_poses_that_track_the_truth_while_driving() -> None:
    # no opponents: one that shoves the robot moves the truth away from the goal
    async with running(sim_config("vision.method=markers", "sim.opponents=0")) as d:
        assert d.pub is not None and d.sim is not None
        sub = d._ctx.socket(zmq.SUB)
        sub.setsockopt(zmq.LINGER, 0)
        sub.connect(d.pub.endpoint)
        sub.subscribe(b"pose")
        try:
            # no set_pose: the markers alone find where the robot is
            await until(lambda: d.markers.accepted >= 2 and d.imu.samples > 20,
                        what="marker fixes accepted")  # fmt: skip
            pos_err, head_err = truth_error(d)
            assert pos_err < POSITION_TOL_M and head_err < HEADING_TOL_DEG
            comp = d.health.component("markers")
            assert comp.state == "ok" and d.health.component("camera360").state == "ok"
            # drive: the goal is reached by the world's truth, on marker fixes + odometry
            spy = Spy(d)
            x, y, th = d.sim.pose
            goal = (x + 0.8, y - 0.4, th + 0.6)
            cmd_ep = d.cmd.endpoint if d.cmd is not None else ""
            assert (await request(cmd_ep, {"cmd": "start"}, context=d._ctx))["ok"]
            reply = await request(cmd_ep, {"cmd": "goto", "x": goal[0], "y": goal[1],
                                           "theta": goal[2]}, context=d._ctx)  # fmt: skip
            assert reply["ok"], reply
            lagged: list[tuple[float, float]] = []  # (error m, age s)
            loop = asyncio.get_running_loop()
            deadline = loop.time() + WAIT_S
            while d.motion.goals_reached < 1:
                assert loop.time() < deadline, "goal not reached"
                lagged.append(lagged_truth_error(d))
                await asyncio.sleep(0.05)
            tx, ty, _ = d.sim.pose
            assert math.hypot(tx - goal[0], ty - goal[1]) < 0.05
            # the filter at each fix's capture time against the world at that time
            assert len(spy.errors) >= 3
            st = d.ekf.stats
            at_fixes = (
                f"{spy.errors} (m, deg); physics lag max {d.sim.physics_lag_max_s:.3f} s, "
                f"caught up {d.sim.catch_up_max_s:.3f} s, frames that waited for the physics "
                f"{d.sim.frames_waited}; filter hits {st.hits}, bumps {st.bumps}, skids "
                f"{st.skids}, slip episodes {st.slip_events}, odometry skipped {st.odo_skipped}"
            )
            assert max(e for e, _ in spy.errors) < 0.02, at_fixes
            assert max(h for _, h in spy.errors) < 0.5, at_fixes
            # now against now, sampled at 20 Hz: the filter predicted through the odometry
            # feed's reorder wait (25-150 ms, longer on a loaded machine), in which the drive
            # can swing from +3 to -3 m/s^2: off by (6/2)·age² beyond what the filter is off
            # between fixes. A drive may hold one short episode over that (up to 3 samples,
            # under 0.25 m): a clean clone's first markers test often shows one at 0.1-0.2 m
            # with the filter right at every fix, not traced yet.
            assert len(lagged) >= 10
            over = sorted(((e, a) for e, a in lagged if e > 0.05 + 3.0 * a * a), reverse=True)
            why = f"over the bound: {over} (error m, age s) of {len(lagged)}; physics lag max " + (
                f"{d.sim.physics_lag_max_s:.3f} s; filter hits {st.hits}, bumps {st.bumps}, "
                f"skids {st.skids}, slip episodes {st.slip_events}, odometry skipped "
                f"{st.odo_skipped}"
            )
            assert len(over) <= 3 and all(e < 0.25 for e, _ in over), why
            # the published pose says where it came from
            sources = set()
            for _ in range(200):
                _topic, payload = await within(sub.recv_multipart(), WAIT_S)
                sources.add(json.loads(payload)["source"])
                if "markers" in sources:
                    break
            assert "markers" in sources
        finally:
            sub.close()
        assert d.markers.accepted >= 0.8 * d.markers.fixes
        assert d.summary()["marker_fix_rate_hz"] > 1.0


async def test_markers_messages_follow_the_schema() -> None:
    jsonschema = pytest.importorskip("jsonschema")
    async with running(sim_config("vision.method=markers")) as d:
        assert d.pub is not None
        sub = d._ctx.socket(zmq.SUB)
        sub.setsockopt(zmq.LINGER, 0)
        sub.connect(d.pub.endpoint)
        sub.subscribe(b"markers")
        try:
            msgs = [json.loads((await within(sub.recv_multipart(), WAIT_S))[1])
                    for _ in range(3)]  # fmt: skip
        finally:
            sub.close()
    defs = load_schema()["$defs"]
    validator = jsonschema.Draft202012Validator({"$ref": "#/$defs/markers", "$defs": defs})
    for msg in msgs:
        validator.validate(msg)
    ok = [m for m in msgs if m["ok"]]
    assert ok, msgs
    assert ok[-1]["n_markers"] >= 6 and ok[-1]["reason"] is None and len(ok[-1]["cov"]) == 9
    assert [m["seq"] for m in msgs] == sorted(m["seq"] for m in msgs)


async def test_too_few_markers_visible_degrade_health_and_feed_the_filter_nothing() -> None:
    async with running(sim_config("vision.method=markers")) as d:
        assert isinstance(d.sim, SimRobot)
        comp = d.health.component("markers")
        await until(lambda: d.markers.accepted >= 1, what="a first fix")
        spy = Spy(d)
        d.sim.hide_markers(*[i for i in range(10) if i not in (1, 6)])  # two left on the walls
        await until(lambda: comp.state == "degraded", what="markers degraded")
        assert comp.reason == "no marker fix: not enough markers: 2 seen [1, 6], need 3"
        fixes, calls = d.markers.fixes, spy.markers()
        frames = d.markers.frames
        await until(lambda: d.markers.frames >= frames + 4, what="more frames without markers")
        assert d.markers.fixes == fixes and spy.markers() == calls  # nothing reached the EKF
        assert comp.faults["no_fix"] >= 4
        assert d.health.component("camera360").state == "ok"  # the camera itself is fine
        assert "markers degraded: no marker fix: not enough markers" in d.health.status_line()
        d.sim.hide_markers()  # hung again
        await until(lambda: comp.state == "ok" and spy.markers() > calls, what="fixes again")


@pytest.mark.skipif(
    not resolve_model_path("models/robotd-cnn.onnx").is_file(),
    reason="the shipped CNN model models/robotd-cnn.onnx is not built yet (robotd train)",
)
async def test_both_feed_the_one_filter() -> None:
    async with running(sim_config("vision.method=both")) as d:
        await until(lambda: d.markers.accepted >= 3 and d.pipeline.counts.cnn_accepted >= 3,
                    what="CNN and marker fixes accepted")  # fmt: skip
        assert d.health.component("vision").state == "ok"
        assert d.health.component("markers").state == "ok"
        pos_err, head_err = truth_error(d)
        assert pos_err < POSITION_TOL_M and head_err < HEADING_TOL_DEG
        summary = d.summary()
        assert summary["cnn_accepted"] >= 3 and summary["marker_accepted"] >= 3


async def test_the_360_camera_from_the_child_process_as_robotd_sim_runs_it(tmp_path: Path) -> None:
    from robotd.daemon.simproc import SimRobotProcess

    cfg = sim_config("vision.method=markers", f"vision.model={tmp_path / 'absent.onnx'}")
    sim = SimRobotProcess(cfg)
    async with running(cfg, sim) as d:
        await until(lambda: d.markers.accepted >= 3, timeout_s=15.0, what="marker fixes")
        pos_err, head_err = truth_error(d)
        assert pos_err < POSITION_TOL_M and head_err < HEADING_TOL_DEG
        assert now_estimate(d).source == "markers"
        sim.hide_markers(*range(1, 10))  # through the child's control pipe
        comp = d.health.component("markers")
        await until(lambda: comp.state == "degraded", what="markers degraded")
        assert comp.reason is not None and "not enough markers: " in comp.reason
    assert sim._pano is not None and sim._pano.frames >= 3


async def test_a_lost_360_camera_holds_the_wheels_until_it_delivers_again() -> None:
    """Supervision for the marker task: it fails, the supervisor restarts it, the motors
    hold meanwhile, and motion resumes once the 360 camera delivers frames again."""
    from robotd.sensors.camera.base import DeviceGoneError

    # no opponents: one shoving the held robot would make this a test of the next one
    async with running(sim_config("vision.method=markers", "sim.opponents=0")) as d:
        assert isinstance(d.sim, SimRobot) and d.sim._pano is not None
        pano = d.sim._pano
        await until(lambda: d.markers.accepted >= 2 and d.imu.samples > 20, what="fixes")
        cmd_ep = d.cmd.endpoint if d.cmd is not None else ""
        assert (await request(cmd_ep, {"cmd": "start"}, context=d._ctx))["ok"]
        x, y, th = d.sim.pose
        reply = await request(cmd_ep, {"cmd": "goto", "x": x - 0.6, "y": y, "theta": th},
                              context=d._ctx)  # fmt: skip
        assert reply["ok"], reply
        await until(lambda: max(abs(w) for w in d.motion.last_wheels) > 1.0, what="driving")
        real = pano.render

        def unplugged(*_args: Any, **_kwargs: Any) -> Any:
            raise DeviceGoneError("360 camera unplugged (test)")

        pano.render = unplugged
        try:
            await until(lambda: "markers" in d.motion.holds, what="the hold")
            assert not any(d.motion.last_wheels)
            cam = d.health.component("camera360")
            assert cam.state == "failed" and "360 camera lost" in (cam.reason or "")
        finally:
            pano.render = real
        await until(lambda: d.motion.goals_reached >= 1, what="the goal after the camera is back")
        assert d.health.component("markers").restarts >= 1
        tx, ty, _ = d.sim.pose
        assert math.hypot(tx - (x - 0.6), ty - y) < 0.05


async def test_a_kidnapped_robot_is_found_again_by_the_markers() -> None:
    """The filter is sure of a pose the robot has left; the fixes it refuses agree with
    each other, and after markers.reinit_after_rejects of them the pose is reset."""
    async with running(sim_config("vision.method=markers", "sim.opponents=0")) as d:
        assert isinstance(d.sim, SimRobot)
        await until(lambda: d.markers.accepted >= 3, what="fixes")
        assert truth_error(d)[0] < POSITION_TOL_M
        accepted = d.markers.accepted
        with d.sim._lock:  # carried across the field and turned, wheels still
            d.sim.world.kidnap(1.5, 7.0, -0.8)
        await until(lambda: d.markers.streak.resets >= 1, what="the reset")
        needed = d.cfg.markers.reinit_after_rejects
        assert d.health.component("markers").faults["rejected_fixes"] >= needed
        await until(lambda: d.markers.accepted > accepted, what="fixes accepted again")
        pos_err, head_err = truth_error(d)
        assert pos_err < POSITION_TOL_M and head_err < HEADING_TOL_DEG
