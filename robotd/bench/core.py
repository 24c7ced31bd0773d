"""Timing primitives of the benchmark suite.

A :class:`Stage` names a measurement and knows how to build the callable it times
(``setup`` runs once, outside the timing). :func:`measure` runs it after a warm-up and
returns percentiles from ``time.perf_counter_ns``. Speed targets are judged here, never
in unit tests; compare stages as ratios measured in the same run.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Timing:
    """Percentiles of one stage, milliseconds per call, and calls per second at the median."""

    name: str
    n: int
    p50_ms: float
    p99_ms: float
    mean_ms: float
    per_s: float
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {
            "n": self.n,
            "p50_ms": self.p50_ms,
            "p99_ms": self.p99_ms,
            "mean_ms": self.mean_ms,
            "per_s": self.per_s,
            **self.extra,
        }


@dataclass(frozen=True)
class Stage:
    """One benchmark: ``setup()`` returns the zero-argument callable to time.

    ``items_per_call`` scales ``per_s`` when one call handles several items (a batch).
    """

    name: str
    setup: Callable[[], Callable[[], Any]]
    n: int = 200
    warmup: int = 10
    items_per_call: int = 1
    extra: Callable[[], dict[str, Any]] | None = None


def timing_from_samples(
    name: str, samples_ns: list[int] | np.ndarray, items_per_call: int = 1
) -> Timing:
    """Percentiles from raw per-call durations in nanoseconds."""
    ms = np.asarray(samples_ns, dtype=np.float64) / 1e6
    p50 = float(np.percentile(ms, 50))
    return Timing(
        name=name,
        n=int(ms.size),
        p50_ms=p50,
        p99_ms=float(np.percentile(ms, 99)),
        mean_ms=float(ms.mean()),
        per_s=(1000.0 / p50 * items_per_call) if p50 > 0 else float("inf"),
    )


def measure(stage: Stage) -> Timing:
    """Time ``stage`` ``n`` times after ``warmup`` untimed calls."""
    fn = stage.setup()
    for _ in range(stage.warmup):
        fn()
    samples = np.empty(stage.n, dtype=np.int64)
    clock = time.perf_counter_ns
    for i in range(stage.n):
        t0 = clock()
        fn()
        samples[i] = clock() - t0
    timing = timing_from_samples(stage.name, samples, stage.items_per_call)
    if stage.extra is not None:
        timing.extra.update(stage.extra())
    return timing
