"""Config loading: types, limits, unknown keys, and the precedence CLI > env > file > defaults."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from robotd.config import Config, dump_toml, load_config
from robotd.config.loader import config_from_dict, config_from_toml
from robotd.errors import ConfigError

REPO = Path(__file__).resolve().parents[2]


def test_defaults_are_the_simulated_robot() -> None:
    c = load_config(env={})
    assert c == Config()
    assert c.imu.backend == "sim" and c.camera.backend == "sim" and c.mcu.backend == "sim"


def test_precedence_cli_over_env_over_file(tmp_path: Path) -> None:
    f = tmp_path / "c.toml"
    f.write_text("[imu]\nrate_hz = 300\ngyro_range_dps = 1000\n[robot]\nname = 'file'\n")
    c = load_config(
        f,
        env={"ROBOTD_IMU__RATE_HZ": "400", "ROBOTD_ROBOT__NAME": "env"},
        overrides=["imu.rate_hz=500"],
    )
    assert c.imu.rate_hz == 500.0  # CLI wins
    assert c.robot.name == "env"  # env beats file
    assert c.imu.gyro_range_dps == 1000  # file beats defaults


@pytest.mark.parametrize(
    ("data", "fragment"),
    [
        ({"imu": {"rate_hzz": 300}}, "unknown key [imu] rate_hzz; did you mean 'rate_hz'?"),
        ({"imuu": {}}, "unknown section [imuu]; did you mean 'imu'?"),
        ({"imu": {"rate_hz": "fast"}}, "[imu] rate_hz = 'fast': expected a number"),
        ({"imu": {"rate_hz": 50}}, "[imu] rate_hz = 50.0: must be >= 200.0"),
        (
            {"imu": {"backend": "bmi"}},
            "[imu] backend = 'bmi': must be one of 'sim', 'mpu6050', 'mcu'",
        ),
        ({"imu": {"i2c_bus": 1.5}}, "[imu] i2c_bus = 1.5: expected an integer"),
        ({"sim": {"realtime": 1}}, "[sim] realtime = 1: expected true or false"),
        ({"drive": {"alpha_deg": [1, "x"]}}, "[drive] alpha_deg[1] = 'x': expected a number"),
        ({"imu": 3}, "[imu] must be a table"),
    ],
)
def test_errors_name_key_value_and_what_is_allowed(data: dict, fragment: str) -> None:
    with pytest.raises(ConfigError) as info:
        config_from_dict(data)
    assert fragment in str(info.value)
    assert "\n" not in str(info.value)


def test_file_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "missing.toml", env={})
    bad = tmp_path / "bad.toml"
    bad.write_text("[imu\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad, env={})


def test_dump_round_trips(tmp_path: Path) -> None:
    c = load_config(env={}, overrides=["robot.name=dumped", "drive.alpha_deg=[30, 150, 210, 330]"])
    f = tmp_path / "d.toml"
    f.write_text(dump_toml(c))
    assert load_config(f, env={}) == c


def test_shipped_real_robot_example_is_valid() -> None:
    c = load_config(REPO / "systemd" / "robotd.toml", env={})
    assert c.imu.backend != "sim" and c.camera.backend == "v4l2"


def test_cli_misspelt_key_fails_with_one_line(tmp_path: Path) -> None:
    f = tmp_path / "c.toml"
    f.write_text("[camera]\nfsp = 30\n")
    proc = subprocess.run(
        [sys.executable, "-m", "robotd.cli", "config", "--config", str(f)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 78
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "unknown key [camera] fsp" in lines[0]


# Inputs of the fuzz target "config" (tests/fuzz) that escaped as another exception type
# (the test id names it) before.
@pytest.mark.parametrize(
    ("data", "fragment"),
    [
        pytest.param(
            b'[robot]\nname = "\xff"\n',
            "not UTF-8 text (byte 0xff at offset 16)",
            id="UnicodeDecodeError",
        ),
        pytest.param(
            b"[drive]\nalpha_deg = " + b"[" * 600 + b"]" * 600,
            "nested too deeply",
            id="RecursionError-array",
        ),
        pytest.param(
            b"a = " + b"{b = " * 400 + b"1" + b"}" * 400,
            "nested too deeply",
            id="RecursionError-inline-table",
        ),
        pytest.param(
            b"[imu]\nrate_hz = " + b"9" * 400,
            "integer of 400 digits: too large",
            id="OverflowError",
        ),
        pytest.param(
            b"[imu]\nrate_hz = " + b"9" * 4400,
            "not valid TOML: Exceeds the limit",
            id="ValueError-digits",
        ),
    ],
)
def test_undecodable_config_files_are_config_errors(
    tmp_path: Path, data: bytes, fragment: str
) -> None:
    f = tmp_path / "c.toml"
    f.write_bytes(data)
    with pytest.raises(ConfigError) as info:
        load_config(f, env={})
    # parse errors name the file, value errors the key (as every config error does)
    assert fragment in str(info.value)
    assert str(f) in str(info.value) or "[imu] rate_hz = " in str(info.value)
    assert "\n" not in str(info.value) and "set_int_max_str_digits" not in str(info.value)


def test_config_from_toml_is_what_a_file_gives(tmp_path: Path) -> None:
    text = "[imu]\nrate_hz = 300\n[robot]\nname = 'text'\n"
    f = tmp_path / "c.toml"
    f.write_text(text)
    assert config_from_toml(text.encode()) == load_config(f, env={})
    with pytest.raises(ConfigError, match="config file <config> is not valid TOML"):
        config_from_toml(b"[imu\n")


@pytest.mark.parametrize(
    ("override", "needle"),
    [
        ("control.rate_hz=nan", "[control] rate_hz = nan: expected a finite number"),
        ("control.rate_hz=inf", "[control] rate_hz = inf: expected a finite number"),
        ("drive.alpha_deg=[nan, 135, 225, 315]", "[drive] alpha_deg[0] = nan: expected a finite"),
        ("control.rate_hz=" + "[" * 3000 + "]" * 3000, "arrays nested too deeply to parse"),
        ("drive.ticks_per_rev=1" + "0" * 5000, "a number too long to parse"),
    ],
)
def test_values_no_setting_can_mean_are_refused(override: str, needle: str) -> None:
    """NaN passes every min/max comparison, so it was accepted; --set values the TOML
    parser cannot take raised RecursionError / ValueError instead of a ConfigError."""
    with pytest.raises(ConfigError) as info:
        load_config(env={}, overrides=[override])
    assert needle in str(info.value)


def test_the_log_flag_is_the_log_dir_setting(tmp_path) -> None:
    import argparse

    from robotd.commands.common import config_from_args
    from robotd.matchlog.open import open_match_log

    args = argparse.Namespace(config=None, overrides=["log.rotate_mb=8"], log=str(tmp_path / "m"))
    cfg = config_from_args(args)
    assert cfg.log.dir == str(tmp_path / "m") and cfg.log.rotate_mb == 8.0
    args.overrides = ["log.rotate_mb=64", "log.max_total_mb=32"]
    with pytest.raises(ConfigError, match="max_total_mb = 32 is below rotate_mb = 64"):
        open_match_log(config_from_args(args))
    blocker = tmp_path / "file"
    blocker.write_text("")
    args.log, args.overrides = str(blocker / "sub"), []
    with pytest.raises(ConfigError, match="cannot make the match log's folder"):
        open_match_log(config_from_args(args))
