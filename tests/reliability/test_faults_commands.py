"""Bad input at the command socket of the running daemon: a fuzz of 10^4 malformed
commands, the deeply nested command that once ended the commands task, and one peer's
flood while another peer sends ``stop``.

Against the running simulated daemon (tests/reliability/rig.py), the robot turning in
place under the operator's velocity command and its pose from the gyro and the wheels.
Every malformed request must be answered ``{"ok": false, "error": ...}``, none may reach a
handler or change the robot's state, the pose stream keeps its rate, and the ``commands``
task is never restarted.

Without the camera pipeline (``vision.method = none``): on a 2-core machine the simulated
robot's renderer, physics and fake chips share the daemon's interpreter, and with the
camera and the CNN as well the daemon's loop is held by the GIL and falls behind with no
commands at all (poses 13-100/s against 100, gyro samples stale): the rows then measured
the simulator, not the command path. On the robot those threads are not in the process.
"""

from __future__ import annotations

import asyncio
import json
import math
import multiprocessing
import random
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import pytest
import zmq
import zmq.asyncio

from tests.reliability import fuzz_peer
from tests.reliability.inject import Observed, measure_row
from tests.reliability.malformed import malformed_commands
from tests.reliability.observe import observed
from tests.reliability.rig import DaemonRig, running_daemon, until
from tests.reliability.rows import NA, RUNS, record
from tests.waiting import within

# The test timeout ends the whole run (pytest-timeout's thread method): each row's budget
# below fails the test first. 10^4 requests at the daemon take 40-100 s here (2 cores).
pytestmark = pytest.mark.timeout(600)
SEED = 20261222
FUZZ_N = 10_000
WINDOW = 32  # requests in flight at once from the fuzzing peer
REPLY_TIMEOUT_S = 10.0
FUZZ_BUDGET_S = 180.0  # per row: a hang is a failure, not a wait
DEEP_N = 200
DEEP = b"[" * 2000 + b"]" * 2000  # 4000 bytes: under the 4 KiB limit
FLOOD_N = 5000
RATE_BEFORE_S = 3.0
# Poses/s received during the fuzz against the same span just before. The fuzzing client
# shares the daemon's event loop and one of the machine's two cores here; a publisher that
# waited on the command socket would publish next to nothing.
RATE_KEPT = 0.5


async def _replies_in_order(endpoint: str, payloads: list[bytes]) -> list[dict[str, Any] | None]:
    """Each reply to ``payloads`` (None where none came), from a peer in a process of its
    own (tests/reliability/fuzz_peer.py), waited for in a thread."""

    def run() -> list[dict[str, Any] | None]:
        spawn = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=1, mp_context=spawn) as pool:
            job = pool.submit(fuzz_peer.replies_in_order, endpoint, payloads, WINDOW,
                              REPLY_TIMEOUT_S)  # fmt: skip
            return job.result()

    return await asyncio.to_thread(run)


MIN_HOLD_S = 1.0  # long enough for several health messages (5 Hz in the rig)


def _done_and_observed(jobs: list[Any], out: dict[str, Any]) -> bool:
    """The burst is over and the row has seen the daemon's health for MIN_HOLD_S."""
    return bool(jobs) and jobs[-1].done() and time.monotonic() - out["t_inject"] >= MIN_HOLD_S


def _overall(obs: Observed) -> str:
    """The ``health`` cell: the daemon's published state throughout."""
    if obs.overall == {"ok"}:
        return "all ok"
    print(f"components not ok during the row: {obs.not_ok}")  # shown when the row fails
    return "/".join(sorted(obs.overall))


def _burst_cells(obs: Observed) -> tuple[str, str, str]:
    return _overall(obs), obs.motors(), NA


def _flood_cells(obs: Observed) -> tuple[str, str, str]:
    stopped_by_operator = obs.went_idle and obs.stop_reason == "stop command"
    return (
        _overall(obs),
        "stopped (the operator's stop)" if stopped_by_operator else obs.motors(),
        NA,
    )


