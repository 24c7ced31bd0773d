"""Who may command the robot: loopback by default, ZeroMQ CURVE for anything else.

The rule (docs/SECURITY.md):

- the command socket binds to loopback (``tcp://127.0.0.1:5557``) unless the config
  says otherwise; on loopback only processes on the robot itself can command it;
- binding it anywhere a network can reach (``tcp://*:…``, ``tcp://0.0.0.0:…``, an
  interface name, a LAN address) REQUIRES CURVE keys: ``[net] cmd_curve_key`` (the
  daemon's secret certificate) and ``[net] cmd_curve_clients`` (a directory of the
  public certificates of the clients allowed to command it), both made by ``robotd keys``.
  Without them the daemon refuses to start with a one-line ConfigError (exit 78);
- with CURVE every connection is encrypted and authenticated; a client whose public key
  is not in the directory is refused during the handshake (the ZAP handler,
  :class:`zmq.auth.asyncio.AsyncioAuthenticator`, running on the daemon's loop), so its
  requests never reach the command parser;
- the pose PUB may stay open: it is read-only (it never reads what subscribers send).

:class:`CommandSecurity` is what :class:`robotd.net.commands.CommandServer` applies to its
socket: :meth:`~CommandSecurity.prepare` before ``bind`` (the policy check, CURVE options,
the authenticator), :meth:`~CommandSecurity.check_bound` after it (the resolved address
must obey the same rule: a host name that resolves to a LAN address is a LAN bind).
:class:`ClientCurve` is the client side (``robotd.net.commands.request(curve=...)``).

Key files are pyzmq's certificate format (``zmq.auth.create_certificates``): ``NAME.key``
holds the public key, ``NAME.key_secret`` both keys. Client keys are read once at start:
restart the daemon after adding or removing one.
"""

from __future__ import annotations

import contextlib
import ipaddress
import logging
import os
import stat
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Final

import zmq

from robotd.errors import ConfigError

if TYPE_CHECKING:
    from zmq.auth.asyncio import AsyncioAuthenticator

    from robotd.config.schema import NetSection

log = logging.getLogger(__name__)

# ZAP domain of the command socket: the authenticator answers for this domain only.
ZAP_DOMAIN: Final = "robotd-cmd"
ZAP_ENDPOINT: Final = "inproc://zeromq.zap.01"  # fixed by the ZAP spec (RFC 27)
PUBLIC_SUFFIX: Final = ".key"
SECRET_SUFFIX: Final = ".key_secret"
# Transports that never leave the machine: a Unix socket file (its mode guards it) and
# in-process pipes.
LOCAL_TRANSPORTS: Final = ("ipc", "inproc")
LOOPBACK_NAMES: Final = ("localhost", "lo")  # a host name and Linux's loopback interface
HOW_TO: Final = (
    "make keys with `robotd keys --dir DIR --client NAME` and set [net] cmd_curve_key = "
    '"DIR/server.key_secret" and cmd_curve_clients = "DIR/clients", '
    'or bind cmd_endpoint to loopback ("tcp://127.0.0.1:5557")'
)
CLIENT_HOW_TO: Final = (
    "`robotd keys --dir DIR --client NAME` on the robot makes both: DIR/server.key is the "
    "robot's public key, DIR/NAME.key_secret this client's key pair (copy them here)"
)
Z85_KEY_CHARS: Final = 40  # a 32-byte CURVE key in Z85 text (RFC 32)


def endpoint_is_local(endpoint: str) -> bool:
    """Whether a ZeroMQ bind endpoint can only be reached from this machine.

    True for ``ipc://`` and ``inproc://`` and for ``tcp://`` on a loopback address
    (127.0.0.0/8, ::1), ``localhost`` or the ``lo`` interface. Everything else is
    reachable from a network: ``*``, ``0.0.0.0``, ``::``, other addresses, interface and
    host names, and every other transport (pgm, udp, ws, ...).
    """
    scheme, sep, rest = endpoint.partition("://")
    if not sep:
        return False
    if scheme in LOCAL_TRANSPORTS:
        return True
    if scheme != "tcp":
        return False
    host = rest.rpartition(":")[0] if ":" in rest else rest
    if ";" in host:  # "source;destination" is connect syntax; a bind takes the last part
        host = host.rpartition(";")[2]
    host = host.strip("[]")
    if host.lower() in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # "*", an interface or host name: assume the network can reach it


def _is_world_readable(path: Path) -> bool:
    return bool(path.stat().st_mode & stat.S_IROTH)


