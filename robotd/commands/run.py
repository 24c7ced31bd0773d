"""`robotd run --config FILE`: the daemon on the real robot (what systemd starts).

Refuses to start, with one line naming the problem and exit status 78 (EX_CONFIG, which
the unit's RestartPreventExitStatus= keeps systemd from retrying), when the config
cannot work on hardware: simulated backends, ``[vision] method = "cnn"`` / ``"both"`` with
a model that is missing or does not match the config, or ``"markers"`` / ``"both"`` without
a valid marker map (``[markers] map_file``, docs/MARKERS.md). Runtime faults (a camera unplugged, the MCU
resetting) never end the daemon; they show on the ``health`` topic.
"""

from __future__ import annotations

import argparse
import asyncio

from robotd.commands.common import add_config_arguments, add_log_argument, config_from_args
from robotd.config import Config
from robotd.errors import ConfigError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `robotd run`."""
    add_config_arguments(parser)
    add_log_argument(parser)
    parser.add_argument(
        "--duration", type=float, default=None, metavar="S", help="stop after S seconds"
    )


def check_hardware_config(cfg: Config) -> None:
    """Raise ConfigError (one line) if ``cfg`` cannot run the real robot."""
    method = cfg.vision.method
    sims = [
        f"[{name}] backend = 'sim'"
        for name, section in (("mcu", cfg.mcu), ("camera", cfg.camera), ("imu", cfg.imu))
        if section.backend == "sim"
    ]
    if method in ("markers", "both") and cfg.markers.camera_backend == "sim":
        sims.append("[markers] camera_backend = 'sim'")
    if sims:
        raise ConfigError(
            f"robotd run drives hardware but {', '.join(sims)}; pass --config FILE "
            "(systemd/robotd.toml is the example) or use `robotd sim`"
        )
    if method in ("cnn", "both"):
        from robotd.daemon.vision import model_problem

        problem = model_problem(cfg)
        if problem is not None:
            raise ConfigError(f"[vision] method = {method!r} but {problem}")
    if method in ("markers", "both"):
        from robotd.daemon.markers_source import map_problem

        problem = map_problem(cfg)
        if problem is not None:
            raise ConfigError(f"[vision] method = {method!r} but {problem}")


def run(args: argparse.Namespace) -> int:
    """Validate, then serve until SIGTERM / SIGINT (or ``--duration``)."""
    cfg = config_from_args(args)
    check_hardware_config(cfg)
    from robotd.daemon import Daemon
    from robotd.daemon.logs import setup_logging

    setup_logging(cfg.log.level)
    daemon = Daemon(cfg)
    asyncio.run(daemon.run(duration_s=args.duration))
    return 0