def _state(rig: DaemonRig) -> dict[str, Any]:
    """What a malformed command could have changed."""
    d = rig.daemon
    est = d.ekf.estimate()
    return {
        "mode": d.motion.mode,
        "started": d.motion.gate.started,
        "pose_period_ns": d.pose_loop.period_ns,
        "xy": (est.x, est.y),
    }


def _commands_restarts(rig: DaemonRig) -> int:
    """The commands task's restarts as the published health says them."""
    return int(rig.component("commands").get("restarts", -1))


async def _burst(
    rig: DaemonRig, row_id: str, payloads: list[bytes], hold_s: float
) -> tuple[Observed, dict[str, Any]]:
    """Send ``payloads`` while the operator keeps the robot turning; observe the row."""
    d = rig.daemon
    assert d.cmd is not None
    out: dict[str, Any] = {}
    jobs: list[asyncio.Task[list[dict[str, Any] | None]]] = []

    async def fuzz() -> list[dict[str, Any] | None]:
        async with rig.keep_driving():  # the base station renews its command meanwhile
            return await _replies_in_order(d.cmd.endpoint if d.cmd else "", payloads)

    def inject() -> None:
        out["state0"] = _state(rig)
        out["history0"] = list(d.commands.history)
        out["refused0"] = d.cmd.refused if d.cmd else 0
        out["poses0"], out["t0"] = rig.poses, time.monotonic()
        out["t_inject"] = out["t0"]
        jobs.append(asyncio.create_task(fuzz()))

    async def clear() -> None:
        out["replies"] = await within(jobs[-1], FUZZ_BUDGET_S)
        out["span_s"] = time.monotonic() - out["t0"]
        out["poses_hz"] = (rig.poses - out["poses0"]) / out["span_s"]
        out["state1"] = _state(rig)
        out["history1"] = list(d.commands.history)
        out["refused1"] = d.cmd.refused if d.cmd else 0

    obs, cells = await measure_row(
        rig, row_id, "commands", inject, clear, cells=_burst_cells, hold_s=hold_s,
        resume_wait_s=3.0, hold_until=lambda: _done_and_observed(jobs, out),
    )  # type: ignore[arg-type]  # fmt: skip
    out["cells"] = cells
    return obs, out


async def _flood_and_stop(rig: DaemonRig) -> tuple[Observed, dict[str, Any]]:
    """One peer pipelines FLOOD_N malformed requests without waiting; meanwhile another
    peer sends ``stop``: its reply, and how many of the flood were served before it."""
    d = rig.daemon
    assert d.cmd is not None
    endpoint = d.cmd.endpoint
    out: dict[str, Any] = {}
    jobs: list[asyncio.Task[None]] = []
    flooder = rig.ctx.socket(zmq.DEALER)
    flooder.setsockopt(zmq.LINGER, 0)
    flooder.setsockopt(zmq.SNDHWM, 0)
    flooder.setsockopt(zmq.RCVHWM, 0)
    flooder.connect(endpoint)

    async def flood_then_stop() -> None:
        handled0 = d.cmd.served + d.cmd.refused if d.cmd else 0
        for i in range(FLOOD_N):
            await flooder.send_multipart([b"", b'{"cmd": "stop", "now": %d}' % i])
            if i % 100 == 99:
                await asyncio.sleep(0)
        # the backlog is arriving at the daemon: now the operator's stop
        await until(
            lambda: d.cmd is not None and d.cmd.served + d.cmd.refused - handled0 >= 50,
            REPLY_TIMEOUT_S, "the flood arriving at the daemon",
        )  # fmt: skip
        before = d.cmd.served + d.cmd.refused if d.cmd else 0
        t_send = time.monotonic()
        reply = await rig.cmd(cmd="stop")
        out["stop_reply_s"] = time.monotonic() - t_send
        out["stop_ok"] = reply["ok"]
        out["served_before_stop"] = (d.cmd.served + d.cmd.refused if d.cmd else 0) - before - 1
        out["backlog_at_stop"] = FLOOD_N - (before - handled0)
        got = 0
        while got < FLOOD_N:
            try:
                _empty, raw = await within(flooder.recv_multipart(), REPLY_TIMEOUT_S)
            except TimeoutError:
                break
            assert json.loads(raw)["ok"] is False
            got += 1
            if got % 100 == 0:
                await asyncio.sleep(0)
        out["flood_answered"] = got

    def inject() -> None:
        out["history0"] = list(d.commands.history)
        out["t_inject"] = time.monotonic()
        jobs.append(asyncio.create_task(flood_then_stop()))

    async def clear() -> None:
        await within(jobs[-1], FUZZ_BUDGET_S)
        out["history1"] = list(d.commands.history)

    try:
        obs, cells = await measure_row(
            rig, "cmd-flood-stop", "commands", inject, clear, cells=_flood_cells,
            hold_s=FUZZ_BUDGET_S, resume_wait_s=2.0, expect_resume=False,
            hold_until=lambda: _done_and_observed(jobs, out),
        )  # type: ignore[arg-type]  # fmt: skip
    finally:
        flooder.close(linger=0)
    out["cells"] = cells
    return obs, out


