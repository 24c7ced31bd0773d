"""`robotd sim`: the daemon against the simulated robot, in real time (the embedded default).

The same :class:`robotd.daemon.Daemon` as `robotd run`, with the hardware replaced by
:class:`robotd.daemon.simrobot.SimRobot` (simulated MCU on a pty, fake MPU6050, rendered
omni camera). Poses flow on ``[net] pub_endpoint`` (watch them with `robotd echo`) and
commands are served on ``[net] cmd_endpoint``. With ``--duration`` it stops by itself and
prints what it published (with ``--json``, one JSON object last).

``--report`` instead runs the fast simulated-match evaluation
(:func:`robotd.evaluation.match.run_match`, as fast as the CPU allows, no sockets) and prints
its table; ``--plot FILE`` saves its picture.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import sys
from typing import Any

from robotd.commands.common import (
    add_config_arguments,
    add_json_argument,
    add_log_argument,
    config_from_args,
    print_json_line,
    print_table,
)
from robotd.config import Config


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `robotd sim`."""
    add_config_arguments(parser)
    add_log_argument(parser)
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="stop after S seconds (default: run until Ctrl-C)")  # fmt: skip
    parser.add_argument("--seed", type=int, default=None, help="world seed (default [sim] seed)")
    parser.add_argument("--report", action="store_true",
                        help="run the fast simulated-match evaluation instead")  # fmt: skip
    parser.add_argument("--plot", metavar="FILE", help="with --report: save the plot here")
    add_json_argument(parser)


def simulated(cfg: Config, seed: int | None) -> Config:
    """``cfg`` with every hardware backend replaced by the simulated robot's."""
    imu = cfg.imu.backend if cfg.imu.backend in ("sim", "mcu") else "sim"
    return dataclasses.replace(
        cfg,
        mcu=dataclasses.replace(cfg.mcu, backend="sim"),
        camera=dataclasses.replace(cfg.camera, backend="sim"),
        imu=dataclasses.replace(cfg.imu, backend=imu),
        sim=dataclasses.replace(cfg.sim, seed=cfg.sim.seed if seed is None else seed),
    )


def _report(cfg: Config, args: argparse.Namespace) -> int:
    from robotd.evaluation.match import run_match

    duration = 60.0 if args.duration is None else args.duration
    result: dict[str, Any] = run_match(cfg, duration, cfg.sim.seed, plot=args.plot)
    rows = [[k, v] for k, v in result.items() if isinstance(v, int | float | str | None)]
    print_table(["metric", "value"], rows)
    if args.json:
        print_json_line(result)
    return 0


def run(args: argparse.Namespace) -> int:
    """Run the simulated robot (or the report); returns 0."""
    cfg = simulated(config_from_args(args), args.seed)
    if args.report:
        return _report(cfg, args)
    from robotd.daemon import Daemon
    from robotd.daemon.logs import setup_logging
    from robotd.daemon.simproc import SimRobotProcess

    setup_logging(cfg.log.level, stream=sys.stderr if args.json else None)
    # The simulator runs in a child process, as the robot's devices are outside the NUC's
    # daemon: rendering must not compete with the event loop for the GIL.
    daemon = Daemon(cfg, sim=SimRobotProcess(cfg))
    print(
        f"robotd sim: simulated robot (seed {cfg.sim.seed}); poses on {cfg.net.pub_endpoint}, "
        f"commands on {cfg.net.cmd_endpoint}; watch with `robotd echo`",
        file=sys.stderr,
        flush=True,
    )
    asyncio.run(daemon.run(duration_s=args.duration))
    summary = daemon.summary()
    print_table(["what", "value"], [[k, v] for k, v in summary.items() if not isinstance(v, dict)])
    if args.json:
        print_json_line(summary)
    return 0
