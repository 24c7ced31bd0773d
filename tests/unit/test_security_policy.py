"""The command socket's access rule: loopback unless CURVE keys are configured (security.py)."""

from __future__ import annotations

import os
import socket
import stat
from pathlib import Path

import pytest
import zmq
import zmq.asyncio

from robotd.commands.keys import make_keys
from robotd.config import load_config
from robotd.errors import ConfigError
from robotd.net.commands import CommandServer
from robotd.net.security import CommandSecurity, endpoint_is_local, load_client_keys


@pytest.mark.parametrize(
    ("endpoint", "local"),
    [
        ("tcp://127.0.0.1:5557", True),
        ("tcp://127.3.2.1:5557", True),
        ("tcp://localhost:5557", True),
        ("tcp://lo:5557", True),
        ("tcp://[::1]:5557", True),
        ("tcp://127.0.0.1:*", True),
        ("ipc:///run/robotd/cmd.sock", True),
        ("inproc://cmd", True),
        ("tcp://*:5557", False),
        ("tcp://0.0.0.0:5557", False),
        ("tcp://[::]:5557", False),
        ("tcp://192.168.1.20:5557", False),
        ("tcp://eth0:5557", False),
        ("tcp://robot.local:5557", False),
        ("ws://127.0.0.1:5557", False),
        ("pgm://eth0;239.192.1.1:5557", False),
        ("garbage", False),
    ],
)
def test_endpoint_is_local(endpoint: str, local: bool) -> None:
    assert endpoint_is_local(endpoint) is local


async def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def _handler(_command: object) -> dict[str, object]:
    raise AssertionError("no command may reach the handler")


async def test_network_endpoint_without_keys_is_refused_before_binding() -> None:
    port = await _free_port()
    ctx = zmq.asyncio.Context()
    try:
        with pytest.raises(ConfigError) as info:
            CommandServer(f"tcp://*:{port}", _handler, context=ctx)
        msg = str(info.value)
        assert "\n" not in msg
        assert "tcp://*:" in msg and "CURVE" in msg and "robotd keys" in msg
        # nothing was bound: the port is still free on every interface
        with socket.socket() as s:
            s.bind(("0.0.0.0", port))
    finally:
        ctx.destroy(linger=0)


def test_keys_must_come_in_pairs_and_exist(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="go together"):
        CommandSecurity(tmp_path / "server.key_secret", None)
    with pytest.raises(ConfigError, match="no such file"):
        CommandSecurity(tmp_path / "server.key_secret", tmp_path)
    make_keys(tmp_path, [])
    with pytest.raises(ConfigError, match="no client public key"):
        CommandSecurity(tmp_path / "server.key_secret", tmp_path / "clients")
    with pytest.raises(ConfigError, match="no such directory"):
        CommandSecurity(tmp_path / "server.key_secret", tmp_path / "nope")


def test_public_key_given_as_the_secret_is_refused(tmp_path: Path) -> None:
    make_keys(tmp_path, ["base"])
    with pytest.raises(ConfigError, match="holds no secret key"):
        CommandSecurity(tmp_path / "server.key", tmp_path / "clients")


def test_world_readable_secret_is_refused(tmp_path: Path) -> None:
    make_keys(tmp_path, ["base"])
    secret = tmp_path / "server.key_secret"
    os.chmod(secret, 0o644)
    with pytest.raises(ConfigError, match=r"readable by every user.*chmod 600"):
        CommandSecurity(secret, tmp_path / "clients")


def test_malformed_client_file_names_the_key(tmp_path: Path) -> None:
    make_keys(tmp_path, ["base"])
    (tmp_path / "clients" / "junk.key").write_text("not a certificate\n")
    with pytest.raises(ConfigError, match="cmd_curve_clients file"):
        load_client_keys(tmp_path / "clients")


def test_make_keys_layout_modes_and_reuse(tmp_path: Path) -> None:
    out = make_keys(tmp_path, ["base", "laptop"])
    assert out["server_made"] and out["authorised"] == ["base", "laptop"]
    for name in ("server", "base", "laptop"):
        mode = stat.S_IMODE((tmp_path / f"{name}.key_secret").stat().st_mode)
        assert mode == 0o600, (name, oct(mode))
    keys = load_client_keys(tmp_path / "clients")
    assert sorted(keys.values()) == ["base.key", "laptop.key"]
    server = (tmp_path / "server.key_secret").read_bytes()
    again = make_keys(tmp_path, ["third"])
    assert not again["server_made"], "an existing server pair must be kept"
    assert (tmp_path / "server.key_secret").read_bytes() == server
    with pytest.raises(ConfigError, match="already has a key"):
        make_keys(tmp_path, ["base"])
    with pytest.raises(ConfigError, match="--client"):
        make_keys(tmp_path, ["../evil"])


def test_config_keys_reach_the_policy(tmp_path: Path) -> None:
    make_keys(tmp_path, ["base"])
    cfg = load_config(
        env={},
        overrides=[
            f"net.cmd_curve_key={tmp_path / 'server.key_secret'}",
            f"net.cmd_curve_clients={tmp_path / 'clients'}",
        ],
    )
    sec = CommandSecurity.from_config(cfg.net)
    assert sec.curve and sec.mode == "curve" and sec.server_public
    assert CommandSecurity.from_config(load_config(env={}).net).mode == "loopback-only"


def test_keys_command_prints_config_and_json(tmp_path: Path, capsys) -> None:
    from robotd.cli import main

    assert main(["keys", "--dir", str(tmp_path / "k"), "--client", "base", "--json"]) == 0
    out = capsys.readouterr().out
    assert "cmd_curve_key" in out and "cmd_curve_clients" in out
    import json

    last = json.loads(out.strip().splitlines()[-1])
    assert last["authorised"] == ["base"]
    assert main(["keys", "--dir", str(tmp_path / "k"), "--client", "base"]) == 78
