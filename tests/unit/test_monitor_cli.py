"""`robotd monitor`: arguments, errors, and a real process that serves and stops cleanly."""

from __future__ import annotations

import aiohttp
import pytest

from robotd.cli import main
from robotd.commands.monitor import robots_from_args
from robotd.errors import ConfigError
from tests.browser import processes


def test_each_robot_gets_its_command_socket() -> None:
    assert robots_from_args([], []) == [("tcp://127.0.0.1:5556", "tcp://127.0.0.1:5557")]
    assert robots_from_args(
        ["tcp://r1.local:5556", "tcp://r2.local:6000"], ["tcp://r1.local:7000"]
    ) == [
        ("tcp://r1.local:5556", "tcp://r1.local:7000"),
        ("tcp://r2.local:6000", "tcp://r2.local:6001"),
    ]
    with pytest.raises(ConfigError, match="2 --command for 1 --connect"):
        robots_from_args(["tcp://a:1"], ["tcp://a:2", "tcp://a:3"])
    with pytest.raises(ConfigError, match="twice"):
        robots_from_args(["tcp://a:1", "tcp://a:1"], [])


def test_a_bind_address_is_a_configuration_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["monitor", "--connect", "tcp://*:5556"]) == 78
    err = capsys.readouterr().err
    assert "configuration error" in err and "bind address" in err
    assert main(["monitor", "--command-timeout", "0"]) == 78
    assert "--command-timeout 0 s is outside" in capsys.readouterr().err


async def test_the_command_serves_the_page_and_stops_on_sigterm() -> None:
    robots = [("tcp://127.0.0.1:9", "tcp://127.0.0.1:9")]
    async with processes.monitor(robots, "--map", "room") as (url, proc):
        async with aiohttp.ClientSession() as s, s.get(f"{url}api/state") as r:
            state = await r.json()
        assert state["map"]["kind"] == "room" and state["map"]["bounds"] == [0, 0, 10, 10]
        assert len(state["map"]["markers"]) == 8  # the report's room (markers.map_file = "")
        assert state["links"][0]["cmd"] == "tcp://127.0.0.1:9"
        assert await proc.stop() == 0
    assert any(
        "robot r0: pose tcp://127.0.0.1:9, commands tcp://127.0.0.1:9" in ln for ln in proc.lines
    )
