"""Benchmark stages of the daemon: a simulated real-time run, and its hot paths.

``daemon.realtime`` runs :class:`robotd.daemon.Daemon` against the simulated robot in real
time (camera at 30 fps, the shipped model when it exists) for RUN_S seconds after a
WARMUP_S warm-up, and reports in its extras, next to its targets (``TARGETS``):

- ``frame_to_pose_p99_ms``: capture of a frame -> the pose that includes its CNN fix is
  published (target <= 15 ms). In simulation the capture -> daemon part is the simulated
  camera's render time (``capture_to_daemon_*``), so ``received_to_pose_*`` (frame handed
  to the daemon -> pose out: heading lookup, executor, pre-processing, onnxruntime, EKF
  replay, publish) is the daemon's own share; ``overhead_*`` is that without the executor;
- ``pose_rate_hz``: poses published per second (target >= 100), the 100 Hz stream plus
  one right after each CNN fix; ``periodic_pose_rate_hz``: the 100 Hz stream alone;
- ``control_jitter_p99_ms``: lateness of the 100 Hz control ticks (target <= 2 ms);
- ``daemon_cpu_pct``: CPU of the daemon's own threads (event loop, IMU driver, inference
  executor less the time inside onnxruntime, default executor) as % of one core (target
  <= 60); the simulator's threads (renderer = the camera, physics, MCU) are left out;
- ``rss_mb``: the whole process's resident memory, simulator included (target <= 300);
- ``gc_full_ms``: a full cyclic-GC collection in the daemon's process as it runs (its
  start-up heap frozen), against ``gc_full_unfrozen_ms`` with that heap collectable: the
  pause stops every thread, so it must stay well under the MCU's 200 ms watchdog.

The stage's timing is the run itself (one call), in a fresh interpreter (the suite's own
process carries the earlier stages' libraries and threads). ``daemon.command_flood``
(:mod:`robotd.bench.flood`) is the same run with a peer flooding the command socket in
some of its windows: the control jitter with and without the flood. The other stages
time one control tick, one pose publication and one health message on a daemon that is
not running.
Run them with ``robotd bench --area daemon`` or ``python -m robotd.bench.daemon [--json]
[--rt [PRIORITY]]``; ``--rt`` runs the daemon under SCHED_FIFO as the systemd unit does.
"""

from __future__ import annotations

import asyncio
import dataclasses
import os
import sys
import threading
import time
from collections.abc import Callable
from typing import Any, Final

from robotd.bench.core import Stage
from robotd.config import Config, load_config
from robotd.daemon.health import LatencyStats

WARMUP_S: Final = 4.0  # calibration, model load, the first frames
RUN_S: Final = 12.0
UNIT_RT_PRIORITY: Final = 10  # systemd/robotd.service CPUSchedulingPriority=
GC_REPEATS: Final = 5  # full collections timed per variant (median)
KEEP_ALL: Final = 1_000_000  # latency windows large enough to keep every sample
# Left out of the daemon's CPU: the camera's grab thread only waits for the simulator
# process's render here (a real V4L2 grab would decode MJPG in it).
SIM_THREADS: Final = ("robotd-camera", "sim-mcu", "robotd-sim-physics")
TARGETS: Final = {
    "frame_to_pose_p99_ms": ("<=", 15.0),
    "received_to_pose_p99_ms": ("<=", 15.0),
    "pose_rate_hz": (">=", 100.0),
    "control_jitter_p99_ms": ("<=", 2.0),
    "daemon_cpu_pct": ("<=", 60.0),
    "rss_mb": ("<=", 300.0),
}


def bench_config(*overrides: str, **sections: dict[str, Any]) -> Config:
    """The simulated robot on free local ports (the benchmark must not collide with a daemon).

    Its process runs SCHED_IDLE (``sim.process_sched``): it stands in for the camera,
    MCU and motors, which take no CPU from the robot's computer; the daemon is measured,
    not the simulator. ``overrides``: more ``section.key=value`` settings (``--set``).
    """
    cfg = load_config(env={}, overrides=["net.pub_endpoint=tcp://127.0.0.1:*",
                                          "net.cmd_endpoint=tcp://127.0.0.1:*",
                                          "sim.process_sched=idle", *overrides])  # fmt: skip
    for name, values in sections.items():
        cfg = dataclasses.replace(cfg, **{name: dataclasses.replace(getattr(cfg, name), **values)})
    return cfg


def _thread_cpu_s(thread: threading.Thread) -> float:
    if thread.ident is None or not thread.is_alive():
        return 0.0
    try:
        return time.clock_gettime(time.pthread_getcpuclockid(thread.ident))
    except (OSError, AttributeError):
        return 0.0


def _daemon_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if not t.name.startswith(SIM_THREADS)]


