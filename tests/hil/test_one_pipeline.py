"""One pipeline, two clocks: the same seed and the same goal, once through the fast
evaluation (robotd.evaluation.match.run_goto: the daemon's Pipeline in simulated time) and
once through `robotd sim` in real time (the Daemon against the simulated robot in its
child process, commanded over the command socket). Both must accept the same kinds of
fixes at about the same rates and end where the other ends.
"""

from __future__ import annotations

import asyncio
import math
import time
from dataclasses import asdict
from typing import Any

import pytest
import zmq.asyncio

from robotd.config import Config, load_config
from robotd.daemon.service import Daemon
from robotd.field import Grid
from robotd.net.commands import request
from robotd.vision.cnn import resolve_model_path
from tests.waiting import wait_for_condition, within

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        not resolve_model_path("models/robotd-cnn.onnx").is_file(),
        reason="needs the shipped CNN model models/robotd-cnn.onnx (robotd train makes one)",
    ),
]

SEED = 7
RUN_S = 20.0
GOAL = (2.4, 5.6, math.pi / 2)  # 1.5 m from the world's start at the grid's centre
KINDS = ("cnn_accepted", "line_headings", "line_fixes")
# The real-time daemon may lose frames to a loaded host (the grab thread keeps only the
# newest); it can never see more than the camera delivers.
RATE_RATIO = (0.5, 1.2)
AGREE_M = 0.05
START_WAIT_S = 30.0  # the child's start, the gyro calibration, the first fixes


def _config(*extra: str) -> Config:
    return load_config(
        env={},
        overrides=[
            "net.pub_endpoint=tcp://127.0.0.1:*", "net.cmd_endpoint=tcp://127.0.0.1:*",
            "camera.fps=15", "sim.opponents=0", f"sim.seed={SEED}", *extra,
        ],
    )  # fmt: skip


async def _real_time(cfg: Config) -> dict[str, Any]:
    from robotd.daemon.simproc import SimRobotProcess

    ctx = zmq.asyncio.Context()
    d = Daemon(cfg, sim=SimRobotProcess(cfg), context=ctx)
    task = asyncio.create_task(d.run(signals=False))
    try:
        await within(d.ready.wait(), START_WAIT_S)
        await wait_for_condition(
            lambda: d.health.component("imu").state == "ok" and d.pipeline.counts.cnn_accepted >= 3,
            START_WAIT_S,
            "the gyro calibrated and the first CNN fixes",
        )
        assert d.cmd is not None
        g = Grid()

        async def cmd(**c: object) -> None:
            assert d.cmd is not None
            reply = await request(d.cmd.endpoint, c, context=ctx)
            assert reply["ok"], reply

        # the operator's placement, as at the fast run's kick-off, then the goal
        await cmd(cmd="set_pose", x=g.width_m / 2, y=g.height_m / 2, theta=math.pi / 2)
        await cmd(cmd="start")
        before = asdict(d.pipeline.counts)
        t0 = time.monotonic()
        await cmd(cmd="goto", x=GOAL[0], y=GOAL[1], theta=GOAL[2])
        await asyncio.sleep(RUN_S - (time.monotonic() - t0))
        after = asdict(d.pipeline.counts)
        est = d.pipeline.estimate_now()
        assert d.sim is not None
        return {
            "counts": {k: after[k] - before[k] for k in after},
            "duration_s": time.monotonic() - t0,
            "est": (est.x, est.y, est.theta),
            "truth": d.sim.pose,
            "mode": d.motion.mode,
        }
    finally:
        d.request_stop("test over")
        await within(task, START_WAIT_S)
        ctx.destroy(linger=0)


def _rates(run: dict[str, Any]) -> dict[str, float]:
    return {k: run["counts"][k] / run["duration_s"] for k in KINDS}


def test_the_fast_run_and_robotd_sim_in_real_time_accept_the_same_fixes_and_agree() -> None:
    from robotd.evaluation.match import run_goto

    fast = run_goto(_config(), RUN_S, SEED, GOAL)
    live = asyncio.run(_real_time(_config()))
    fast_rates, live_rates = _rates(fast), _rates(live)
    for kind in KINDS:
        assert fast_rates[kind] > 0 and live_rates[kind] > 0, (kind, fast_rates, live_rates)
        ratio = live_rates[kind] / fast_rates[kind]
        assert RATE_RATIO[0] <= ratio <= RATE_RATIO[1], (kind, fast_rates, live_rates)
    assert fast["mode"] == live["mode"] == "idle"  # both reached the goal
    (fx, fy, fth), (lx, ly, lth) = fast["est"], live["est"]
    assert math.hypot(fx - lx, fy - ly) < AGREE_M, (fast, live)
    assert abs(math.remainder(fth - lth, math.tau)) < math.radians(3.0), (fast, live)
    for run in (fast, live):  # and each where its robot is
        (ex, ey, _), (tx, ty, _) = run["est"], run["truth"]
        assert math.hypot(ex - tx, ey - ty) < AGREE_M, run
