"""Soak: no growth, no leak, no missed watchdog.

Two parts (see tests/reliability/soak.py for why the daemon itself cannot be soaked
faster than real time):

- ``test_soak_components``: the daemon's per-event parts for ROBOTD_SOAK_MATCH_S of match
  in simulated time (default 180 s in CI; the figure in docs/FAULTS.md is the full
  1800 s = 30 min, ``ROBOTD_SOAK_MATCH_S=1800``), in a subprocess so RSS is its own;
- ``test_soak_daemon_realtime``: the whole running daemon (shipped CNN, simulated robot)
  for ROBOTD_SOAK_DAEMON_S of real time (default 30 s), driven from goal to goal, with a
  camera unplug and an MCU reset in the middle: RSS, threads and asyncio tasks sampled,
  systemd and MCU watchdogs watched.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from tests.reliability.rig import running_daemon, until
from tests.reliability.rows import REPO, ROWS_FILE
from tests.reliability.soak import rss_mb

MATCH_S = float(os.environ.get("ROBOTD_SOAK_MATCH_S", "180"))
DAEMON_S = float(os.environ.get("ROBOTD_SOAK_DAEMON_S", "30"))
RSS_BOUND_MB = 10.0  # growth after warm-up; a 60 B leak per control tick is 11 MB in 30 min
DAEMON_RSS_BOUND_MB = 25.0  # the test process: pytest, the daemon, the simulated robot
GOALS = ((2.0, 3.0), (4.5, 3.0), (4.5, 6.0), (2.0, 6.0))


def _save(name: str, figures: dict[str, Any]) -> None:
    out = ROWS_FILE.parent / f"{name}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(figures, indent=1, sort_keys=True))


def test_soak_components() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "tests.reliability.soak", "--duration", str(MATCH_S)],
        capture_output=True, text=True, timeout=max(600.0, MATCH_S), check=False, cwd=REPO,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    r = json.loads(proc.stdout.strip().splitlines()[-1])
    _save(f"soak_components_{int(MATCH_S)}", r)
    assert r["match_s"] == MATCH_S
    assert r["rss_growth_after_warmup_mb"] <= RSS_BOUND_MB, r["rss_mb"]
    assert r["mcu_watchdog_trips"] == 0, "a control tick missed the MCU watchdog"
    assert r["mcu_rx_errors"] == 0
    # the bounded buffers stay bounded: the filter's replay window (~1 s of events)
    assert r["ekf_history_events"] < 1000
    assert r["gate_history"] < 50
    # and it was a real match, not an idle loop
    assert r["goals_reached"] >= 0.5 * r["goals"] and r["goals"] >= MATCH_S / 10
    assert r["fixes_accepted"] >= 0.9 * r["fixes"]
    assert r["final_error_m"] < 0.5
    print(f"\ncomponent soak: {MATCH_S:.0f} s of match in {r['wall_s']:.0f} s; RSS "
          f"{r['rss_start_mb']} -> {r['rss_end_mb']} MB (growth after warm-up "
          f"{r['rss_growth_after_warmup_mb']} MB); {r['goals_reached']} goals")  # fmt: skip


async def test_soak_daemon_realtime(tmp_path: Path, cnn_model: Path) -> None:
    loop = asyncio.get_running_loop()
    samples: list[dict[str, Any]] = []
    async with running_daemon(tmp_path, cnn_model) as rig:
        d = rig.daemon
        await until(lambda: rig.health()["state"] == "ok", 20.0, "a healthy daemon")
        assert (await rig.cmd(cmd="set_pose", x=2.0, y=3.0, theta=math.pi / 2))["ok"]
        assert (await rig.cmd(cmd="start"))["ok"]
        base_threads = {t.name for t in threading.enumerate()}
        base_tasks = len(asyncio.all_tasks(loop))
        t0 = time.monotonic()
        goal, reached0, faults_done = 0, d.motion.goals_reached, set()
        next_sample = 0.0
        while (el := time.monotonic() - t0) < DAEMON_S:
            if d.motion.mode == "idle":  # next goal (also after a fault dropped the command)
                goal += 1
                gx, gy = GOALS[goal % len(GOALS)]
                await rig.cmd(cmd="goto", x=gx, y=gy)
            if el > DAEMON_S / 3 and "camera" not in faults_done:
                rig.sim.unplug_camera()
                faults_done.add("camera")
            if el > DAEMON_S / 3 + 2 and "replug" not in faults_done:
                rig.sim.replug_camera()
                faults_done.add("replug")
            if el > 2 * DAEMON_S / 3 and "mcu" not in faults_done:
                rig.sim.mcu.reset()
                faults_done.add("mcu")
            if el >= next_sample:
                samples.append({"t": round(el, 1), "rss_mb": round(rss_mb(), 1),
                                "threads": threading.active_count(),
                                "tasks": len(asyncio.all_tasks(loop)),
                                "control_skipped": d.motion.loop.skipped,
                                "mcu_trips": rig.component("mcu")["faults"].get("watchdog_trips", 0),
                                "control_p99_late_ms": d.motion.loop.jitter.summary()["p99"]})  # fmt: skip
                next_sample += 2.0
            await asyncio.sleep(0.05)
        await until(lambda: rig.health()["state"] == "ok", 20.0, "all ok after the faults")
        await asyncio.sleep(1.0)
        end_threads = {t.name for t in threading.enumerate()}
        end_tasks = len(asyncio.all_tasks(loop))
        wd_gap = rig.check_watchdog(since=t0)
        host_stalls = [(round(g, 2), round(w, 2)) for t, g, w in rig.host.stalls if t >= t0]
        mcu_trips = rig.component("mcu")["faults"].get("watchdog_trips", 0)
        goals = d.motion.goals_reached - reached0
        restarts = {k: v["restarts"] for k, v in rig.health()["components"].items()}
        poses = d.pose_seq
    warm = [s["rss_mb"] for s in samples if s["t"] >= DAEMON_S / 3]
    figures = {
        "duration_s": DAEMON_S, "samples": samples, "rss_start_mb": samples[0]["rss_mb"],
        "rss_end_mb": samples[-1]["rss_mb"], "rss_growth_after_warmup_mb": max(warm) - warm[0],
        "threads_start": len(base_threads), "threads_end": len(end_threads),
        "new_threads": sorted(end_threads - base_threads), "tasks_start": base_tasks,
        "tasks_end": end_tasks, "watchdog_max_gap_s": wd_gap, "mcu_watchdog_trips": mcu_trips,
        "goals_reached": goals, "restarts": restarts, "poses": poses,
        "host_stalls": host_stalls, "loadavg": os.getloadavg(),
        "unexplained_gaps": [tuple(round(v, 2) for v in g[1:]) for g in rig.host.unexplained],
    }  # fmt: skip
    _save("soak_daemon", figures)
    print(f"\ndaemon soak: {json.dumps({k: v for k, v in figures.items() if k != 'samples'})}")
    assert figures["rss_growth_after_warmup_mb"] <= DAEMON_RSS_BOUND_MB, samples
    # the camera's grab thread was replaced, not added to; the tasks are the same set
    assert not figures["new_threads"] or all(
        n.startswith(("ThreadPoolExecutor", "asyncio_")) for n in figures["new_threads"]
    ), figures["new_threads"]
    assert figures["threads_end"] <= figures["threads_start"] + 1
    assert end_tasks <= base_tasks + 1, (base_tasks, end_tasks)
    # The MCU watchdog (200 ms) may trip only while the host kept the daemon off the CPU
    # (the trip is then the watchdog doing its job); never while the daemon could run.
    # Every host stall is HOST_STALL_S or longer, long enough to starve it.
    explained = len(host_stalls)
    assert mcu_trips <= explained, (
        f"the MCU watchdog tripped {mcu_trips} times with {explained} host stalls to explain it"
    )
    assert goals >= 2
