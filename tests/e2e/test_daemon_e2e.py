"""End to end: a subscriber in another process gets the daemon's poses at the configured rate;
`robotd run` refuses a config it cannot run with one line and a non-zero exit."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import zmq.asyncio

from firmware_iface.sim_mcu import SimulatedMcu
from robotd.config import load_config
from robotd.daemon.service import Daemon
from robotd.sim.fake_mpu6050 import FakeMPU6050
from tests.waiting import within

REPO = Path(__file__).resolve().parents[2]
SYSTEMD_TOML = REPO / "systemd" / "robotd.toml"
POSE_RATE_HZ = 50.0  # not the default, so the test shows the config is what sets it
LISTEN_S = 3.0


def _robotd(*args: str, timeout_s: float = 30.0) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROBOTD_")}
    return subprocess.run(
        [sys.executable, "-m", "robotd.cli", *args],
        capture_output=True, text=True, timeout=timeout_s, check=False, env=env, cwd=REPO,
    )  # fmt: skip


async def test_subscriber_process_receives_poses_at_the_configured_rate(tmp_path: Path) -> None:
    chip = FakeMPU6050(5)
    chip.init_like_firmware()
    mcu = SimulatedMcu(imu=chip, link_path=tmp_path / "robotd-mcu")
    cfg = load_config(
        env={},
        overrides=[
            "mcu.backend=serial", f"mcu.port={tmp_path / 'robotd-mcu'}", "imu.backend=mcu",
            "camera.backend=v4l2", "vision.method=none", f"net.pose_rate_hz={POSE_RATE_HZ}",
            "net.pub_endpoint=tcp://127.0.0.1:*", "net.cmd_endpoint=tcp://127.0.0.1:*",
        ],
    )  # fmt: skip
    ctx = zmq.asyncio.Context()
    mcu.start()
    try:
        daemon = await asyncio.to_thread(Daemon, cfg, context=ctx)
        task = asyncio.create_task(daemon.run(signals=False))
        try:
            await within(daemon.ready.wait(), 5.0)
            assert daemon.pub is not None
            proc = await asyncio.create_subprocess_exec(
                sys.executable, "-m", "robotd.cli", "echo", "--endpoint", daemon.pub.endpoint,
                "--duration", str(LISTEN_S), "--quiet", "--json",
                stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE, cwd=REPO,
            )  # fmt: skip
            out, err = await within(proc.communicate(), LISTEN_S + 20)
        finally:
            daemon.request_stop("test over")
            await within(task, 5.0)
    finally:
        await asyncio.to_thread(mcu.close)
        ctx.destroy(linger=0)
    assert proc.returncode == 0, err.decode()
    summary = json.loads(out.decode().strip().splitlines()[-1])
    pose = summary["topics"]["pose"]
    # the subscriber joins a moment late and a loaded CI machine jitters; the rate must
    # still be the configured one, not the 100 Hz default nor a trickle
    assert pose["messages"] >= 0.5 * POSE_RATE_HZ * LISTEN_S
    assert pose["rate_hz"] == pytest.approx(POSE_RATE_HZ, rel=0.25)
    assert pose["seq_gaps"] <= 0.05 * pose["messages"]
    assert summary["malformed"] == 0


def test_run_refuses_a_missing_model_with_one_line_and_exit_78(tmp_path: Path) -> None:
    missing = tmp_path / "no-such-model.onnx"
    proc = _robotd("run", "--config", str(SYSTEMD_TOML), "--set", f"vision.model={missing}")
    assert proc.returncode == 78, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    assert "model missing" in lines[0] and str(missing) in lines[0] and "robotd train" in lines[0]


def test_run_refuses_the_simulated_defaults() -> None:
    proc = _robotd("run")
    assert proc.returncode == 78
    assert "backend = 'sim'" in proc.stderr and "robotd sim" in proc.stderr


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_robotd_sim_streams_to_robotd_echo_and_stops_on_sigterm() -> None:
    """Two commands, two processes, as a new user runs them; SIGTERM ends the daemon cleanly."""
    pub, cmd = f"tcp://127.0.0.1:{_free_port()}", f"tcp://127.0.0.1:{_free_port()}"
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROBOTD_")}
    sim = subprocess.Popen(
        [sys.executable, "-m", "robotd.cli", "sim", "--set", f"net.pub_endpoint={pub}",
         "--set", f"net.cmd_endpoint={cmd}", "--set", "camera.fps=10"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=REPO,
    )  # fmt: skip
    try:
        # The first pose first (the sim takes seconds to boot, more on a loaded machine),
        # so that the measured window below is all streaming.
        first = _robotd("echo", "--endpoint", pub, "--count", "1", "--duration", "45",
                        "--quiet", "--json", timeout_s=60)  # fmt: skip
        assert json.loads(first.stdout.strip().splitlines()[-1])["topics"]["pose"]["messages"] == 1
        echo = _robotd("echo", "--endpoint", pub, "--topic", "pose", "--topic", "health",
                       "--duration", "6", "--quiet", "--json", timeout_s=60)  # fmt: skip
    finally:
        sim.send_signal(signal.SIGTERM)
        out, err = sim.communicate(timeout=30)
    assert echo.returncode == 0, echo.stderr + err
    summary = json.loads(echo.stdout.strip().splitlines()[-1])
    assert summary["topics"]["pose"]["messages"] > 100
    assert summary["topics"]["health"]["messages"] >= 2
    assert sim.returncode == 0, err
    assert 'msg="robotd stopped" reason=SIGTERM' in out + err


@pytest.mark.skipif(
    not (REPO / "models" / "robotd-cnn.onnx").is_file(),
    reason="the shipped CNN model models/robotd-cnn.onnx is not built yet (robotd train)",
)
def test_run_refuses_a_model_that_does_not_match_the_config() -> None:
    model = REPO / "models" / "robotd-cnn.onnx"
    proc = _robotd("run", "--config", str(SYSTEMD_TOML), "--set", f"vision.model={model}",
                   "--set", "vision.input_px=200")  # fmt: skip
    assert proc.returncode == 78, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "vision.input_px = 200" in lines[0], proc.stderr