async def _commands(tmp_path: Path) -> dict[str, Any]:
    async def measure() -> dict[str, Any]:
        # asyncio's debug mode records a stack for every callback and future the loop
        # makes, which halves the daemon's throughput on a 2-core machine, and these rows
        # are floods, bound by it. Every other daemon test keeps it (tests/conftest.py).
        asyncio.get_running_loop().set_debug(False)
        await asyncio.sleep(0)  # this step began in debug mode and would be timed
        rng = random.Random(SEED)
        fuzz = malformed_commands(rng, FUZZ_N)
        out: dict[str, Any] = {"classes": Counter(name for name, _ in fuzz)}
        async with running_daemon(tmp_path, None) as rig:
            await rig.drive()
            poses0, t0 = rig.poses, time.monotonic()
            await asyncio.sleep(RATE_BEFORE_S)
            out["poses_hz_before"] = (rig.poses - poses0) / (time.monotonic() - t0)
            out["cmd-fuzz-live"] = await _burst(
                rig, "cmd-fuzz-live", [p for _, p in fuzz], FUZZ_BUDGET_S
            )
            out["cmd-deep-nesting"] = await _burst(
                rig, "cmd-deep-nesting", [DEEP] * DEEP_N, FUZZ_BUDGET_S
            )
            out["cmd-flood-stop"] = await _flood_and_stop(rig)
            out["restarts"] = _commands_restarts(rig)
            out["runs"] = rig.daemon.supervisor.tasks["commands"].runs
            out["internal_errors"] = rig.daemon.cmd.internal_errors if rig.daemon.cmd else -1
            out["status"] = await rig.cmd(cmd="status")
        return out

    return await observed("commands", measure)


def _check_burst(got: dict[str, Any], payloads: list[bytes]) -> dict[str, Any]:
    """The assertions shared by the fuzz rows; returns figures for the row."""
    replies = got["replies"]
    unanswered = sum(r is None for r in replies)
    accepted = [p[:80] for p, r in zip(payloads, replies, strict=True) if r and r.get("ok")]
    assert unanswered == 0, f"{unanswered} of {len(payloads)} malformed commands got no reply"
    assert not accepted, f"malformed commands accepted: {accepted[:3]}"
    assert all(isinstance(r and r.get("error"), str) and r["error"] for r in replies)
    assert got["refused1"] - got["refused0"] == len(payloads)
    # Nothing but the operator's renewals reached a handler, and nothing else changed.
    new = got["history1"][len(got["history0"]) :]
    assert got["history1"][: len(got["history0"])] == got["history0"]
    assert set(new) <= {"velocity"}, f"a malformed command reached a handler: {new}"
    s0, s1 = got["state0"], got["state1"]
    assert (s1["mode"], s1["started"], s1["pose_period_ns"]) == (
        s0["mode"], s0["started"], s0["pose_period_ns"],
    )  # fmt: skip
    moved = math.dist(s0["xy"], s1["xy"])
    assert moved < 0.1, f"the robot, turning in place, moved {moved:.2f} m"
    return {"n": len(payloads), "unanswered": unanswered, "accepted": len(accepted),
            "requests_per_s": len(payloads) / got["span_s"], "poses_hz": got["poses_hz"],
            "renewals": len(new), "moved_m": moved}  # fmt: skip


