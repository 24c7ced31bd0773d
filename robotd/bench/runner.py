"""Run the benchmark suite: discover stage modules, time them, add machine facts and ratios."""

from __future__ import annotations

import importlib
import os
import platform
import sys
import time
import traceback
from collections.abc import Callable, Iterable
from importlib import metadata
from typing import Any

from robotd.bench.core import Stage, Timing, measure

# Stage modules in robotd/bench, in pipeline order. A module that is absent is reported,
# not fatal: the suite measures what exists.
AREAS = ("sensors", "sim", "vision", "markers", "fusion", "kinematics", "protocol", "net", "daemon")

LIBRARIES = (
    "numpy",
    "opencv-python-headless",
    "onnxruntime",
    "filterpy",
    "pyzmq",
    "scipy",
    "torch",
)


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


def machine_facts() -> dict[str, Any]:
    """What the numbers were measured on: CPU, cores, Python and library versions."""
    versions: dict[str, str | None] = {}
    for name in LIBRARIES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "libraries": versions,
        "date": time.strftime("%Y-%m-%d"),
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


def run_suite(
    areas: Iterable[str] = AREAS,
    *,
    only: str | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Measure every stage; returns {"machine", "stages", "problems"}."""
    stages, problems = collect_stages(areas)
    results: dict[str, Timing] = {}
    for stage in stages:
        if only and only not in stage.name:
            continue
        if progress:
            progress(stage.name)
        try:
            results[stage.name] = measure(stage)
        except Exception as err:
            problems[stage.name] = f"failed: {err!r}"
            traceback.print_exc(file=sys.stderr)
    return {"machine": machine_facts(), "stages": results, "problems": problems}
