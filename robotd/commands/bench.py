"""`robotd bench [--json] [--only NAME] [--area AREA]`: the performance suite.

Prints the machine (CPU, cores, load before and after, library versions), one row per
stage (p50, p99, fastest call, process CPU per call, throughput) and the ratios; with
``--json`` the last line is one JSON object: ``machine``, ``stages`` (each with ``p50_ms``,
``p99_ms``, ...), ``ratios`` (name -> value), ``ratio_notes`` (name -> meaning),
``problems`` and ``wall_s``. The results of a full run are kept in benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from robotd.bench.ratios import compute_ratios
from robotd.bench.runner import AREAS, run_suite
from robotd.commands.common import add_json_argument, print_json_line, print_table


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `robotd bench`."""
    add_json_argument(parser)
    parser.add_argument("--only", metavar="TEXT", help="run only stages whose name contains TEXT")
    parser.add_argument(
        "--area", action="append", choices=AREAS, help="limit to these areas (repeatable)"
    )


def _load(values: list[float]) -> str:
    return "/".join(f"{v:.1f}" for v in values)


def run(args: argparse.Namespace) -> int:
    """Measure, print a table, and with --json one JSON object last."""
    result = run_suite(
        args.area or AREAS,
        only=args.only,
        progress=lambda name: print(f"... {name}", file=sys.stderr, flush=True),
    )
    m = result["machine"]
    d = m["cpu_details"]
    print(
        f"machine: {m['cpu']} (family {d['family']} model {d['model']}, {d['mhz']} MHz"
        f"{', virtual' if d['hypervisor'] else ''}), {m['cores']} cores; "
        f"SIMD {' '.join(d['simd']) or '-'}"
    )
    print(
        f"load average (1/5/15 min): {_load(m['load_start'])} at start, "
        f"{_load(m['load_end'])} at end; {result['wall_s']:.0f} s"
    )
    print(f"Python {m['python']}; " + ", ".join(f"{k} {v}" for k, v in m["libraries"].items() if v))
    rows = [
        [name, t.p50_ms, t.p99_ms, t.min_ms, t.cpu_ms, t.per_s, t.n]
        for name, t in result["stages"].items()
    ]
    print_table(["stage", "p50 ms", "p99 ms", "min ms", "cpu ms", "per s", "n"], rows)
    ratios = compute_ratios(result["stages"], m)
    if ratios:
        print()
        print_table(
            ["ratio", "value", "meaning"],
            [[k, v["value"], v["meaning"]] for k, v in ratios.items()],
        )
    if m["theoretical_peak_gflops"]:
        print(
            f"theoretical peak: {m['theoretical_peak_gflops']:.0f} GFLOP/s = {m['theoretical_peak_how']}"
        )
    for what, problem in result["problems"].items():
        print(f"note: {what}: {problem}")
    if args.json:
        out: dict[str, Any] = {
            "machine": m,
            "stages": {name: t.as_dict() for name, t in result["stages"].items()},
            "ratios": {k: v["value"] for k, v in ratios.items()},
            "ratio_notes": {k: v["meaning"] for k, v in ratios.items()},
            "problems": result["problems"],
            "wall_s": result["wall_s"],
        }
        print_json_line(out)
    return 0
