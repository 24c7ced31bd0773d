"""Run the benchmark suite: discover stage modules, time them, add machine facts and ratios."""

from __future__ import annotations

import dataclasses
import importlib
import os
import platform
import sys
import time
import traceback
from collections.abc import Callable, Iterable
from importlib import metadata
from typing import Any

from robotd.bench.core import Stage, Timing, batches, measure, measure_interleaved
from robotd.bench.peak import cpuinfo_text, theoretical_peak, usable_cores

# Stage modules in robotd/bench, in pipeline order. A module that is absent is reported,
# not fatal: the suite measures what exists. "peak" runs just before the inference stages
# it is compared with, so both see about the same load.
AREAS = (
    "sensors",
    "sim",
    "vision",
    "peak",
    "cnn",
    "markers",
    "fusion",
    "kinematics",
    "protocol",
    "net",
    "daemon",
)

LIBRARIES = (
    "numpy",
    "opencv-python-headless",
    "onnxruntime",
    "onnx",
    "filterpy",
    "pyzmq",
    "scipy",
    "torch",
)

# The daemon's real-time run reports its latencies as extras of one long call; these
# become stages of their own: (new stage, source stage, extra prefix, count key).
# frame_to_pose runs from the frame's capture stamp; the simulated camera renders ahead
# of it and hands the frame over sim.camera_delivery_s after it (robotd.sensors.camera.sim),
# so capture_to_daemon is that delivery time plus the hand-over to the event loop, and
# received_to_pose is the daemon's own share. The paced inference stages report the
# inference alone (their own timing includes the idle gap before each run).
DERIVED = (
    ("daemon.frame_to_pose", "daemon.realtime", "frame_to_pose", "cnn_results"),
    ("daemon.capture_to_daemon", "daemon.realtime", "capture_to_daemon", "cnn_results"),
    ("daemon.received_to_pose", "daemon.realtime", "received_to_pose", "cnn_results"),
    *(
        (f"{stage}.infer", stage, "infer", "n_infer")
        for stage in (
            f"cnn.ort.paper360.{model}.{setting}.paced"
            for model in ("fp32", "int8-hybrid")
            for setting in ("all.t2", "all.t2.spin")
        )
    ),
)


# Stages whose callables are kept until the process exits instead of being freed after
# their measurement. daemon.pose_publish leaves a ZeroMQ context with an open socket in
# a reference cycle; when the garbage collector frees that cycle it clears the context's
# weak references to its sockets first, so Context.__del__ -> destroy() closes nothing
# and term() waits forever (seen: `robotd bench` hung before its JSON line). At exit
# pyzmq skips that term(). Remove once the stage closes what it opens.
KEEP_ALIVE = ("daemon.",)
_KEPT: list[Any] = []


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo (falls back to platform.processor())."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def cpu_details() -> dict[str, Any]:
    """Family/model/stepping, clock and the SIMD flags that matter for inference."""
    text = cpuinfo_text()
    fields: dict[str, str] = {}
    for line in text.splitlines():
        if ":" in line:
            k, v = line.split(":", 1)
            fields[k.strip()] = v.strip()
    flags = set(fields.get("flags", "").split())
    wanted = ("avx2", "fma", "avx512f", "avx512_vnni", "avx_vnni", "avx512_bf16", "avx512_fp16")
    simd = [f for f in wanted if f in flags] + sorted(f for f in flags if f.startswith("amx"))
    return {
        "family": fields.get("cpu family"),
        "model": fields.get("model"),
        "stepping": fields.get("stepping"),
        "mhz": fields.get("cpu MHz"),
        "hypervisor": "hypervisor" in flags,
        "simd": simd,
    }


def machine_facts() -> dict[str, Any]:
    """What the numbers were measured on: CPU, cores, load, Python and library versions."""
    versions: dict[str, str | None] = {}
    for name in LIBRARIES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    theory = theoretical_peak()
    return {
        "cpu": cpu_model(),
        "cpu_details": cpu_details(),
        "cores": os.cpu_count(),
        "usable_cores": usable_cores(),
        "theoretical_peak_gflops": theory.gflops if theory else None,
        "theoretical_peak_how": theory.how if theory else "clock unknown",
        "python": platform.python_version(),
        "platform": platform.platform(),
        "libraries": versions,
        "date": time.strftime("%Y-%m-%d %H:%M %Z"),
        "load_start": list(os.getloadavg()),
    }


def collect_stages(areas: Iterable[str]) -> tuple[list[Stage], dict[str, str]]:
    """Import each area's module and gather its stages; returns (stages, {area: problem})."""
    stages: list[Stage] = []
    problems: dict[str, str] = {}
    for area in areas:
        try:
            module = importlib.import_module(f"robotd.bench.{area}")
        except ModuleNotFoundError as err:
            problems[area] = f"not available: {err}"
            continue
        try:
            stages.extend(module.stages())
        except Exception as err:  # a broken area must not hide the others
            problems[area] = f"stages() failed: {err!r}"
    return stages, problems


def derived_timings(results: dict[str, Timing]) -> dict[str, Timing]:
    """Stages made from another stage's extras (see :data:`DERIVED`)."""
    out: dict[str, Timing] = {}
    for name, source, prefix, count in DERIVED:
        t = results.get(source)
        if t is None:
            continue
        p50, p99 = t.extra.get(f"{prefix}_p50_ms"), t.extra.get(f"{prefix}_p99_ms")
        if p50 is None or p99 is None:
            continue
        n = int(t.extra.get(count) or 0)
        run_s = float(t.extra.get("run_s") or 0.0)
        out[name] = Timing(
            name=name,
            n=n,
            p50_ms=float(p50),
            p99_ms=float(p99),
            mean_ms=float("nan"),
            per_s=n / run_s if run_s > 0 else float("nan"),
            extra={"from": source},
        )
    return out


def _returning(fn: Callable[[], Any]) -> Callable[[], Callable[[], Any]]:
    """A setup that hands back an already built callable."""
    return lambda: fn


def _run_batch(batch: list[Stage], results: dict[str, Timing], problems: dict[str, str]) -> None:
    keep = _KEPT if batch[0].name.startswith(KEEP_ALIVE) else None
    if len(batch) == 1:
        results[batch[0].name] = measure(batch[0], keep)
        return
    ok: list[Stage] = []
    for s in batch:  # set up each member alone: one that cannot start leaves the others
        try:
            fn = s.setup()
        except Exception as err:
            problems[s.name] = f"failed: {err!r}"
            traceback.print_exc(file=sys.stderr)
            continue
        if keep is not None:
            keep.append(fn)
        ok.append(dataclasses.replace(s, setup=_returning(fn)))
    for t in measure_interleaved(ok):
        results[t.name] = t


def run_suite(
    areas: Iterable[str] = AREAS,
    *,
    only: str | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Measure every stage; returns {"machine", "stages", "problems", "wall_s"}."""
    t0 = time.monotonic()
    machine = machine_facts()
    stages, problems = collect_stages(areas)
    if only:
        stages = [s for s in stages if only in s.name]
    results: dict[str, Timing] = {}
    for batch in batches(stages):
        if progress:
            progress(", ".join(s.name for s in batch))
        try:
            _run_batch(batch, results, problems)
        except Exception as err:
            for s in batch:
                if s.name not in results:
                    problems[s.name] = f"failed: {err!r}"
            traceback.print_exc(file=sys.stderr)
    results.update(derived_timings(results))
    machine["load_end"] = list(os.getloadavg())
    return {
        "machine": machine,
        "stages": results,
        "problems": problems,
        "wall_s": time.monotonic() - t0,
    }
