"""`robotd config`: print the effective configuration (after file, env and --set) as TOML,
or with ``--reference`` the reference of every setting (docs/SETTINGS.md)."""

from __future__ import annotations

import argparse

from robotd.commands.common import add_config_arguments, config_from_args
from robotd.config import dump_toml
from robotd.config.reference import reference_markdown


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `robotd config`."""
    add_config_arguments(parser)
    parser.add_argument(
        "--reference",
        action="store_true",
        help="print the reference of every setting (Markdown: docs/SETTINGS.md) instead",
    )


def run(args: argparse.Namespace) -> int:
    """Validate the config and print it; exit 78 with one line naming a bad key."""
    if args.reference:
        print(reference_markdown(), end="")
        return 0
    print(dump_toml(config_from_args(args)), end="")
    return 0
