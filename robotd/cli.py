"""The `robotd` command line: one subcommand per module in robotd/commands/.

Subcommands are imported lazily (after python-can's backend registry), so
`robotd echo` never imports OpenCV and a missing optional piece (torch for `train`) is a
clear one-line error, not an import crash.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from robotd import __version__
from robotd.errors import ConfigError, RobotdError

# name -> (module under robotd.commands, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("run", "run the daemon on the real robot (--config FILE)"),
    "sim": ("sim", "run the daemon against the simulated robot (the embedded default)"),
    "dataset": ("dataset", "render a training set in the paper's layout"),
    "record": ("record", "record a real dataset with pose labels from a base-station topic"),
    "train": ("train", "train the localization CNN (extra: train)"),
    "eval": ("eval", "evaluate a CNN model on freshly rendered frames"),
    "markers-eval": ("markers_eval", "evaluate marker positioning on the report's routes"),
    "monitor": ("monitor", "serve the base-station map UI"),
    "echo": ("echo", "print the pose / health stream"),
    "replay": ("replay", "replay a match log through the pipeline (--set: the what-if)"),
    "bench": ("bench", "run the performance suite"),
    "keys": ("keys", "make CURVE keys for the command socket"),
    "config": ("config", "print the effective configuration as TOML"),
}


def _selected_command(argv: Sequence[str]) -> str | None:
    """The subcommand named on the command line (the first non-option word), if any."""
    for word in argv:
        if not word.startswith("-"):
            return word if word in COMMANDS else None
    return None


def build_parser(selected: str | None = None) -> argparse.ArgumentParser:
    """The top-level parser; only the ``selected`` subcommand's module is imported.

    Importing one command's module (and so its dependencies: OpenCV, scipy, zmq) is the
    price of running that command only; `robotd --help` imports none of them.
    """
    parser = argparse.ArgumentParser(prog="robotd", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"robotd {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if name != selected:
            continue
        try:
            module = importlib.import_module(f"robotd.commands.{module_name}")
        except ModuleNotFoundError as err:
            if err.name != f"robotd.commands.{module_name}":
                raise
            p.set_defaults(_missing=name)
            continue
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the process exit status."""
    words = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(_selected_command(words))
    args = parser.parse_args(words)
    if args.command is None:
        parser.print_help()
        return 2
    if getattr(args, "_missing", None):
        print(f"robotd {args._missing}: not built yet in this version", file=sys.stderr)
        return 2
    try:
        return int(args._run(args) or 0)
    except ConfigError as err:
        print(f"robotd {args.command}: configuration error: {err}", file=sys.stderr)
        return 78  # EX_CONFIG: systemd's Restart=on-failure still sees a failure
    except RobotdError as err:
        print(f"robotd {args.command}: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
