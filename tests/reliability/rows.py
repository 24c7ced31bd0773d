"""The fault table: one row per injected fault, its expected outcome, and the measured one.

Each fault test measures what the daemon did and calls :func:`record`, which asserts that
the qualitative cells (outcome, health, motors, resumed) are exactly the ones below and
writes the row with its measured numbers (time to detect, time to resume, the health
reason as published) to ``build/reliability/faults.json`` (or ``$ROBOTD_FAULT_ROWS``).
``python -m tests.reliability.render_faults`` turns that file into docs/FAULTS.md, and
``test_faults_doc.py`` checks that the doc's qualitative cells are these, so the doc
cannot claim an outcome that a test does not assert.

Cells:
- ``outcome``: ``keeps running`` or ``refuses to start (exit 78)``;
- ``health``: which component the published ``health`` message marks, and how;
- ``motors``: what the wheels did while the fault lasted (actual motor speeds of the
  simulated MCU, with the robot commanded to turn in place throughout);
- ``resumed``: whether the daemon came back by itself when the fault cleared (health ok
  and the wheels turning again under the operator's still-valid command).
"""

from __future__ import annotations

import json
import os
import re
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]
ROWS_FILE = Path(
    os.environ.get("ROBOTD_FAULT_ROWS", REPO / "build" / "reliability" / "faults.json")
)


@dataclass(frozen=True)
class Expected:
    fault: str
    outcome: str
    health: str
    motors: str
    resumed: str


RUNS = "keeps running"
REFUSES = "refuses to start (exit 78)"
NA = "n/a"

EXPECTED: dict[str, Expected] = {
    # --- camera ----------------------------------------------------------------------
    "camera-unplug": Expected(
        "camera unplugged for 2 s, then plugged back", RUNS,
        "camera failed", "stopped (held: task vision failed)", "yes",
    ),
    "camera-frozen": Expected(
        "camera repeats one frame (new timestamps) for 3 s", RUNS,
        "camera failed", "keep turning", "yes",
    ),
    # --- IMU (direct I2C, fake MPU6050) ------------------------------------------------
    "i2c-burst": Expected(
        "burst of 20 I2C errors (errno 121)", RUNS,
        "imu degraded", "keep turning", "yes",
    ),
    "i2c-bus-down": Expected(
        "every I2C transaction fails for 1.5 s", RUNS,
        "imu failed", "stopped (gate: stale_sensor:gyro)", "yes",
    ),
    "imu-gone": Expected(
        "MPU6050 gone for 2 s, back power-cycled", RUNS,
        "imu failed", "stopped (gate: stale_sensor:gyro)", "yes",
    ),
    # --- MCU link (simulated MCU on a pty) ---------------------------------------------
    "mcu-garbage": Expected(
        "MCU sends 5 KiB of random bytes and 30 % corrupt frames for 1 s", RUNS,
        "mcu ok (rx errors counted)", "keep turning", "yes",
    ),
    "mcu-silence": Expected(
        "MCU sends nothing for 1.5 s", RUNS,
        "mcu failed", "stopped (gate: mcu_link)", "yes",
    ),
    "mcu-reset": Expected(
        "MCU reboots mid-run", RUNS,
        "mcu ok (reset counted)", "keep turning", "yes",
    ),
    "mcu-unplug": Expected(
        "serial port gone for 2 s, back under the same udev name", RUNS,
        "mcu failed", "stopped (gate: mcu_link)", "yes",
    ),
    # --- ZeroMQ and clocks ---------------------------------------------------------------
    "sub-slow": Expected(
        "a subscriber that never reads, for 3 s", RUNS,
        "all ok", "keep turning", NA,
    ),
    "sub-vanished": Expected(
        "50 subscribers connect and vanish; a peer sends garbage to the PUB port", RUNS,
        "all ok", "keep turning", NA,
    ),
    "wall-clock-jump": Expected(
        "wall clock steps +1 h, then -2 h", RUNS,
        "all ok", "keep turning", NA,
    ),
    # --- bad input at the command socket ------------------------------------------------
    "cmd-fuzz-live": Expected(
        "10^4 malformed commands: every JSON type, deep nesting, invalid UTF-8, truncated, "
        "huge numbers, NaN/Infinity, unknown fields, wrong types", RUNS,
        "all ok", "keep turning", NA,
    ),
    "cmd-deep-nesting": Expected(
        "a 4 KiB command nested 2000 deep, 200 times", RUNS,
        "all ok", "keep turning", NA,
    ),
    "cmd-flood-stop": Expected(
        "one peer pipelines 5000 requests; another peer sends stop", RUNS,
        "all ok", "stopped (the operator's stop)", NA,
    ),
    # --- start-up ----------------------------------------------------------------------
    "model-missing": Expected(
        "`robotd run`: [vision] model file missing", REFUSES,
        NA, "never started", NA,
    ),
    "model-wrong-shape": Expected(
        "`robotd run`: ONNX input 3x64x64, config says 96", REFUSES,
        NA, "never started", NA,
    ),
    "model-garbage": Expected(
        "`robotd run`: the model file is not ONNX", REFUSES,
        NA, "never started", NA,
    ),
    "model-missing-sim": Expected(
        "`robotd sim`: model file missing", RUNS,
        "vision failed", "keep turning (odometry + gyro)", NA,
    ),
    "config-syntax": Expected(
        "config file is not TOML", REFUSES, NA, "never started", NA,
    ),
    "config-unknown-key": Expected(
        "config has a misspelt key", REFUSES, NA, "never started", NA,
    ),
    "config-wrong-type": Expected(
        "config value of the wrong type", REFUSES, NA, "never started", NA,
    ),
    "config-out-of-range": Expected(
        "config value out of range", REFUSES, NA, "never started", NA,
    ),
    "cmd-network-no-keys": Expected(
        "command socket on tcp://* without CURVE keys", REFUSES, NA, "never started", NA,
    ),
}  # fmt: skip


