"""`robotd keys`: make the CURVE key pairs that let the command socket leave loopback.

Layout under ``--dir`` (default ``./robotd-keys``; on the robot ``/etc/robotd/curve``)::

    server.key            the robot's public key: give it to every client
    server.key_secret     the robot's secret key: [net] cmd_curve_key (mode 0600)
    clients/NAME.key      public keys of the clients allowed to command: [net] cmd_curve_clients
    NAME.key_secret       a client's secret key (mode 0600): move it to that client, then
    NAME.key              delete it here; its public half is the copy under clients/

Keys are made by pyzmq (``zmq.auth.create_certificates``). The server pair is made once
and reused (a new one would lock every client out); ``--force`` replaces it. A client
that exists already is an error unless ``--force``. Prints what to put in the config;
with ``--json``, one JSON object last. To withdraw a client, delete its file under
``clients/`` and restart the daemon.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
from pathlib import Path
from typing import Any, Final

from robotd.commands.common import add_json_argument, print_json_line, print_table
from robotd.errors import ConfigError

SERVER_NAME: Final = "server"
CLIENTS_DIR: Final = "clients"
SECRET_MODE: Final = 0o600
DIR_MODE: Final = 0o750  # the daemon's group may read the clients dir; nobody else
NAME_RE: Final = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `robotd keys`."""
    parser.add_argument("--dir", default="robotd-keys", metavar="DIR",
                        help="where the keys go (default ./robotd-keys)")  # fmt: skip
    parser.add_argument("--client", action="append", default=[], metavar="NAME",
                        help="make and authorise a client key pair (repeatable)")  # fmt: skip
    parser.add_argument("--force", action="store_true",
                        help="replace an existing server or client key pair")  # fmt: skip
    add_json_argument(parser)


def _check_name(name: str) -> None:
    if name == SERVER_NAME or not NAME_RE.match(name):
        raise ConfigError(
            f"--client {name!r}: use letters, digits, '.', '_' or '-' (max 64), not {SERVER_NAME!r}"
        )


def _make_pair(directory: Path, name: str) -> tuple[Path, Path]:
    """Create ``name.key`` and ``name.key_secret`` in ``directory``; the secret 0600."""
    from zmq.auth import create_certificates

    # umask first, chmod after: the secret is never readable by others, not even briefly.
    old = os.umask(0o077)
    try:
        public, secret = create_certificates(directory, name)
    finally:
        os.umask(old)
    os.chmod(secret, SECRET_MODE)
    os.chmod(public, 0o644)
    return Path(public), Path(secret)


def make_keys(directory: Path, clients: list[str], *, force: bool = False) -> dict[str, Any]:
    """Make (or reuse) the server pair and the named client pairs; return what was done.

    Raises ConfigError for a bad client name or an existing client without ``force``.
    """
    for name in clients:
        _check_name(name)
    directory.mkdir(parents=True, exist_ok=True)
    clients_dir = directory / CLIENTS_DIR
    clients_dir.mkdir(exist_ok=True)
    os.chmod(clients_dir, DIR_MODE)
    server_public = directory / f"{SERVER_NAME}.key"
    server_secret = directory / f"{SERVER_NAME}.key_secret"
    server_made = force or not (server_public.is_file() and server_secret.is_file())
    if server_made:
        _make_pair(directory, SERVER_NAME)
    made = []
    for name in clients:
        authorised = clients_dir / f"{name}.key"
        if authorised.exists() and not force:
            raise ConfigError(
                f"client {name!r} already has a key ({authorised}); pass --force to replace it"
            )
        public, secret = _make_pair(directory, name)
        shutil.copyfile(public, authorised)
        os.chmod(authorised, 0o644)
        made.append({"name": name, "public": str(public), "secret": str(secret)})
    return {
        "dir": str(directory),
        "server_public": str(server_public),
        "server_secret": str(server_secret),
        "server_made": server_made,
        "clients_dir": str(clients_dir),
        "clients": made,
        "authorised": sorted(p.stem for p in clients_dir.glob("*.key")),
    }


def run(args: argparse.Namespace) -> int:
    """Make the keys and say where they are and what to configure; returns 0."""
    out = make_keys(Path(args.dir).expanduser(), list(args.client), force=args.force)
    rows: list[list[Any]] = [
        ["server public (give to clients)", out["server_public"]],
        ["server secret ([net] cmd_curve_key)", out["server_secret"]],
        ["authorised clients ([net] cmd_curve_clients)", out["clients_dir"]],
    ]
    rows += [
        [f"client {c['name']} secret (move to that client)", c["secret"]] for c in out["clients"]
    ]
    print_table(["key", "file"], rows)
    print(
        '\nrobotd.toml:\n  [net]\n  cmd_endpoint = "tcp://*:5557"\n'
        f'  cmd_curve_key = "{Path(out["server_secret"]).resolve()}"\n'
        f'  cmd_curve_clients = "{Path(out["clients_dir"]).resolve()}"'
    )
    if not out["authorised"]:
        print("no client is authorised yet: add one with --client NAME")
    if args.json:
        print_json_line(out)
    return 0
