#!/usr/bin/env python3
"""A long fuzzing run of one target, summarised as one JSON line (docs/FAULTS.md).

    .venv/bin/python scripts/fuzz_long.py TARGET --runs 1000000 [--seed 1] [--timeout 10]

Runs ``python -m tests.fuzz.harness TARGET -runs=N`` on a copy of the committed seed corpus
(in ``build/fuzz/long/TARGET/corpus``, without the seeds of KNOWN_CRASHES; crash inputs go
to ``build/fuzz/long/TARGET/``),
keeps libFuzzer's log beside them, and prints what libFuzzer's final statistics say:
inputs executed, exec/s, coverage (edges, features), corpus size, new units, peak RSS,
the crash/timeout input if there was one, the wall time and the exact command. libFuzzer
stops at the first crash, so a run that reached ``runs`` executions found none. Exit
status: the harness's (0: no crash, no hang).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
CORPUS = REPO / "tests" / "fuzz" / "corpus"
sys.path.insert(0, str(REPO))
from tests.fuzz.targets import KNOWN_CRASHES  # noqa: E402  (after the path it needs)

_STAT = re.compile(r"^stat::(\w+):\s+(\d+)", re.M)
_PROGRESS = re.compile(
    r"^#(\d+)\s+\w+\s+cov: (\d+) ft: (\d+) corp: (\d+)/(\S+)(?: lim: \d+)? exec/s: (\d+)", re.M
)
_ARTIFACT = re.compile(r"Test unit written to (\S+)")


def parse_stats(log: str) -> dict[str, Any]:
    """The numbers libFuzzer printed: final ``stat::`` lines and the last progress line."""
    out: dict[str, Any] = {k: int(v) for k, v in _STAT.findall(log)}
    progress = _PROGRESS.findall(log)
    if progress:
        n, cov, ft, corp, corp_size, _rate = progress[-1]
        out.update(
            last_progress_execs=int(n),
            coverage_edges=int(cov),
            coverage_features=int(ft),
            corpus_units=int(corp),
            corpus_size=corp_size,
        )
    artifacts = _ARTIFACT.findall(log)
    out["artifact"] = artifacts[-1] if artifacts else None
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("target")
    ap.add_argument("--runs", type=int, default=1_000_000, help="inputs to execute")
    ap.add_argument("--seed", type=int, default=1, help="libFuzzer -seed (0: random)")
    ap.add_argument("--timeout", type=int, default=10, help="seconds one input may take")
    ap.add_argument("--out", type=Path, default=REPO / "build" / "fuzz" / "long")
    args = ap.parse_args(argv)
    out = args.out / args.target
    shutil.rmtree(out, ignore_errors=True)
    corpus = out / "corpus"
    known = [seed for (t, seed) in KNOWN_CRASHES if t == args.target]
    shutil.copytree(CORPUS / args.target, corpus, ignore=lambda _d, _names: known)
    cmd = [
        sys.executable,
        "-m",
        "tests.fuzz.harness",
        args.target,
        f"-runs={args.runs}",
        f"-seed={args.seed}",
        f"-timeout={args.timeout}",
        "-rss_limit_mb=2048",
        "-print_final_stats=1",
        f"-artifact_prefix={out}/",
        str(corpus),
    ]
    t0 = time.monotonic()
    proc = subprocess.run(
        cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, check=False
    )
    wall_s = time.monotonic() - t0
    (out / "fuzz.log").write_text(proc.stdout)
    stats = parse_stats(proc.stdout)
    executed = stats.get("number_of_executed_units", 0)
    summary = {
        "target": args.target,
        "runs_asked": args.runs,
        "inputs_executed": executed,
        "exec_per_s": stats.get("average_exec_per_sec"),
        "wall_s": round(wall_s, 1),
        "crashes": 0 if proc.returncode == 0 else 1,  # libFuzzer stops at the first
        "exit": proc.returncode,
        "artifact": stats["artifact"],
        "coverage_edges": stats.get("coverage_edges"),
        "coverage_features": stats.get("coverage_features"),
        "corpus_units": stats.get("corpus_units"),
        "corpus_size": stats.get("corpus_size"),
        "new_units": stats.get("new_units_added"),
        "peak_rss_mb": stats.get("peak_rss_mb"),
        "slowest_unit_s": stats.get("slowest_unit_time_sec"),
        "log": os.path.relpath(out / "fuzz.log", REPO),
        "command": " ".join(
            ["python scripts/fuzz_long.py", *(sys.argv[1:] if argv is None else argv)]
        ),
        "harness": " ".join(["python", *cmd[1:]]),
    }
    print(json.dumps(summary))
    return proc.returncode


if __name__ == "__main__":
    sys.exit(main())