def _load_certificate(
    path: Path, *, secret: bool, what: str, how_to: str = HOW_TO
) -> tuple[bytes, bytes | None]:
    """(public, secret) keys of a pyzmq certificate file; ConfigError naming ``what``.

    ``how_to`` ends the message for a missing file (where the keys come from).
    """
    from zmq.auth import load_certificate

    if not path.is_file():
        raise ConfigError(f"{what} = {str(path)!r}: no such file; {how_to}")
    try:
        public, secret_key = load_certificate(path)
    except (OSError, ValueError) as err:
        raise ConfigError(f"{what} = {str(path)!r}: not a CURVE certificate ({err})") from err
    # libzmq would only refuse a malformed key at setsockopt, as a bare "Invalid argument".
    for key in (public, secret_key):
        if key is not None and not _is_z85_key(key):
            raise ConfigError(
                f"{what} = {str(path)!r}: not a CURVE certificate (a key must be "
                f"{Z85_KEY_CHARS} Z85 characters); make it again with `robotd keys`"
            )
    if secret and secret_key is None:
        raise ConfigError(
            f"{what} = {str(path)!r} holds no secret key: point it at the "
            f"{SECRET_SUFFIX} file `robotd keys` made, not the public {PUBLIC_SUFFIX}"
        )
    return public, secret_key


def _is_z85_key(key: bytes) -> bool:
    from zmq.utils import z85

    if len(key) != Z85_KEY_CHARS:
        return False
    try:
        z85.decode(key)
    except (ValueError, KeyError, struct.error):  # bad length, bad character, out of range
        return False
    return True


def load_client_keys(directory: Path) -> dict[bytes, str]:
    """The authorised clients: z85 public key -> certificate file name.

    Reads every ``*.key`` file of ``directory``. Raises ConfigError when the directory is
    missing, unreadable, holds a file that is not a certificate, or holds no key at all
    (a CURVE socket nobody may use is a configuration mistake, not a policy).
    """
    what = "[net] cmd_curve_clients"
    if not directory.is_dir():
        raise ConfigError(f"{what} = {str(directory)!r}: no such directory; {HOW_TO}")
    keys: dict[bytes, str] = {}
    try:
        files = sorted(directory.glob("*" + PUBLIC_SUFFIX))
    except OSError as err:
        raise ConfigError(f"{what} = {str(directory)!r}: cannot list it ({err})") from err
    for path in files:
        public, _ = _load_certificate(path, secret=False, what=f"{what} file")
        keys[public] = path.name
    if not keys:
        raise ConfigError(
            f"{what} = {str(directory)!r} holds no client public key (*{PUBLIC_SUFFIX}): "
            "nobody could command the robot; add one with `robotd keys --client NAME`"
        )
    return keys


@dataclass
class _ClientKeyCheck:
    """ZAP credentials provider: is this client's public key authorised? Counts answers."""

    keys: dict[bytes, str]
    allowed: int = 0
    refused: int = 0
    refused_keys: list[bytes] = field(default_factory=list)

    def callback(self, domain: str, key: bytes) -> bool:
        name = self.keys.get(key)
        if name is None:
            self.refused += 1
            if len(self.refused_keys) < 16:  # a flood of strangers must not grow memory
                self.refused_keys.append(key)
            log.warning(
                "command socket: refused a client with an unknown CURVE key",
                extra={"fields": {"key": key.decode("ascii", "replace")}},
            )
            return False
        self.allowed += 1
        log.info("command socket: client %s authenticated", name)
        return True


