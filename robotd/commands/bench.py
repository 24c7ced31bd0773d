"""`robotd bench [--json] [--only NAME] [--area AREA]`: the performance suite."""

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


def run(args: argparse.Namespace) -> int:
    """Measure, print a table, and with --json one JSON object last."""
    result = run_suite(
        args.area or AREAS,
        only=args.only,
        progress=lambda name: print(f"... {name}", file=sys.stderr, flush=True),
    )
    m = result["machine"]
    print(f"machine: {m['cpu']} ({m['cores']} cores), Python {m['python']}")
    print("libraries: " + ", ".join(f"{k} {v}" for k, v in m["libraries"].items() if v))
    rows = [[name, t.p50_ms, t.p99_ms, t.per_s, t.n] for name, t in result["stages"].items()]
    print_table(["stage", "p50 ms", "p99 ms", "per s", "n"], rows)
    ratios = compute_ratios(result["stages"])
    if ratios:
        print()
        print_table(
            ["ratio", "value", "meaning"],
            [[k, v["value"], v["meaning"]] for k, v in ratios.items()],
        )
    for what, problem in result["problems"].items():
        print(f"note: {what}: {problem}")
    if args.json:
        out: dict[str, Any] = {
            "machine": m,
            "stages": {name: t.as_dict() for name, t in result["stages"].items()},
            "ratios": {k: v["value"] for k, v in ratios.items()},
            "problems": result["problems"],
        }
        print_json_line(out)
    return 0