def _daemon_unharmed(got: dict[str, Any]) -> None:
    assert got["restarts"] == 0 and got["runs"] == 1, "the commands task was restarted"
    assert got["internal_errors"] == 0
    status = got["status"]
    assert status["ok"] and status["health"]["components"]["commands"]["state"] == "ok"


async def test_ten_thousand_malformed_commands_change_nothing(tmp_path) -> None:
    got = await _commands(tmp_path)
    _daemon_unharmed(got)
    obs, burst = got["cmd-fuzz-live"]
    payloads = [p for _, p in malformed_commands(random.Random(SEED), FUZZ_N)]
    figures = _check_burst(burst, payloads)
    assert len(got["classes"]) == 12 and min(got["classes"].values()) >= FUZZ_N // 20
    assert figures["poses_hz"] >= RATE_KEPT * got["poses_hz_before"], (
        f"the pose stream fell to {figures['poses_hz']:.0f}/s during the fuzz "
        f"({got['poses_hz_before']:.0f}/s before)"
    )
    _row("cmd-fuzz-live", obs, burst["cells"], "test_ten_thousand_malformed_commands_change_nothing",
         f"{figures['n']} malformed commands ({len(got['classes'])} classes) at "
         f"{figures['requests_per_s']:.0f}/s: all answered ok:false, 0 accepted, 0 unanswered; "
         f"poses {figures['poses_hz']:.0f}/s ({got['poses_hz_before']:.0f}/s before); "
         f"commands task restarts 0", figures)  # fmt: skip


async def test_deeply_nested_commands_are_answered(tmp_path) -> None:
    got = await _commands(tmp_path)
    _daemon_unharmed(got)
    obs, burst = got["cmd-deep-nesting"]
    figures = _check_burst(burst, [DEEP] * DEEP_N)
    errors = {r["error"] for r in burst["replies"] if r}
    assert errors == {"command is nested too deeply (more than 4 levels of arrays/objects)"}
    _row("cmd-deep-nesting", obs, burst["cells"], "test_deeply_nested_commands_are_answered",
         f"{DEEP_N} of {DEEP_N} answered: {errors.pop()}; commands task restarts 0",
         figures)  # fmt: skip


async def test_a_flood_does_not_delay_another_peers_stop(tmp_path) -> None:
    got = await _commands(tmp_path)
    _daemon_unharmed(got)
    obs, flood = got["cmd-flood-stop"]
    assert flood["stop_ok"] is True
    assert flood["backlog_at_stop"] > 1000, "the flood was served before the stop was sent"
    assert flood["served_before_stop"] <= 20, (
        f"{flood['served_before_stop']} flood requests were served before the operator's stop"
    )
    assert flood["flood_answered"] == FLOOD_N
    new = flood["history1"][len(flood["history0"]) :]
    assert set(new) <= {"velocity", "stop"} and new.count("stop") == 1, new
    _row("cmd-flood-stop", obs, flood["cells"], "test_a_flood_does_not_delay_another_peers_stop",
         f"stop answered in {flood['stop_reply_s'] * 1e3:.0f} ms, after "
         f"{flood['served_before_stop']} of a {flood['backlog_at_stop']}-request backlog; "
         f"all {FLOOD_N} flood requests answered ok:false",
         {k: v for k, v in flood.items() if k not in ("history0", "history1", "cells")})  # fmt: skip


def _row(
    row_id: str,
    obs: Observed,
    cells: tuple[str, str, str],
    test: str,
    said: str,
    figures: dict[str, Any],
) -> None:
    health, motors, resumed = cells
    record(
        row_id, outcome=RUNS, health=health, motors=motors, resumed=resumed,
        detect_s=obs.detect_s, stop_s=obs.stop_s, said=said, test=f"{__name__}::{test}",
        figures=figures,
    )  # fmt: skip