def _rss_mb() -> float:
    with open("/proc/self/status", encoding="ascii") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def _set_fifo(priority: int) -> str:
    """SCHED_FIFO for the calling thread (and the threads it starts), as the unit's
    CPUSchedulingPolicy=fifo gives the daemon; the policy in force, for the report."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, AttributeError, OSError) as err:
        return f"normal (SCHED_FIFO refused: {err})"
    return f"SCHED_FIFO {priority}"


async def _realtime_run(
    cfg: Config, warmup_s: float, run_s: float, rt_priority: int | None = None
) -> dict[str, Any]:
    from robotd.daemon.service import Daemon
    from robotd.daemon.simproc import SimRobotProcess

    sim = SimRobotProcess(cfg)
    await sim.start()  # the simulator process keeps the normal policy: it is "the hardware"
    policy = "normal" if rt_priority is None else _set_fifo(rt_priority)
    daemon = await asyncio.to_thread(Daemon, cfg, sim=sim)
    task = asyncio.create_task(daemon.run(signals=False))
    async with asyncio.timeout(30.0):
        await daemon.ready.wait()
    await asyncio.sleep(warmup_s)
    # From here on every sample is kept (the health windows hold only the last 512).
    vision = daemon.health.component("vision")
    for name in ("frame_to_pose", "received_to_pose", "overhead", "onnx"):
        vision.latencies[name] = LatencyStats(KEEP_ALL)
    camera = daemon.health.component("camera")
    camera.latencies["capture_to_daemon"] = LatencyStats(KEEP_ALL)
    daemon.motion.loop.jitter = LatencyStats(KEEP_ALL)
    daemon.health.component("control").latencies["jitter"] = daemon.motion.loop.jitter
    threads = _daemon_threads()
    cpu0 = {t: _thread_cpu_s(t) for t in threads}
    onnx0, poses0, frames0 = daemon.vision.onnx_s_total, daemon.pose_seq, sim.frames_rendered
    ticks0 = daemon.pose_loop.ticks
    t0 = time.monotonic()
    await asyncio.sleep(run_s)
    elapsed = time.monotonic() - t0
    cpu_s = sum(_thread_cpu_s(t) - c for t, c in cpu0.items())
    onnx_s = daemon.vision.onnx_s_total - onnx0
    out: dict[str, Any] = {
        "run_s": elapsed,
        "pose_rate_hz": (daemon.pose_seq - poses0) / elapsed,
        "control_jitter_p99_ms": daemon.motion.loop.jitter.summary()["p99"],
        "control_jitter_p50_ms": daemon.motion.loop.jitter.summary()["p50"],
        "control_ticks_skipped": daemon.motion.loop.skipped,
        "frames_rendered": sim.frames_rendered - frames0,
        "cnn_results": vision.latencies["onnx"].summary()["n"],
        "onnx_ms_p50": vision.latencies["onnx"].summary()["p50"],
        "daemon_cpu_pct": 100.0 * (cpu_s - onnx_s) / elapsed,
        "daemon_cpu_with_inference_pct": 100.0 * cpu_s / elapsed,
        "rss_mb": _rss_mb(),
        "scheduling": policy,
        "load_1min": os.getloadavg()[0],
        "vision_state": vision.state,
        "vision_reason": vision.reason,
        "ekf_replays": daemon.ekf.stats.replays,
        "ekf_replayed_events": daemon.ekf.stats.replayed_events,
        "feed_dropped": daemon.feed.dropped,
        "feed_pushed": daemon.feed.pushed,
        "feed_delay_ms": daemon.feed.delay_ns / 1e6,
        "loop_pinned_cpu": daemon.pinning.cpu if daemon.pinning and daemon.pinning.active else None,
        "threads_moved_off_loop_cpu": daemon.pinning.moved if daemon.pinning else 0,
    }
    f2p = vision.latencies["frame_to_pose"].summary()
    out["frame_to_pose_p99_ms"] = f2p["p99"] if f2p["n"] else None
    out["frame_to_pose_p50_ms"] = f2p["p50"] if f2p["n"] else None
    for key, stats in (
        ("received_to_pose", vision.latencies["received_to_pose"]),
        ("overhead", vision.latencies["overhead"]),
        ("capture_to_daemon", camera.latencies["capture_to_daemon"]),
    ):
        summary = stats.summary()
        out[f"{key}_p50_ms"] = summary["p50"] if summary["n"] else None
        out[f"{key}_p99_ms"] = summary["p99"] if summary["n"] else None
    out["periodic_pose_rate_hz"] = (daemon.pose_loop.ticks - ticks0) / elapsed
    out.update(gc_pauses())
    daemon.request_stop("benchmark over")
    await task
    return out


def gc_pauses(repeats: int = GC_REPEATS) -> dict[str, Any]:
    """The cyclic garbage collector's full-collection pause in this process (ms, median of
    ``repeats``): as the daemon leaves it (its start-up heap frozen, robotd.daemon.service)
    and with that heap handed back, then frozen again. Every thread waits for the GIL
    meanwhile, the event loop, the MCU link and the IMU driver included."""
    import gc
    import statistics

    def full_ms() -> float:
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            gc.collect()
            times.append((time.perf_counter() - t0) * 1e3)
        return statistics.median(times)

    out: dict[str, Any] = {"gc_frozen_objects": gc.get_freeze_count()}
    out["gc_full_ms"] = full_ms()
    out["gc_tracked_objects"] = len(gc.get_objects())
    frozen = gc.get_freeze_count() > 0
    gc.unfreeze()
    out["gc_full_unfrozen_ms"] = full_ms()
    if frozen:
        gc.freeze()
    return out


def realtime_metrics(
    cfg: Config | None = None,
    *,
    warmup_s: float = WARMUP_S,
    run_s: float = RUN_S,
    rt_priority: int | None = None,
) -> dict[str, Any]:
    """Run the daemon against the simulated robot in real time; the metrics above.

    ``rt_priority``: run the daemon (not the simulator) under SCHED_FIFO at this priority,
    as systemd/robotd.service does (needs root or CAP_SYS_NICE).
    """
    return asyncio.run(_realtime_run(cfg or bench_config(), warmup_s, run_s, rt_priority))


def _realtime_in_fresh_process() -> dict[str, Any]:
    """:func:`realtime_metrics` in a new interpreter, as the daemon runs on the robot.

    In the suite's own process the earlier stages leave torch, a dozen onnxruntime
    sessions and their thread pools behind: a heap and threads the daemon never has
    (RSS 250-260 MB instead of 173; control jitter p99 1.95-2.15 ms instead of 0.8-1.5).
    """
    import json
    import subprocess

    proc = subprocess.run(
        [sys.executable, "-m", "robotd.bench.daemon", "--json"],
        capture_output=True, text=True, timeout=WARMUP_S + RUN_S + 120.0, check=False,
    )  # fmt: skip
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if proc.returncode != 0 or not lines:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-5:]
        raise RuntimeError(f"daemon benchmark process failed (exit {proc.returncode}): {tail}")
    out: dict[str, Any] = json.loads(lines[-1])
    return out


def _realtime_stage() -> Stage:
    result: dict[str, Any] = {}

    def setup() -> Callable[[], Any]:
        def run() -> None:
            result.clear()
            result.update(_realtime_in_fresh_process())

        return run

    return Stage("daemon.realtime", setup, n=1, warmup=0, extra=lambda: dict(result))


def _idle_daemon() -> Any:
    from robotd.daemon.service import Daemon

    cfg = bench_config(vision={"method": "none"})
    return Daemon(cfg)


def _control_tick() -> Callable[[], Any]:
    d = _idle_daemon()
    d.motion.start()
    d.ekf.set_pose(time.monotonic_ns(), 2.0, 3.0, 0.5)
    d.motion.ctl.goto(time.monotonic_ns(), 4.0, 5.0, 1.0)
    return lambda: d.motion.step(time.monotonic_ns())


def _pose_publish() -> Callable[[], Any]:
    import zmq.asyncio

    from robotd.net.publisher import Publisher

    d = _idle_daemon()
    d.pub = Publisher("tcp://127.0.0.1:*", context=zmq.asyncio.Context())
    d.ekf.set_pose(time.monotonic_ns(), 2.0, 3.0, 0.5)
    return d.publish_pose


def _health_message() -> Callable[[], Any]:
    from robotd.net.schema import encode

    d = _idle_daemon()
    for name in ("mcu", "imu", "camera", "vision", "control", "publisher"):
        d.health.component(name).tick("x")
    return lambda: encode(d.health_message())


def stages() -> list[Stage]:
    """The real-time run, the same under a command flood, then one control tick, one pose
    publication, one health message."""
    from robotd.bench.flood import command_flood_stage

    return [
        _realtime_stage(),
        command_flood_stage(),
        Stage("daemon.control_tick", _control_tick, n=2000, warmup=100),
        Stage("daemon.pose_publish", _pose_publish, n=2000, warmup=100),
        Stage("daemon.health_message", _health_message, n=200, warmup=10),
    ]


def main() -> int:
    """``python -m robotd.bench.daemon [--json] [--rt [PRIORITY]] [--set KEY=VALUE ...]``:
    the real-time metrics against the targets."""
    from robotd.commands.common import print_json_line, print_table

    rt = None
    if "--rt" in sys.argv:  # --rt [PRIORITY]: the unit's scheduling
        i = sys.argv.index("--rt")
        nxt = sys.argv[i + 1] if i + 1 < len(sys.argv) else ""
        rt = int(nxt) if nxt.isdigit() else UNIT_RT_PRIORITY
    sets = [sys.argv[i + 1] for i, a in enumerate(sys.argv[:-1]) if a == "--set"]
    metrics = realtime_metrics(bench_config(*sets), rt_priority=rt)
    metrics["settings"] = sets
    rows = []
    for key, (op, target) in TARGETS.items():
        value = metrics.get(key)
        ok = None if value is None else (value <= target if op == "<=" else value >= target)
        rows.append([key, value, f"{op} {target:g}", {None: "n/a", True: "ok", False: "MISS"}[ok]])
    print(
        f"machine: {os.cpu_count()} cores; load {os.getloadavg()[0]:.1f}; {metrics['scheduling']}"
    )
    print_table(["metric", "value", "target", ""], rows)
    if "--json" in sys.argv:
        print_json_line(metrics)
    return 0


if __name__ == "__main__":
    sys.exit(main())
