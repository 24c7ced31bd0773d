"""`robotd dataset`: render a training set in the paper's layout (its sections 4.1-4.2).

``robotd dataset --n 2000 --seed 1 --out DIR`` writes DIR/000 ... DIR/107 (one folder per
cell), file names carrying x, y, theta, DIR/labels.csv with the ground truth and
DIR/meta.json. Running it again with the same arguments resumes (existing frames are
skipped); the same (n, seed, config) always gives the same set. See robotd/sim/dataset.py.
"""

from __future__ import annotations

import argparse
import sys

from robotd.commands.common import (
    add_config_arguments,
    add_json_argument,
    config_from_args,
    print_json_line,
    print_table,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `robotd dataset`."""
    add_config_arguments(parser)
    parser.add_argument("--n", type=int, default=2000, help="frames to render (default 2000)")
    parser.add_argument("--seed", type=int, default=1, help="dataset seed (default 1)")
    parser.add_argument("--out", required=True, metavar="DIR", help="dataset directory")
    parser.add_argument(
        "--format", choices=("jpg", "png"), default="jpg", help="image format (default jpg)"
    )
    parser.add_argument("--quality", type=int, default=90, help="JPEG quality 1-100 (default 90)")
    parser.add_argument(
        "--lawnmower-frac",
        type=float,
        default=0.5,
        help="share of frames from the Fig. 13 sweep; the rest from random walks (default 0.5)",
    )
    parser.add_argument(
        "--workers", type=int, default=1, help="render processes (default 1; the CPUs are shared)"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    add_json_argument(parser)


def run(args: argparse.Namespace) -> int:
    """Render (or resume) the dataset; prints a summary table, with --json a JSON line."""
    from robotd.errors import ConfigError
    from robotd.sim.dataset import balance, plan_frames
    from robotd.sim.dataset_io import stats_dict, write_dataset
    from robotd.sim.progress import ProgressBar

    if args.n < 1:
        raise ConfigError(f"--n {args.n}: render at least one frame")
    if not 1 <= args.quality <= 100:
        raise ConfigError(f"--quality {args.quality}: must be within 1..100")
    if args.workers < 1:
        raise ConfigError(f"--workers {args.workers}: must be >= 1")
    cfg = config_from_args(args)
    bar = None if args.no_progress else ProgressBar("robotd dataset", stream=sys.stderr)
    try:
        stats = write_dataset(
            cfg,
            args.out,
            args.n,
            args.seed,
            fmt=args.format,
            quality=args.quality,
            lawnmower_frac=args.lawnmower_frac,
            workers=args.workers,
            progress=bar,
        )
    finally:
        if bar is not None:
            bar.close()
    bal = balance(plan_frames(args.n, args.seed, lawnmower_frac=args.lawnmower_frac))
    summary = {**stats_dict(stats), **bal, "out": str(args.out), "seed": args.seed}
    print_table(
        ["frames", "written", "skipped", "seconds", "frames/s", "MB", "per cell", "per 45° sector"],
        [
            [
                stats.n,
                stats.written,
                stats.skipped,
                round(stats.seconds, 2),
                round(stats.frames_per_s, 1),
                round(stats.bytes_written / 1e6, 1),
                f"{bal['cell_min']}-{bal['cell_max']}",
                f"{bal['sector_min']}-{bal['sector_max']}",
            ]
        ],
    )
    if args.json:
        print_json_line(summary)
    return 0
