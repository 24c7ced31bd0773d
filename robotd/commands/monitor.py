"""`robotd monitor`: serve the base-station map UI for one or more robots.

    robotd monitor --connect tcp://robot1.local:5556 [--connect tcp://robot2.local:5556]

Each ``--connect`` is a robot's pose stream (its PUB). Its command socket is the n-th
``--command`` if given, else the same host at port + 1 (the defaults 5556 -> 5557).

A robot whose command socket uses CURVE (``[net] cmd_curve_key``, docs/SECURITY.md) is
commanded with this monitor's key pair, ``--curve-client-key NAME.key_secret`` (made on
the robot by ``robotd keys --client NAME``), and the n-th ``--curve-server-key`` (that
robot's ``server.key``; an empty value: the n-th robot without CURVE). The pose stream
needs no keys: the PUB is read-only.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import signal
import sys

from robotd.client.commands import COMMAND_TIMEOUT_S
from robotd.client.messages import check_connect_endpoint, derive_command_endpoint
from robotd.commands.common import add_config_arguments, config_from_args
from robotd.errors import ConfigError
from robotd.monitor.links import STATUS_POLL_PERIOD_S
from robotd.monitor.maps import MAP_PRESETS, ROOM_PRESET, marker_room_map
from robotd.monitor.server import MonitorServer
from robotd.net.security import ClientCurve

DEFAULT_PORT = 8080


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `robotd monitor`."""
    parser.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="tcp://HOST:PORT",
        help="a robot's pose stream (repeat for more robots; default tcp://127.0.0.1:5556)",
    )
    parser.add_argument(
        "--command",
        # not dest "command": cli.py keeps the subcommand's name there (error prefixes)
        dest="command_endpoints",
        action="append",
        default=[],
        metavar="tcp://HOST:PORT",
        help="the n-th robot's command socket (default: its --connect host, port + 1)",
    )
    parser.add_argument(
        "--host", default="127.0.0.1", help="address the page is served on (default 127.0.0.1)"
    )
    parser.add_argument(
        "--port",
        type=int,
        default=DEFAULT_PORT,
        help=f"port the page is served on (default {DEFAULT_PORT}; 0 picks a free one)",
    )
    parser.add_argument(
        "--map",
        choices=MAP_PRESETS,
        default=None,
        help="what to draw: a field preset, or the marker room of markers.map_file "
        "(default: the report's 10 x 10 m room); default: the config's field.preset",
    )
    parser.add_argument(
        "--command-timeout",
        type=float,
        default=COMMAND_TIMEOUT_S,
        metavar="S",
        help=f"seconds to wait for a robot's reply (default {COMMAND_TIMEOUT_S:g})",
    )
    parser.add_argument(
        "--status-period",
        type=float,
        default=STATUS_POLL_PERIOD_S,
        metavar="S",
        help=f"ask each robot for its status this often (default {STATUS_POLL_PERIOD_S:g} s)",
    )
    parser.add_argument(
        "--curve-client-key",
        metavar="FILE",
        help="this monitor's CURVE key pair (NAME.key_secret from `robotd keys --client NAME`)",
    )
    parser.add_argument(
        "--curve-server-key",
        action="append",
        default=[],
        metavar="FILE",
        help="the n-th robot's CURVE public key (its server.key; '' = that robot without CURVE)",
    )
    add_config_arguments(parser)


def curves_from_args(
    client_key: str | None, server_keys: list[str], n_robots: int
) -> list[ClientCurve | None]:
    """The CURVE keys of each robot's command socket (None: plain), in --connect order.

    Raises ConfigError (one line, what to do) when the options do not go together or a
    key file is missing or is not a key of the right kind.
    """
    if len(server_keys) > n_robots:
        raise ConfigError(
            f"{len(server_keys)} --curve-server-key for {n_robots} --connect; give at most "
            "one per robot, in the same order"
        )
    if client_key is None:
        if any(server_keys):
            raise ConfigError("--curve-server-key needs --curve-client-key (this monitor's keys)")
        return []
    if not any(server_keys):
        raise ConfigError(
            "--curve-client-key needs the robot's public key: --curve-server-key FILE "
            "(its server.key from `robotd keys`)"
        )
    return [
        ClientCurve.from_files(
            key,
            client_key,
            server_what="--curve-server-key",
            client_what="--curve-client-key",
        )
        if key
        else None
        for key in server_keys
    ]


def robots_from_args(connect: list[str], command: list[str]) -> list[tuple[str, str]]:
    """Pair each pose endpoint with its command endpoint; ConfigError for bad or extra ones."""
    pubs = connect or ["tcp://127.0.0.1:5556"]
    if len(command) > len(pubs):
        raise ConfigError(
            f"{len(command)} --command for {len(pubs)} --connect; give at most one "
            f"--command per robot, in the same order"
        )
    if len(set(pubs)) != len(pubs):
        raise ConfigError(f"--connect lists a robot twice: {pubs}")
    robots = []
    for i, pub in enumerate(pubs):
        check_connect_endpoint(pub)
        cmd = command[i] if i < len(command) else derive_command_endpoint(pub)
        check_connect_endpoint(cmd)
        robots.append((pub, cmd))
    return robots


async def _serve(server: MonitorServer) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError):
            loop.add_signal_handler(sig, stop.set)
    async with server:
        print(f"robotd monitor: serving {server.url} (Ctrl-C to stop)", flush=True)
        for link in server.links.values():
            curve = " (CURVE)" if link.curve is not None else ""
            print(
                f"  robot {link.link_id}: pose {link.pub_endpoint}, "
                f"commands {link.cmd_endpoint}{curve}"
            )
        if server.host not in ("127.0.0.1", "localhost", "::1"):
            print(
                "  warning: the page is reachable from the network and can drive the robots",
                file=sys.stderr,
            )
        await stop.wait()


def run(args: argparse.Namespace) -> int:
    """Serve until SIGINT/SIGTERM; exit 78 for a bad endpoint, 1 when the port is taken."""
    cfg = config_from_args(args)
    logging.basicConfig(
        level=cfg.log.level, format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    robots = robots_from_args(args.connect, args.command_endpoints)
    curves = curves_from_args(args.curve_client_key, args.curve_server_key, len(robots))
    preset = args.map or cfg.field.preset
    if not 0 <= args.port < 65536:
        raise ConfigError(f"--port {args.port} is outside 0..65535")
    for flag, value in (
        ("--command-timeout", args.command_timeout),
        ("--status-period", args.status_period),
    ):
        if not 0.01 <= value <= 600.0:
            raise ConfigError(f"{flag} {value:g} s is outside 0.01..600 s")
    # the room view shows the installer's markers (markers.map_file; "" = the report's room)
    map_data = marker_room_map(cfg.markers.map_file) if preset == ROOM_PRESET else None
    server = MonitorServer(
        robots,
        map_preset=preset,
        map_data=map_data,
        host=args.host,
        port=args.port,
        command_timeout_s=args.command_timeout,
        status_poll_s=args.status_period,
        curves=curves,
    )
    asyncio.run(_serve(server))
    return 0