def _portable(text: str) -> str:
    """Machine-specific paths out of a message: pytest's temp dirs, this checkout."""
    text = re.sub(r"/tmp/pytest-of-[^/]+/pytest-\d+/[^/ ]+/", "$TMP/", text)
    text = re.sub(r"tcp://([^:]+):\d+", r"tcp://\1:PORT", text)
    return text.replace(str(REPO) + "/", "")


def record(
    row_id: str,
    *,
    outcome: str,
    health: str,
    motors: str,
    resumed: str,
    test: str,
    detect_s: float | None = None,
    resume_s: float | None = None,
    stop_s: float | None = None,
    said: str = "",
    **measured: Any,
) -> None:
    """Assert the measured cells equal :data:`EXPECTED` and store the row (see module doc).

    ``said``: the reason or one-line message the daemon gave, as published / printed.
    """
    exp = EXPECTED[row_id]
    got = (outcome, health, motors, resumed)
    want = (exp.outcome, exp.health, exp.motors, exp.resumed)
    assert got == want, f"{row_id}: measured {got}, the fault table says {want}"
    row = {
        "id": row_id,
        **asdict(exp),
        "detect_s": None if detect_s is None else round(detect_s, 2),
        "resume_s": None if resume_s is None else round(resume_s, 2),
        "stop_s": None if stop_s is None else round(stop_s, 2),
        "said": _portable(said.splitlines()[0])[:240] if said else "",
        "test": test,
        "measured_at": time.strftime("%Y-%m-%d %H:%M:%S"),
        **measured,
    }
    ROWS_FILE.parent.mkdir(parents=True, exist_ok=True)
    rows: dict[str, Any] = {}
    if ROWS_FILE.is_file():
        try:
            rows = json.loads(ROWS_FILE.read_text())
        except ValueError:
            rows = {}
    rows[row_id] = row
    tmp = ROWS_FILE.with_suffix(".tmp")
    tmp.write_text(json.dumps(rows, indent=1, sort_keys=True))
    tmp.replace(ROWS_FILE)
