"""Timing primitives of the benchmark suite.

A :class:`Stage` names a measurement and knows how to build the callable it times
(``setup`` runs once, outside the timing). :func:`measure` runs it after a warm-up and
returns percentiles from ``time.perf_counter_ns``. Speed targets are judged here, never
in unit tests; compare stages as ratios measured in the same run.

On a shared, noisy machine two stages measured one after the other can see different
loads. Stages that share a ``group`` are therefore measured *interleaved*
(:func:`measure_interleaved`): one call of each in turn, so every member sees the same
load and their ratio is fair even when the absolute numbers are not.
"""

from __future__ import annotations

import atexit
import contextlib
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

_CLOSERS: list[Callable[[], None]] = []


def close_at_exit(close: Callable[[], None]) -> None:
    """Run ``close`` when the process exits (newest first): sockets, ptys and simulators
    that a stage's setup opened and that live as long as the suite."""
    _CLOSERS.append(close)


def close_all() -> None:
    """Run every :func:`close_at_exit` closer now (newest first; errors are ignored)."""
    while _CLOSERS:
        with contextlib.suppress(Exception):  # best effort at exit
            _CLOSERS.pop()()


atexit.register(close_all)


@dataclass(frozen=True)
class Timing:
    """Percentiles of one stage, milliseconds per call, and calls per second at the median.

    ``min_ms`` is the fastest call (what the code can do undisturbed); ``cpu_ms`` the
    process CPU time per call (all threads: a spinning thread pool shows up here, and a
    call that waits shows less CPU than wall time). ``per_s`` is items per second at
    the median (``items_per_call`` / p50).
    """

    name: str
    n: int
    p50_ms: float
    p99_ms: float
    mean_ms: float
    per_s: float
    min_ms: float = float("nan")
    cpu_ms: float = float("nan")
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {
            "n": self.n,
            "p50_ms": self.p50_ms,
            "p99_ms": self.p99_ms,
            "mean_ms": self.mean_ms,
            "min_ms": self.min_ms,
            "cpu_ms": self.cpu_ms,
            "per_s": self.per_s,
            **self.extra,
        }


@dataclass(frozen=True)
class Stage:
    """One benchmark: ``setup()`` returns the zero-argument callable to time.

    ``items_per_call`` scales ``per_s`` when one call handles several items (a batch).
    ``group``: consecutive stages with the same group are measured interleaved.
    ``extra`` is called after the timing; its dict is added to the stage's JSON.
    """

    name: str
    setup: Callable[[], Callable[[], Any]]
    n: int = 200
    warmup: int = 10
    items_per_call: int = 1
    extra: Callable[[], dict[str, Any]] | None = None
    group: str | None = None


def timing_from_samples(
    name: str,
    samples_ns: Sequence[int] | np.ndarray,
    items_per_call: int = 1,
    *,
    cpu_ns: float | None = None,
) -> Timing:
    """Percentiles from raw per-call durations in nanoseconds (``cpu_ns``: CPU per call).

    Raises ValueError for an empty sample.
    """
    ms = np.asarray(samples_ns, dtype=np.float64) / 1e6
    if ms.size == 0:
        raise ValueError(f"stage {name!r}: no samples to summarise")
    p50 = float(np.percentile(ms, 50))
    return Timing(
        name=name,
        n=int(ms.size),
        p50_ms=p50,
        p99_ms=float(np.percentile(ms, 99)),
        mean_ms=float(ms.mean()),
        per_s=(1000.0 / p50 * items_per_call) if p50 > 0 else float("inf"),
        min_ms=float(ms.min()),
        cpu_ms=float("nan") if cpu_ns is None else cpu_ns / 1e6,
    )


def _with_extra(timing: Timing, stage: Stage) -> Timing:
    if stage.extra is not None:
        try:
            timing.extra.update(stage.extra())
        except Exception as err:  # the timing stands; say why its facts are missing
            timing.extra["extra_error"] = repr(err)
    return timing


def measure(stage: Stage, keep: list[Any] | None = None) -> Timing:
    """Time ``stage`` ``n`` times after ``warmup`` untimed calls.

    ``keep``: the timed callable is appended to it, so that whatever it holds outlives
    the measurement (see ``robotd.bench.runner.KEEP_ALIVE``).
    """
    fn = stage.setup()
    if keep is not None:
        keep.append(fn)
    for _ in range(stage.warmup):
        fn()
    samples = np.empty(stage.n, dtype=np.int64)
    clock = time.perf_counter_ns
    cpu0 = time.process_time_ns()
    for i in range(stage.n):
        t0 = clock()
        fn()
        samples[i] = clock() - t0
    cpu = (time.process_time_ns() - cpu0) / max(stage.n, 1)
    timing = timing_from_samples(stage.name, samples, stage.items_per_call, cpu_ns=cpu)
    return _with_extra(timing, stage)


def measure_interleaved(stages: Sequence[Stage]) -> list[Timing]:
    """Time several stages round-robin (one call of each in turn) so they share the load.

    Each stage still gets its own ``warmup`` and ``n``; a stage with a smaller ``n``
    drops out of the rotation when it has its samples.
    """
    fns = [s.setup() for s in stages]
    for s, fn in zip(stages, fns, strict=True):
        for _ in range(s.warmup):
            fn()
    samples = [np.empty(s.n, dtype=np.int64) for s in stages]
    cpu = [0] * len(stages)
    clock, cpu_clock = time.perf_counter_ns, time.process_time_ns
    for i in range(max((s.n for s in stages), default=0)):
        for k, (s, fn) in enumerate(zip(stages, fns, strict=True)):
            if i >= s.n:
                continue
            c0 = cpu_clock()
            t0 = clock()
            fn()
            samples[k][i] = clock() - t0
            cpu[k] += cpu_clock() - c0
    return [
        _with_extra(
            timing_from_samples(s.name, samples[k], s.items_per_call, cpu_ns=cpu[k] / max(s.n, 1)),
            s,
        )
        for k, s in enumerate(stages)
    ]


def batches(stages: Sequence[Stage]) -> list[list[Stage]]:
    """Split a stage list into runs: consecutive members of one group, else single stages."""
    out: list[list[Stage]] = []
    for s in stages:
        if s.group is not None and out and out[-1][0].group == s.group:
            out[-1].append(s)
        else:
            out.append([s])
    return out
