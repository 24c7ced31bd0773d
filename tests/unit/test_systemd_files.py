"""The unit file and udev rules: notify + watchdog, real time, devices allowed not hidden."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from robotd.config import load_config

SYSTEMD = Path(__file__).resolve().parents[2] / "systemd"
UNIT = SYSTEMD / "robotd.service"
RULES = SYSTEMD / "99-robotd.rules"


def _unit_entries() -> dict[str, list[tuple[str, str]]]:
    """Section -> (key, value) in order; systemd allows repeated keys, so not a dict."""
    sections: dict[str, list[tuple[str, str]]] = {}
    current = ""
    for raw in UNIT.read_text().splitlines():
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("["):
            current = line.strip("[]")
            sections[current] = []
            continue
        key, _, value = line.partition("=")
        sections[current].append((key.strip(), value.strip()))
    return sections


def _values(section: str, key: str) -> list[str]:
    return [v for k, v in _unit_entries()[section] if k == key]


def test_unit_is_notify_with_watchdog_and_restart() -> None:
    assert _values("Service", "Type") == ["notify"]
    assert _values("Service", "Restart") == ["on-failure"]
    (watchdog,) = _values("Service", "WatchdogSec")
    assert re.fullmatch(r"\d+s", watchdog)
    assert _values("Service", "RestartPreventExitStatus") == ["78"]  # cli.py's EX_CONFIG
    (start,) = _values("Service", "ExecStart")
    assert " run --config " in start


def test_unit_gives_the_control_loop_real_time_scheduling() -> None:
    assert _values("Service", "CPUSchedulingPolicy") == ["fifo"]
    (prio,) = _values("Service", "CPUSchedulingPriority")
    assert 1 <= int(prio) < 50  # below the kernel's threaded IRQs
    assert _values("Service", "RestrictRealtime") != ["yes"]  # would forbid the policy


def test_unit_runs_as_a_dedicated_user_with_device_groups() -> None:
    assert _values("Service", "User") == ["robotd"]
    groups = _values("Service", "SupplementaryGroups")[0].split()
    assert {"video", "i2c", "dialout"} <= set(groups)


def test_unit_allows_the_devices_it_needs_and_does_not_hide_them() -> None:
    assert _values("Service", "PrivateDevices") in ([], ["no"])
    assert _values("Service", "DevicePolicy") == ["closed"]
    allowed = {v.split()[0] for v in _values("Service", "DeviceAllow")}
    assert "char-video4linux" in allowed  # camera
    assert "char-i2c" in allowed  # MPU6050
    assert allowed & {"char-ttyACM", "char-ttyUSB"}  # serial to the MCU
    for key in ("NoNewPrivileges", "ProtectSystem", "ProtectHome", "PrivateTmp"):
        assert _values("Service", key), f"hardening {key} missing"


def test_unit_waits_for_the_udev_names() -> None:
    after = " ".join(_values("Unit", "After"))
    assert r"dev-robotd\x2dcamera.device" in after and r"dev-robotd\x2dmcu.device" in after
    assert not _values("Unit", "BindsTo")  # an unplugged camera must degrade, not stop


def test_udev_rules_name_each_device_and_tag_systemd() -> None:
    rules = RULES.read_text().replace("\\\n", " ")
    lines = [ln for ln in rules.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    names = {}
    for ln in lines:
        assert 'TAG+="systemd"' in ln, ln
        assert re.search(r'SUBSYSTEM=="[\w-]+"', ln), ln
        (name,) = re.findall(r'SYMLINK\+="([\w-]+)"', ln)
        names.setdefault(name, []).append(ln)
    assert set(names) == {"robotd-camera", "robotd-camera360", "robotd-mcu", "robotd-i2c"}
    assert all('GROUP="video"' in ln for ln in names["robotd-camera360"])
    assert all('GROUP="video"' in ln for ln in names["robotd-camera"])
    assert all('GROUP="dialout"' in ln for ln in names["robotd-mcu"])


def test_example_config_uses_the_udev_names_and_loads() -> None:
    cfg = load_config(SYSTEMD / "robotd.toml", env={})
    assert cfg.camera.device == "/dev/robotd-camera"
    assert cfg.mcu.port == "/dev/robotd-mcu"
    assert cfg.camera.backend == "v4l2" and cfg.mcu.backend == "serial"


@pytest.mark.skipif(
    shutil.which("systemd-analyze") is None,
    reason="systemd-analyze not found: apt-get install systemd",
)
def test_systemd_analyze_verify(tmp_path: Path) -> None:
    """`systemd-analyze verify` with ExecStart pointed at this checkout's robotd.

    verify insists that the executable exists; the unit's /opt path exists only after
    installation, so the copy points at the console script of this environment.
    """
    robotd = Path(sys.executable).with_name("robotd")
    exe = robotd if robotd.exists() else Path(shutil.which("true") or "/bin/true")
    text = UNIT.read_text().replace("/opt/robotd/venv/bin/robotd", str(exe))
    unit = tmp_path / "robotd.service"
    unit.write_text(text)
    proc = subprocess.run(
        ["systemd-analyze", "verify", str(unit)],
        capture_output=True, text=True, timeout=30, check=False,
    )  # fmt: skip
    # verify exits 0 on unknown keys and bad values, printing them: read its words too.
    ours = [ln for ln in (proc.stdout + proc.stderr).splitlines() if "robotd.service" in ln]
    assert proc.returncode == 0, proc.stderr
    assert ours == [], ours
