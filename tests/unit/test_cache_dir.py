"""robotd.cache.cache_dir: the XDG cache directory, and `robotd train`'s default under it."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from robotd.cache import cache_dir


def test_xdg_cache_home_is_honoured(tmp_path: Path) -> None:
    env = {"XDG_CACHE_HOME": str(tmp_path)}
    assert cache_dir(env=env) == tmp_path / "robotd"
    assert cache_dir("cnn", "runs", env=env) == tmp_path / "robotd" / "cnn" / "runs"


@pytest.mark.parametrize("value", [None, "", "relative/cache"])
def test_without_a_usable_xdg_cache_home_it_is_under_home(
    value: str | None, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("HOME", str(tmp_path))
    env = {} if value is None else {"XDG_CACHE_HOME": value}  # the spec ignores a relative one
    assert cache_dir(env=env) == tmp_path / ".cache" / "robotd"


def test_the_process_environment_is_the_default(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cache_dir() == tmp_path / "robotd"


def test_train_caches_its_data_under_the_xdg_cache(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from robotd.commands import train

    monkeypatch.delenv("ROBOTD_DATA_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    parser = argparse.ArgumentParser()
    train.add_arguments(parser)
    assert parser.parse_args([]).cache_dir == str(tmp_path / "robotd" / "cnn")
    monkeypatch.setenv("ROBOTD_DATA_DIR", str(tmp_path / "data"))
    assert train.default_cache_dir() == str(tmp_path / "data")
