"""Arguments and output helpers shared by the subcommands."""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

from robotd.config import Config, load_config
from robotd.errors import ConfigError


def add_config_arguments(parser: argparse.ArgumentParser) -> None:
    """``--config FILE`` and repeatable ``--set section.key=value``."""
    parser.add_argument("--config", metavar="FILE", help="TOML config (default: simulated robot)")
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override one config key (highest precedence); repeatable",
    )


def add_log_argument(parser: argparse.ArgumentParser) -> None:
    """``--log DIR``: record the match into MCAP files in DIR (``log.dir``)."""
    parser.add_argument(
        "--log", metavar="DIR", help="write the match log (MCAP files) into DIR (log.dir)"
    )


def config_from_args(args: argparse.Namespace) -> Config:
    """Load the config the way every command does: defaults < file < env < --set
    (``--log DIR`` is ``--set log.dir=DIR``)."""
    overrides = list(getattr(args, "overrides", []))
    if getattr(args, "log", None):
        overrides.append(f"log.dir={args.log}")
    return load_config(getattr(args, "config", None), overrides=overrides)


def add_json_argument(parser: argparse.ArgumentParser) -> None:
    """``--json``: print one JSON object as the last line."""
    parser.add_argument("--json", action="store_true", help="end with one JSON object")


def _jsonable(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if hasattr(value, "item"):  # numpy scalar
        return _jsonable(value.item())
    return value


def print_json_line(obj: Mapping[str, Any]) -> None:
    """One JSON object on one line (NaN/inf become null so any parser reads it)."""
    print(json.dumps(_jsonable(obj), separators=(",", ":"), sort_keys=True), flush=True)


def print_table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
    """A plain aligned text table for humans."""

    def fmt(v: Any) -> str:
        if isinstance(v, float):
            return f"{v:.4g}"
        return "-" if v is None else str(v)

    cells = [[fmt(h) for h in headers]] + [[fmt(v) for v in row] for row in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    for n, row in enumerate(cells):
        print("  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)).rstrip())
        if n == 0:
            print("  ".join("-" * w for w in widths))


def check_contact_p(value: float) -> float:
    """``--contact-p`` of `robotd train` / `robotd eval`: a fraction of scenes, else ConfigError."""
    if not 0.0 <= value <= 1.0:
        raise ConfigError(f"--contact-p {value}: a fraction of scenes, 0..1")
    return value
