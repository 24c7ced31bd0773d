"""The benchmark harness: percentiles, discovery of areas, and the --json contract."""

from __future__ import annotations

import json

from robotd.bench.core import Stage, measure, timing_from_samples
from robotd.bench.runner import collect_stages
from robotd.cli import main


def test_percentiles_from_samples() -> None:
    t = timing_from_samples("x", [1_000_000] * 98 + [5_000_000, 9_000_000])
    assert t.p50_ms == 1.0 and t.n == 100
    assert 5.0 < t.p99_ms <= 9.0
    assert t.per_s == 1000.0


def test_measure_calls_setup_once_and_times_n_calls() -> None:
    calls = {"setup": 0, "run": 0}

    def setup():  # type: ignore[no-untyped-def]
        calls["setup"] += 1

        def run() -> None:
            calls["run"] += 1

        return run

    t = measure(Stage("s", setup, n=7, warmup=3))
    assert calls == {"setup": 1, "run": 10} and t.n == 7


def test_missing_area_is_reported_not_fatal() -> None:
    stages, problems = collect_stages(["kinematics", "no_such_area"])
    assert {s.name for s in stages} >= {"kinematics.wheel_speeds"}
    assert "no_such_area" in problems


def test_bench_json_last_line(capsys) -> None:  # type: ignore[no-untyped-def]
    assert main(["bench", "--area", "kinematics", "--json"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    out = json.loads(last)
    assert out["stages"]["kinematics.wheel_speeds"]["p99_ms"] > 0
    assert out["machine"]["cores"] >= 1
