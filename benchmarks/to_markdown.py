"""Turn the JSON line of `robotd bench --json` into the Markdown tables of RESULTS.md.

    .venv/bin/robotd bench --json | tail -1 > benchmarks/results/DATE.json
    .venv/bin/python benchmarks/to_markdown.py benchmarks/results/DATE.json

Prints the machine line, one table row per stage (p50, p99, fastest call, process CPU
per call, throughput, n) and the ratios with their meanings.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any


def _num(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        if v == 0 or 0.01 <= abs(v) < 10_000:
            return f"{v:.3g}" if abs(v) < 100 else f"{v:.0f}"
        return f"{v:.3g}"
    return str(v)


def render(doc: dict[str, Any]) -> str:
    """The Markdown for one suite run."""
    m = doc["machine"]
    d = m.get("cpu_details", {})
    libs = ", ".join(f"{k} {v}" for k, v in m["libraries"].items() if v)
    load0 = "/".join(f"{x:.1f}" for x in m.get("load_start", []))
    load1 = "/".join(f"{x:.1f}" for x in m.get("load_end", []))
    lines = [
        f"- date: {m['date']}; suite wall time {doc.get('wall_s', 0):.0f} s",
        f"- CPU: {m['cpu']} (family {d.get('family')} model {d.get('model')}, "
        f"{d.get('mhz')} MHz{', KVM guest' if d.get('hypervisor') else ''}), "
        f"{m['cores']} cores; SIMD: {' '.join(d.get('simd', []))}",
        f"- load average 1/5/15 min: {load0} at start, {load1} at end",
        f"- Python {m['python']}; {libs}",
        f"- theoretical float32 peak: {_num(m.get('theoretical_peak_gflops'))} GFLOP/s "
        f"({m.get('theoretical_peak_how')})",
        "",
        "| stage | p50 ms | p99 ms | min ms | CPU ms/call | per s | n |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for name, s in doc["stages"].items():
        lines.append(
            f"| {name} | {_num(s['p50_ms'])} | {_num(s['p99_ms'])} | {_num(s.get('min_ms'))} "
            f"| {_num(s.get('cpu_ms'))} | {_num(s['per_s'])} | {s['n']} |"
        )
    lines += ["", "| ratio | value | meaning |", "|---|---:|---|"]
    notes = doc.get("ratio_notes", {})
    for name, v in doc["ratios"].items():
        lines.append(f"| {name} | {_num(v)} | {notes.get(name, '')} |")
    if doc.get("problems"):
        lines += ["", "Problems:", ""]
        lines += [f"- {k}: {v}" for k, v in doc["problems"].items()]
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    """``to_markdown.py FILE.json`` (a file holding the suite's JSON line)."""
    if len(argv) != 1:
        print(__doc__, file=sys.stderr)
        return 2
    text = Path(argv[0]).read_text(encoding="utf-8").strip().splitlines()[-1]
    sys.stdout.write(render(json.loads(text)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