class CommandSecurity:
    """The command socket's access policy: loopback only, or CURVE with authorised clients.

    ``secret_file``: the daemon's secret certificate; ``clients_dir``: the authorised
    clients' public certificates. Both None: loopback only. Use :meth:`from_config`.
    Raises ConfigError (one line, what to do) for keys that are missing or malformed.
    """

    def __init__(self, secret_file: Path | None = None, clients_dir: Path | None = None) -> None:
        if (secret_file is None) != (clients_dir is None):
            raise ConfigError(
                "[net] cmd_curve_key and cmd_curve_clients go together: set both or neither"
            )
        self.secret_file = secret_file
        self.clients_dir = clients_dir
        self.server_public: bytes | None = None
        self._server_secret: bytes | None = None
        self.check: _ClientKeyCheck | None = None
        self._auth: AsyncioAuthenticator | None = None
        if secret_file is not None and clients_dir is not None:
            what = "[net] cmd_curve_key"
            self.server_public, self._server_secret = _load_certificate(
                secret_file, secret=True, what=what
            )
            if _is_world_readable(secret_file):
                raise ConfigError(
                    f"{what} = {str(secret_file)!r} is readable by every user: anyone could "
                    f"impersonate the robot; run `chmod 600 {secret_file}` (or 640 with group robotd)"
                )
            self.check = _ClientKeyCheck(load_client_keys(clients_dir))

    @classmethod
    def from_config(cls, net: NetSection) -> CommandSecurity:
        """The policy ``[net]`` asks for (paths relative to the working directory)."""
        key = getattr(net, "cmd_curve_key", "")
        clients = getattr(net, "cmd_curve_clients", "")
        return cls(Path(key).expanduser() if key else None,
                   Path(clients).expanduser() if clients else None)  # fmt: skip

    @property
    def curve(self) -> bool:
        """Whether CURVE authentication is on."""
        return self.check is not None

    @property
    def mode(self) -> str:
        """``curve`` or ``loopback-only`` (for logs and health)."""
        return "curve" if self.curve else "loopback-only"

    def prepare(self, sock: zmq.Socket, endpoint: str) -> None:
        """Check ``endpoint`` against the policy and set ``sock`` up; call before ``bind``.

        Raises ConfigError when ``endpoint`` is reachable from a network and CURVE is
        off. With CURVE: makes ``sock`` a CURVE server with the daemon's keys and starts
        the ZAP authenticator on ``sock``'s context (needs a running asyncio loop).
        """
        if not self.curve and not endpoint_is_local(endpoint):
            raise ConfigError(
                f"[net] cmd_endpoint = {endpoint!r} is reachable from the network and "
                f"anyone there could drive the robot: CURVE keys are required; {HOW_TO}"
            )
        if not self.curve:
            return
        from zmq.auth.asyncio import AsyncioAuthenticator

        assert self.check is not None and self._server_secret is not None
        if self._auth is None:
            auth = AsyncioAuthenticator(sock.context)
            try:
                auth.start()  # binds inproc://zeromq.zap.01: one authenticator per context
            except zmq.ZMQError as err:
                raise ConfigError(
                    f"cannot start the CURVE authenticator ({err}): another ZAP handler "
                    "already runs on this ZeroMQ context"
                ) from err
            auth.configure_curve_callback(ZAP_DOMAIN, credentials_provider=self.check)
            self._auth = auth
        sock.setsockopt(zmq.CURVE_SERVER, 1)
        sock.setsockopt(zmq.CURVE_SECRETKEY, self._server_secret)
        sock.setsockopt(zmq.CURVE_PUBLICKEY, self.server_public or b"")
        sock.setsockopt(zmq.ZAP_DOMAIN, ZAP_DOMAIN.encode("ascii"))

    def check_bound(self, bound_endpoint: str) -> None:
        """After ``bind``: the resolved address must obey the rule too (ConfigError if not)."""
        if not self.curve and not endpoint_is_local(bound_endpoint):
            raise ConfigError(
                f"[net] cmd_endpoint resolved to {bound_endpoint!r}, which the network can "
                f"reach: CURVE keys are required; {HOW_TO}"
            )

    @property
    def refused(self) -> int:
        """Clients refused for an unknown key since start."""
        return self.check.refused if self.check is not None else 0

    def close(self) -> None:
        """Stop the authenticator (idempotent)."""
        if self._auth is not None:
            auth, self._auth = self._auth, None
            # Unbind first: a closed socket frees its inproc name only when libzmq's
            # reaper gets to it, and a new server on this context would find it taken.
            with contextlib.suppress(zmq.ZMQError):
                auth.zap_socket.unbind(ZAP_ENDPOINT)
            auth.stop()


@dataclass(frozen=True)
class ClientCurve:
    """The client side of CURVE: the robot's public key and this client's key pair.

    ``server_public_file``: the robot's ``server.key``; ``client_secret_file``: this
    client's ``NAME.key_secret`` (its public key must be in the robot's clients dir).
    """

    server_public: bytes
    client_public: bytes
    client_secret: bytes

    @classmethod
    def from_files(
        cls,
        server_public_file: str | os.PathLike[str],
        client_secret_file: str | os.PathLike[str],
        *,
        server_what: str = "server public key",
        client_what: str = "client secret key",
    ) -> ClientCurve:
        """Load both files; ConfigError naming the file that is wrong.

        ``server_what`` / ``client_what`` name the files in errors (e.g. a CLI option).
        """
        server_public, _ = _load_certificate(
            Path(server_public_file), secret=False, what=server_what, how_to=CLIENT_HOW_TO
        )
        public, secret = _load_certificate(
            Path(client_secret_file), secret=True, what=client_what, how_to=CLIENT_HOW_TO
        )
        assert secret is not None
        return cls(server_public, public, secret)

    def apply(self, sock: zmq.Socket) -> None:
        """Make ``sock`` a CURVE client of the robot; call before ``connect``."""
        sock.setsockopt(zmq.CURVE_SERVERKEY, self.server_public)
        sock.setsockopt(zmq.CURVE_PUBLICKEY, self.client_public)
        sock.setsockopt(zmq.CURVE_SECRETKEY, self.client_secret)
