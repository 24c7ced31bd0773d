"""`robotd markers-eval`: the report's four routes, rendered, localized, scored.

Prints one table row per route (our figures beside the report's) and, with ``--json``,
one JSON object as the last line with a key per route. See robotd/evaluation/markers.py
for what each number means; docs/MARKERS.md for the method.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
from typing import Any

from robotd.commands.common import (
    add_config_arguments,
    add_json_argument,
    config_from_args,
    print_json_line,
    print_table,
)
from robotd.evaluation.markers import EvalOptions, evaluate_route
from robotd.markers.localizer import MarkerLocalizer, resolve_map_path
from robotd.markers.map import load_marker_map
from robotd.markers.resection import SOLVERS
from robotd.markers.routes import ROUTE_NAMES


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `robotd markers-eval`."""
    add_config_arguments(parser)
    parser.add_argument(
        "--scenario",
        choices=(*ROUTE_NAMES, "all"),
        default="all",
        help="which of the report's routes (default: all four)",
    )
    parser.add_argument("--seed", type=int, default=0, help="rendering and route wobble seed")
    parser.add_argument(
        "--dt",
        type=float,
        default=0.2,
        metavar="S",
        help="seconds between frames along a route (default 0.2: 5 Hz at 0.5 m/s)",
    )
    parser.add_argument("--solver", choices=SOLVERS, help="override markers.solver")
    parser.add_argument(
        "--clutter",
        type=int,
        default=0,
        metavar="N",
        help="N pillars standing in the room (they may hide markers)",
    )
    parser.add_argument(
        "--decoy",
        action="store_true",
        help="hang a copy of one mapped marker's code on another wall",
    )
    parser.add_argument(
        "--survey-sigma-cm",
        type=float,
        default=0.0,
        metavar="CM",
        help="give the localizer marker centres off the truth by N(0, CM) per axis",
    )
    parser.add_argument(
        "--no-tracking",
        action="store_true",
        help="search the whole ring on every frame (no prior from the last fix)",
    )
    add_json_argument(parser)


def run(args: argparse.Namespace) -> int:
    """Evaluate; exit 0 (the figures are the output, not a pass/fail verdict)."""
    if args.dt <= 0:
        raise SystemExit("robotd markers-eval: --dt must be > 0")
    cfg = config_from_args(args)
    m = cfg.markers
    if args.solver or args.no_tracking:
        m = dataclasses.replace(
            m, solver=args.solver or m.solver, tracking=m.tracking and not args.no_tracking
        )
        cfg = dataclasses.replace(cfg, markers=m)
    marker_map = load_marker_map(resolve_map_path(m.map_file))
    if args.survey_sigma_cm < 0:
        raise SystemExit("robotd markers-eval: --survey-sigma-cm must be >= 0")
    opts = EvalOptions(
        dt_s=args.dt,
        seed=args.seed,
        clutter=args.clutter,
        decoy=args.decoy,
        survey_sigma_m=args.survey_sigma_cm / 100.0,
    )
    names = ROUTE_NAMES if args.scenario == "all" else (args.scenario,)
    results: dict[str, Any] = {}
    t0 = time.perf_counter()
    for name in names:
        results[name] = evaluate_route(
            name,
            marker_map,
            lambda mm: MarkerLocalizer.from_config(cfg, mm),
            opts,
            width=m.equirect_width,
            height=m.equirect_height,
        )
        results[name]["seed"] = args.seed
        results[name]["solver"] = m.solver
        results[name]["tracking"] = m.tracking
        results[name]["size"] = [m.equirect_width, m.equirect_height]
        # wall-time rates are shared with whatever else runs: say how busy the machine was
        results[name]["load_avg_1min"] = os.getloadavg()[0]
        results[name]["cpu_count"] = os.cpu_count()
        results[name]["options"] = {
            "dt_s": args.dt,
            "clutter": args.clutter,
            "decoy": args.decoy,
            "survey_sigma_cm": args.survey_sigma_cm,
        }
    rows = []
    for name, r in results.items():
        rep = r["report"]
        rows.append(
            [
                name,
                f"{r['solved']}/{r['frames']}",
                r["pos_rmse_cm"],
                r["report_rmse_cm"],
                rep["rmse_cm"],
                r["pos_max_cm"],
                r["yaw_rmse_deg"],
                rep["yaw_rmse_deg"],
                r["yaw_max_deg"],
                r["solutions_per_s"],
                r["solutions_per_cpu_s"],
                r["cold_solutions_per_s"],
            ]
        )
    print(
        f"markers-eval: {marker_map.name} ({len(marker_map)} markers), "
        f"{m.equirect_width}x{m.equirect_height}, solver {m.solver}, seed {args.seed}, "
        f"tracking {'on' if m.tracking else 'off'}, {time.perf_counter() - t0:.0f} s"
    )
    print_table(
        [
            "route",
            "solved",
            "rmse3d_cm",
            "rmse_cm*",
            "report_cm",
            "max_cm",
            "yaw_deg",
            "report_yaw",
            "yaw_max",
            "sol/s",
            "sol/cpu_s",
            "cold/s",
        ],
        rows,
    )
    load = os.getloadavg()[0]
    print(
        f"load average {load:.1f} on {os.cpu_count()} cores (sol/s is wall time, shared; "
        "sol/cpu_s is per CPU-second of this process)"
    )
    print(
        "rmse_cm* is the report's 'Total RMSE' (per-axis RMS averaged); rmse3d_cm is the "
        "3D error length's RMS. Report: 2.1-3 positions/s."
    )
    for name, r in results.items():
        for line in r["failures"]:
            print(f"  {name}: no fix at {line}")
    if args.json:
        print_json_line(results)
    return 0
