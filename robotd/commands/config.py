"""`robotd config`: print the effective configuration (after file, env and --set) as TOML."""

from __future__ import annotations

import argparse

from robotd.commands.common import add_config_arguments, config_from_args
from robotd.config import dump_toml


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `robotd config`."""
    add_config_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Validate the config and print it; exit 78 with one line naming a bad key."""
    print(dump_toml(config_from_args(args)), end="")
    return 0
