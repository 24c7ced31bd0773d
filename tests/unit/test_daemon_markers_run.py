"""`robotd run` with vision.method markers / both: the marker map (and the 360 camera's
backend) are checked before serving; a problem is one line and exit status 78."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from robotd.commands.run import check_hardware_config
from robotd.config import load_config
from robotd.daemon.markers_source import daemon_map_path, map_problem
from robotd.daemon.simpano import FIELD_MARKER_MAP
from robotd.errors import ConfigError

REPO = Path(__file__).resolve().parents[2]
SYSTEMD_TOML = REPO / "systemd" / "robotd.toml"
HARDWARE = ["markers.camera_backend=v4l2"]


def hw_config(*extra: str):
    return load_config(SYSTEMD_TOML, env={}, overrides=[*HARDWARE, *extra])


def test_markers_need_a_map_file_on_the_robot() -> None:
    cfg = hw_config("vision.method=markers")
    with pytest.raises(ConfigError) as err:
        check_hardware_config(cfg)
    msg = str(err.value)
    assert msg.startswith("[vision] method = 'markers' but [markers] map_file is empty")
    assert "docs/MARKERS.md" in msg and "\n" not in msg


def test_a_missing_or_invalid_map_is_named(tmp_path: Path) -> None:
    missing = tmp_path / "hall.toml"
    with pytest.raises(ConfigError, match=rf"marker map {missing}: cannot read it"):
        check_hardware_config(hw_config("vision.method=markers", f"markers.map_file={missing}"))
    bad = tmp_path / "bad.toml"
    bad.write_text(FIELD_MARKER_MAP.read_text().replace("size_m = 0.7", "size_m = 70", 1))
    with pytest.raises(ConfigError) as err:
        check_hardware_config(hw_config("vision.method=markers", f"markers.map_file={bad}"))
    assert "markers[0] (id 0).size_m = 70" in str(err.value)


def test_a_valid_map_passes_and_both_also_checks_the_model(tmp_path: Path) -> None:
    good = f"markers.map_file={FIELD_MARKER_MAP}"
    check_hardware_config(hw_config("vision.method=markers", good))  # no exception
    assert map_problem(hw_config(good)) is None
    absent = tmp_path / "absent.onnx"
    with pytest.raises(ConfigError, match=r"\[vision\] method = 'both' but model missing"):
        check_hardware_config(hw_config("vision.method=both", good, f"vision.model={absent}"))


def test_the_simulated_360_camera_is_refused_on_the_robot() -> None:
    cfg = load_config(
        SYSTEMD_TOML,
        env={},
        overrides=["vision.method=markers", f"markers.map_file={FIELD_MARKER_MAP}"],
    )
    with pytest.raises(ConfigError, match=r"\[markers\] camera_backend = 'sim'.*robotd sim"):
        check_hardware_config(cfg)


def test_the_daemon_map_is_the_field_hall_only_in_simulation(tmp_path: Path) -> None:
    cfg = load_config(env={}, overrides=["vision.method=markers"])
    assert daemon_map_path(cfg, sim=True) == str(FIELD_MARKER_MAP)
    assert daemon_map_path(cfg, sim=False) == ""
    mine = tmp_path / "hall.toml"
    cfg = load_config(env={}, overrides=[f"markers.map_file={mine}"])
    assert daemon_map_path(cfg, sim=True) == daemon_map_path(cfg, sim=False) == str(mine)


def test_robotd_run_exits_78_with_one_line_for_a_missing_map(tmp_path: Path) -> None:
    missing = tmp_path / "no-such-map.toml"
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROBOTD_")}
    proc = subprocess.run(
        [sys.executable, "-m", "robotd.cli", "run", "--config", str(SYSTEMD_TOML),
         "--set", "vision.method=markers", "--set", "markers.camera_backend=v4l2",
         "--set", f"markers.map_file={missing}"],
        capture_output=True, text=True, timeout=60, check=False, env=env, cwd=REPO,
    )  # fmt: skip
    assert proc.returncode == 78, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    assert "method = 'markers'" in lines[0] and str(missing) in lines[0]
