"""HIL: the daemon against the whole simulated robot (SimRobot: World + simulated MCU on a
pty + fake MPU6050 on the driver's I2C path + rendered omni camera), as `robotd sim` runs it.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import json
import math
import time
from collections.abc import AsyncIterator
from pathlib import Path

import pytest
import zmq
import zmq.asyncio

from robotd.config import load_config
from robotd.daemon.service import Daemon
from robotd.daemon.simrobot import SimRobot
from robotd.net.commands import request
from robotd.net.schema import load_schema
from robotd.vision.cnn import resolve_model_path
from tests.waiting import wait_for_condition, within

WAIT_S = 8.0
CAMERA_FPS = 10  # the renderer is the costliest thing here; the tests need frames, not many


async def until(predicate, timeout_s: float = WAIT_S, what: str = "condition") -> None:
    await wait_for_condition(predicate, timeout_s, what)


def sim_config(*extra: str):
    return load_config(
        env={},
        overrides=[
            "net.pub_endpoint=tcp://127.0.0.1:*", "net.cmd_endpoint=tcp://127.0.0.1:*",
            f"camera.fps={CAMERA_FPS}", "imu.bias_calibration_s=0.3", "sim.opponents=0",
            *extra,
        ],
    )  # fmt: skip


@contextlib.asynccontextmanager
async def _running(cfg) -> AsyncIterator[Daemon]:
    ctx = zmq.asyncio.Context()
    sim = await asyncio.to_thread(SimRobot, cfg)
    daemon = await asyncio.to_thread(Daemon, cfg, sim=sim, context=ctx)
    task = asyncio.create_task(daemon.run(signals=False))
    try:
        await within(daemon.ready.wait(), WAIT_S)
        yield daemon
    finally:
        daemon.request_stop("test over")
        await within(task, WAIT_S)
        ctx.destroy(linger=0)


@pytest.fixture
async def no_model(tmp_path: Path) -> AsyncIterator[Daemon]:
    async with _running(sim_config(f"vision.model={tmp_path / 'absent.onnx'}")) as d:
        yield d


async def cmd(d: Daemon, **command: object) -> dict:
    assert d.cmd is not None
    return await request(d.cmd.endpoint, command, context=d._ctx)


async def test_without_a_model_health_says_why_and_poses_still_flow(no_model: Daemon, tmp_path):
    d = no_model
    vision = d.health.component("vision")
    assert vision.state == "failed"
    assert vision.reason is not None and vision.reason.startswith("model missing: ")
    assert str(tmp_path / "absent.onnx") in vision.reason and "robotd train" in vision.reason
    seq0 = d.pose_seq
    await until(lambda: d.health.component("camera").state == "ok", what="camera frames")
    await until(lambda: d.pose_seq > seq0 + 30, what="poses")
    msg = d.health_message()
    assert msg["components"]["vision"]["state"] == "failed"
    assert msg["status"].startswith("failed - ") and "model missing" in msg["status"]


async def test_the_start_up_heap_is_out_of_the_collectors_reach_while_serving(tmp_path) -> None:
    """A full cyclic-GC pass stops every thread; the daemon freezes what it built at start
    (tens of thousands of objects: modules, the sim's scene) so passes walk only what is
    new, and hands it back when it stops (docs/STATUS.md: 16-25 ms -> 0.3-0.4 ms,
    ``python -m robotd.bench.daemon --json``)."""
    gc.unfreeze()  # whatever an earlier test left frozen is not this daemon's doing
    async with _running(sim_config(f"vision.model={tmp_path / 'absent.onnx'}")) as d:
        assert d.ready.is_set()
        frozen = gc.get_freeze_count()
        assert frozen > 10_000, frozen
        assert len(gc.get_objects()) < frozen  # what a pass walks: what came after
    assert gc.get_freeze_count() == 0


async def test_goto_moves_the_simulated_robot_to_the_goal(no_model: Daemon) -> None:
    d = no_model
    assert d.sim is not None
    await until(lambda: d.imu.samples > 20, what="calibrated gyro")
    x, y, th = d.sim.pose
    assert (await cmd(d, cmd="set_pose", x=x, y=y, theta=th))["ok"]
    assert (await cmd(d, cmd="start"))["ok"]
    gx, gy = x + 0.5, y - 0.3
    reply = await cmd(d, cmd="goto", x=gx, y=gy, theta=th)
    assert reply["ok"], reply
    await until(lambda: d.motion.goals_reached >= 1, what="goal reached")
    tx, ty, _ = d.sim.pose  # the world's ground truth, not the filter's belief
    assert math.hypot(tx - gx, ty - gy) < 0.15


async def test_the_simulated_truth_is_published_beside_the_pose(no_model: Daemon) -> None:
    """`truth` (source sim) at the pose rate, where the simulated world has the robot."""
    # importing jsonschema takes ~0.3 s: not on the loop the daemon runs on
    jsonschema = await asyncio.to_thread(pytest.importorskip, "jsonschema")
    d = no_model
    assert d.pub is not None and d.sim is not None
    sub = d._ctx.socket(zmq.SUB)
    sub.setsockopt(zmq.LINGER, 0)
    sub.connect(d.pub.endpoint)
    sub.subscribe(b"truth")
    try:
        msgs = [json.loads((await within(sub.recv_multipart(), WAIT_S))[1]) for _ in range(20)]
    finally:
        sub.close()

    def validate_all() -> None:  # compiling the schema takes a while: off the loop
        check = jsonschema.Draft202012Validator(
            {"$ref": "#/$defs/truth", "$defs": load_schema()["$defs"]}
        )
        for msg in msgs:
            check.validate(msg)

    await asyncio.to_thread(validate_all)
    assert {m["source"] for m in msgs} == {"sim"}
    seqs = [m["seq"] for m in msgs]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    x, y, _ = d.sim.pose  # the robot stands: the last truth is where the world has it
    assert math.hypot(msgs[-1]["x"] - x, msgs[-1]["y"] - y) < 0.01


async def test_the_match_log_holds_what_was_published_and_each_command(tmp_path: Path) -> None:
    """`--log DIR`: the published messages and the command exchanges, as MCAP."""
    from robotd.evaluation.replay import read_match, replay
    from robotd.matchlog.reader import LogContents, read_log

    cfg = sim_config(f"vision.model={tmp_path / 'absent.onnx'}", f"log.dir={tmp_path / 'log'}")
    async with _running(cfg) as d:
        await until(lambda: d.pose_seq > 50 and d.health_seq > 1, what="poses and health")
        assert (await cmd(d, cmd="status"))["ok"]
        assert not (await cmd(d, cmd="goto", x="far"))["ok"]  # a refused one is logged too
        assert d.health.component("log").state == "ok"
    published = d.pose_seq  # after the stop: every pose there was
    (path,) = sorted((tmp_path / "log").glob("robotd-*.mcap"))
    info = LogContents(path)
    msgs = list(read_log(path, info))
    assert not info.truncated  # the daemon's stop finished the file
    topics = {m.topic for m in msgs}
    assert {"pose", "health", "truth", "commands"} <= topics
    assert info.channels["pose"] == "robotd.pose"
    poses = [json.loads(m.data) for m in msgs if m.topic == "pose"]
    assert len(poses) == published and [p["seq"] for p in poses] == list(range(published))
    exchanges = [json.loads(m.data) for m in msgs if m.topic == "commands"]
    assert [json.loads(e["request"])["cmd"] for e in exchanges] == ["status", "goto"]
    assert exchanges[0]["reply"]["ok"] and not exchanges[1]["reply"]["ok"]
    # The pipeline's calls replay to the live estimates, twice the same (robotd replay).
    match = await asyncio.to_thread(read_match, [path])  # seconds of work: off the loop
    again = await asyncio.to_thread(replay, match)
    assert again.poses >= published
    assert again.replayed_vs_logged_max_m < 0.01 and again.replayed_vs_logged_max_deg < 0.1
    assert again.truth_samples >= published - 1
    assert again.truth_rmse_m == pytest.approx(again.live_truth_rmse_m, abs=1e-3)
    assert (await asyncio.to_thread(replay, match)).replayed == again.replayed


async def test_camera_gone_and_back(no_model: Daemon) -> None:
    d = no_model
    assert d.sim is not None
    cam = d.health.component("camera")
    await until(lambda: cam.state == "ok", what="camera ok")
    d.sim.unplug_camera()
    await until(lambda: d.health.component("vision").restarts >= 1 or cam.state == "failed",
                what="camera failure noticed")  # fmt: skip
    seq = d.pose_seq
    await until(lambda: d.pose_seq > seq + 20, what="poses while the camera is gone")
    d.sim.replug_camera()
    await until(lambda: cam.state == "ok" and cam.rate_hz("frames") > 0, what="camera back")
    assert d.health.component("publisher").state == "ok"


@pytest.mark.skipif(
    not resolve_model_path("models/robotd-cnn.onnx").is_file(),
    reason="the shipped CNN model models/robotd-cnn.onnx is not built yet (robotd train)",
)
async def test_with_the_shipped_model_cnn_results_are_published() -> None:
    jsonschema = pytest.importorskip("jsonschema")
    async with _running(sim_config()) as d:
        assert d.pub is not None
        sub = d._ctx.socket(zmq.SUB)
        sub.setsockopt(zmq.LINGER, 0)
        sub.connect(d.pub.endpoint)
        sub.subscribe(b"cnn")
        try:
            _topic, payload = await within(sub.recv_multipart(), WAIT_S)
        finally:
            sub.close()
        msg = json.loads(payload)
        defs = load_schema()["$defs"]
        jsonschema.Draft202012Validator({"$ref": "#/$defs/cnn", "$defs": defs}).validate(msg)
        assert len(msg["probs"]) == 108
        vision = d.health.component("vision")
        await until(lambda: "frame_to_pose" in vision.latencies, what="a frame-to-pose latency")


async def test_the_line_compass_and_fit_read_at_their_own_rates_and_steer_the_pose() -> None:
    # 10 fps camera, compass at most 4 readings a second: about 4 of every 10 frames.
    async with _running(sim_config("vision.line_compass_hz=4", "vision.line_fit_hz=6")) as d:
        t0 = time.monotonic()  # no frame before the daemon runs: an upper bound on the span
        await until(
            lambda: d.pipeline.counts.cnn_results >= 25, timeout_s=3 * WAIT_S, what="25 CNN results"
        )
        results, runs, headings = (
            d.pipeline.counts.cnn_results,
            d.pipeline.counts.compass_runs,
            d.pipeline.counts.line_headings,
        )
        span_s = time.monotonic() - t0
        # At most 4 a second, whatever the frame rate a loaded machine manages; and when
        # frames come at 10 fps, about 4 in 10 (at least one in 4 at any rate).
        assert runs <= min(4 * span_s + 2, results), (runs, results, span_s)
        assert runs >= 0.25 * results, (runs, results)
        # the EKF takes headings from it (it may refuse some: gate, calibration)
        assert 1 <= headings <= runs, (headings, runs)
        # The line fit: at most 6 a second (it waits 0.9 of its period: every other frame
        # at 10 fps); it positions once the CNN has placed the robot.
        fits = d.pipeline.counts.fit_runs
        assert fits <= min(6 / 0.9 * span_s + 2, results), (fits, results, span_s)
        assert fits >= 0.3 * results, (fits, results)
        await until(
            lambda: d.pipeline.counts.line_fixes >= 5, timeout_s=3 * WAIT_S, what="line fixes"
        )
        x, y, _th = d.sim.pose if d.sim is not None else (math.nan, math.nan, 0.0)
        e = d.ekf.estimate()
        assert math.hypot(e.x - x, e.y - y) < 0.3, (e.x, e.y, x, y)


async def test_simulator_in_a_child_process_as_robotd_sim_runs_it(tmp_path: Path) -> None:
    """`robotd sim`'s arrangement: the world, MCU and renderer in another process."""
    from robotd.daemon.simproc import SimRobotProcess

    cfg = sim_config(f"vision.model={tmp_path / 'absent.onnx'}")
    ctx = zmq.asyncio.Context()
    sim = SimRobotProcess(cfg)
    daemon = await asyncio.to_thread(Daemon, cfg, sim=sim, context=ctx)
    task = asyncio.create_task(daemon.run(signals=False))
    try:
        await within(daemon.ready.wait(), 30.0)
        cam = daemon.health.component("camera")
        await until(lambda: cam.state == "ok" and daemon.imu.samples > 20, what="frames, gyro")
        x, y, th = sim.pose  # the truth, from the child's shared memory
        assert 0.0 < x < 7.0 and 0.0 < y < 9.0
        # an MCU reset in the other process reaches the daemon over the pty
        sim.mcu_fault("reset")
        await until(lambda: daemon.mcu.resets_seen >= 1, what="MCU reset noticed")
        sim.unplug_camera()
        await until(lambda: cam.state == "failed", what="camera failure noticed")
        sim.replug_camera()
        await until(lambda: cam.state == "ok", what="camera back")
    finally:
        daemon.request_stop("test over")
        await within(task, WAIT_S)
        ctx.destroy(linger=0)
    assert sim.pose == (x, y, th) or sim.pose != (0.0, 0.0, 0.0)  # readable after close


async def test_a_lost_camera_holds_the_wheels_and_the_goal_resumes(tmp_path: Path) -> None:
    """A failed task stops the motors; the command survives and resumes."""
    # No other robot on the field (as in the markers test): with odometry alone, one that
    # shoves ours moves the truth away from the goal the estimate reaches (a clean-clone
    # run ended 0.26 m short; alone the test passed 4 of 4).
    cfg = sim_config(f"vision.model={tmp_path / 'absent.onnx'}", "sim.opponents=0")
    async with _running(cfg) as d:
        await _lose_the_camera_and_resume(d)


async def _lose_the_camera_and_resume(d: Daemon) -> None:
    assert d.sim is not None
    await until(lambda: d.imu.samples > 20 and d.health.component("camera").state == "ok",
                what="gyro and camera")  # fmt: skip
    x, y, th = d.sim.pose
    await cmd(d, cmd="set_pose", x=x, y=y, theta=th)
    await cmd(d, cmd="start")
    assert (await cmd(d, cmd="goto", x=x + 0.6, y=y, theta=th))["ok"]
    await until(lambda: max(abs(w) for w in d.motion.last_wheels) > 1.0, what="driving")
    d.sim.unplug_camera()
    await until(lambda: "vision" in d.motion.holds, what="the hold")
    assert not any(d.motion.last_wheels) and d.motion.mode == "goto"
    assert d.motion.snapshot()["stop_reason"].startswith("task vision failed")
    d.sim.replug_camera()
    await until(lambda: d.motion.goals_reached >= 1, what="the goal after the camera is back")
    tx, ty, _ = d.sim.pose
    assert math.hypot(tx - (x + 0.6), ty - y) < 0.15


async def test_frozen_camera_is_reported_and_not_used(no_model: Daemon) -> None:
    d = no_model
    assert d.sim is not None
    cam = d.health.component("camera")
    await until(lambda: cam.state == "ok", what="camera ok")
    d.sim.freeze_camera()  # type: ignore[attr-defined]  # SimRobot's hook: a wedged driver
    try:
        await until(lambda: cam.state == "failed", what="frozen camera reported")
        assert cam.reason is not None and "frozen" in cam.reason
        assert cam.faults["frozen_frames"] >= 3
    finally:
        d.sim.freeze_camera(False)  # type: ignore[attr-defined]
    await until(lambda: cam.state == "ok", what="camera ok again")
