"""`robotd replay FILE.mcap [FILE ...]`: a match log made again through the pipeline.

The logged pipeline calls are replayed on a simulated clock with the logged config
(``--config`` and ``--set`` on top), as fast as the CPU allows; nothing is written into
the log. Prints how far the replayed estimates are from the logged ones and, when the log
holds the ``truth`` channel, the error against it; with ``--json`` one JSON object as the
last line (the truth keys null without truth). See robotd/evaluation/replay.py.
"""

from __future__ import annotations

import argparse

from robotd.commands.common import add_json_argument, print_json_line, print_table
from robotd.evaluation.replay import read_match, replay


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `robotd replay`."""
    parser.add_argument(
        "files", nargs="+", metavar="FILE.mcap", help="one run's log files, in order"
    )
    parser.add_argument("--config", metavar="FILE", help="TOML on top of the logged config")
    parser.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
        help="override one setting of the logged config (repeatable): the what-if",
    )  # fmt: skip
    add_json_argument(parser)


def run(args: argparse.Namespace) -> int:
    """Replay and print the figures."""
    result = replay(read_match(args.files), config_path=args.config, overrides=args.overrides)
    print_table(
        ["calls", "poses", "vs logged max m", "vs logged max deg", "truth rmse m",
         "truth max m", "truth heading deg", "live truth rmse m", "wall s"],
        [[result.calls, result.poses, result.replayed_vs_logged_max_m,
          result.replayed_vs_logged_max_deg, result.truth_rmse_m, result.truth_max_m,
          result.truth_heading_rmse_deg, result.live_truth_rmse_m, result.wall_s]],
    )  # fmt: skip
    if args.json:
        print_json_line(result.as_json())
    return 0
