"""The command-flood benchmark's machinery, briefly: counts, never speeds.

The flooder process against a bare CommandServer (every request answered, the valid ones
served, the malformed refused, a second peer's ``stop`` answered mid-flood), its
scheduling policy, and one short run of the whole stage's measurement.
"""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
from typing import Any

import pytest
import zmq.asyncio

import robotd.daemon.service
import robotd.daemon.simproc
from robotd.bench import flood
from robotd.net.commands import CommandServer
from robotd.net.schema import Command
from tests.waiting import wait_for_condition, within

WINDOW = 50
# imported here, not inside the run: an import on the event loop blocks the test's loop
_ = (robotd.daemon.service.Daemon, robotd.daemon.simproc.SimRobotProcess)


async def test_flooder_gets_every_request_answered_and_a_second_peer_is_served() -> None:
    ctx = zmq.asyncio.Context()
    names: list[str] = []

    async def handler(command: Command) -> dict[str, Any]:
        names.append(command.name)
        return {}

    server = CommandServer("tcp://127.0.0.1:*", handler, context=ctx)
    serving = asyncio.create_task(server.serve())
    probe_ctx = zmq.asyncio.Context()
    flooder = await flood.FlooderProcess.start(server.endpoint, window=WINDOW, sched="normal")
    try:
        assert flooder.ready["sched"] == "normal" and flooder.ready["window"] == WINDOW
        await flooder.on()
        await wait_for_condition(lambda: server.served + server.refused >= 2 * WINDOW, 60.0,
                                 "the flood reaching the server")  # fmt: skip
        probe = await within(
            flood.probe(server.endpoint, probe_ctx, lambda: server.served + server.refused), 30.0
        )
        burst = await within(flooder.off(), 60.0)
    finally:
        await flooder.close()
        serving.cancel()
        await asyncio.gather(serving, return_exceptions=True)
        server.close()
        probe_ctx.destroy(linger=0)
        ctx.destroy(linger=0)
    assert probe.ok and probe.handled >= 1 and probe.reply_ms <= probe.total_ms
    assert burst["sent"] >= WINDOW  # "on" fills the window at once
    assert burst["answered"] == burst["sent"] and burst["lost"] == 0
    assert burst["ok"] == burst["status_sent"] > 0  # status is the valid one in the mix
    assert server.served == burst["status_sent"] + 1  # and the probe's stop
    assert server.refused == burst["sent"] - burst["status_sent"]
    assert server.internal_errors == 0
    assert set(names) == {"status", "stop"}


def test_flooder_lowers_its_own_priority() -> None:
    code = (
        "import os; from robotd.bench.flood import lower_priority; "
        "print(lower_priority('idle'), os.sched_getscheduler(0) == os.SCHED_IDLE, os.nice(0))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=60).stdout.split()  # fmt: skip
    assert out in (["SCHED_IDLE", "True", "0"], ["nice", "19", "(SCHED_IDLE"]) or out[-1] == "19"


def test_the_mix_holds_every_malformed_kind_and_status() -> None:
    kinds = [kind for kind, _ in flood.MIX]
    assert {"deep_nesting", "invalid_utf8", "truncated", "nan", "unknown_key", "wrong_type"} <= set(
        kinds
    )
    assert kinds.count("status") == 2
    assert all(len(payload) <= 4096 for _, payload in flood.MIX)  # parsed, not cut off by size


@pytest.mark.slow
async def test_a_short_flood_run_reports_both_conditions() -> None:
    cfg = flood.flood_config("vision.method=none", "camera.fps=10", "imu.bias_calibration_s=0.5",
                       "log.level=WARNING")  # fmt: skip
    run = flood._flood_run(
        cfg, warmup_s=0.5, segment_s=1.5, settle_s=0.2, pattern=("off", "on", "off"),
        window=WINDOW, flooder_sched="normal", cost_repeats=3,
    )  # fmt: skip
    out = await within(run, 240.0)
    json.dumps(out)  # the stage's extras go into the suite's JSON line
    assert out["commands_restarts"] == 0 and out["commands_internal_errors"] == 0
    assert out["flood_requests_sent"] >= WINDOW
    assert out["flood_requests_answered"] == out["flood_requests_sent"]
    assert out["flood_ok_replies"] == out["flood_status_sent"] > 0
    assert out["control_ticks"] > 0 and out["control_ticks_flood"] > 0
    assert out["stop_probes"] >= 1 and out["stop_probes_flood"] >= 1
    assert out["stop_probes_not_ok"] == out["stop_probes_not_ok_flood"] == 0
    assert out["stop_probe_ahead_max_flood"] >= 0  # the stop handler was watched
    assert out["requests_handled_per_s_flood"] > 0
    assert out["commands_served"] >= out["flood_status_sent"] + out["stop_probes_flood"]
    assert set(out["request_cost_us"]) == {kind for kind, _ in flood.MIX}
    assert set(out["targets"]) == set(flood.FLOOD_TARGETS)
    assert out["targets"]["commands_restarts"]["met"] is True
