"""The running daemon with CURVE keys in its config: its client is served, others refused.

Loopback only: with keys configured the daemon turns CURVE on for any endpoint, so the
same handshake a LAN client would go through happens on 127.0.0.1.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from robotd.commands.keys import make_keys
from robotd.net.commands import request
from robotd.net.security import ClientCurve
from tests.reliability.rig import running_daemon

REFUSED_WAIT_S = 1.5


async def test_daemon_with_keys_refuses_unauthorised_clients(tmp_path: Path) -> None:
    keys = tmp_path / "keys"
    make_keys(keys, ["base"])
    make_keys(tmp_path / "other", ["stranger"])
    good = ClientCurve.from_files(keys / "server.key", keys / "base.key_secret")
    stranger = ClientCurve.from_files(
        keys / "server.key", tmp_path / "other" / "stranger.key_secret"
    )
    async with running_daemon(
        tmp_path, None,
        f"net.cmd_curve_key={keys / 'server.key_secret'}", f"net.cmd_curve_clients={keys / 'clients'}",
    ) as rig:  # fmt: skip
        d = rig.daemon
        assert d.cmd is not None and d.cmd.security.mode == "curve"
        ep = d.cmd.endpoint
        for curve in (None, stranger):  # no CURVE at all, and a key nobody authorised
            with pytest.raises(TimeoutError):
                await request(ep, {"cmd": "start"}, context=rig.ctx, curve=curve,
                              timeout_s=REFUSED_WAIT_S)  # fmt: skip
        assert d.commands.history == [] and not d.motion.gate.started
        assert d.cmd.security.refused >= 1
        reply = await request(ep, {"cmd": "status"}, context=rig.ctx, curve=good)
        assert reply["ok"] and d.commands.history == ["status"]
