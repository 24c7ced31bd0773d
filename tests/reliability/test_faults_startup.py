"""Faults that must stop the daemon before it serves: a bad config, a missing or wrong
model on the robot, a command socket opened to the network without keys. Each refuses to
start with ONE line naming the problem and exit status 78 (EX_CONFIG, which the unit's
RestartPreventExitStatus= keeps systemd from retrying). And the one model fault that must
not: `robotd sim` without its model runs on, on odometry and gyro, and health says why."""

from __future__ import annotations

import asyncio
import json
import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.host_stalls import HOST_STALL_S
from tests.reliability.inject import SAMPLE_S
from tests.reliability.rig import MOVING_RAD_S, running_daemon, until
from tests.reliability.rows import NA, REFUSES, RUNS, record

REPO = Path(__file__).resolve().parents[2]
SYSTEMD_TOML = REPO / "systemd" / "robotd.toml"
EX_CONFIG = 78


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _robotd(*args: str) -> tuple[subprocess.CompletedProcess[str], float]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROBOTD_")}
    t0 = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-m", "robotd.cli", *args],
        capture_output=True, text=True, timeout=60, check=False, env=env, cwd=REPO,
    )  # fmt: skip
    return proc, time.monotonic() - t0


def _refuses(row_id: str, test: str, *args: str, expect: str) -> None:
    proc, took = _robotd(*args)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == EX_CONFIG, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr, proc.stderr
    assert lines and "configuration error" in lines[-1] and expect in lines[-1], lines
    if args[0] == "run":  # what systemd runs: the journal gets exactly one line
        assert len(lines) == 1, lines
    assert "READY=1" not in proc.stdout
    record(
        row_id, outcome=REFUSES if proc.returncode == EX_CONFIG else f"exit {proc.returncode}",
        health=NA, motors="never started", resumed=NA, detect_s=took, said=lines[-1],
        test=f"{__name__}::{test}",
    )  # fmt: skip


def _run_args(*sets: str) -> list[str]:
    # The robot's own config, kept off the network: nothing here may bind a real interface.
    out = ["run", "--config", str(SYSTEMD_TOML),
           "--set", f"net.pub_endpoint=tcp://127.0.0.1:{_free_port()}", "--duration", "3"]  # fmt: skip
    for s in sets:
        out += ["--set", s]
    return out


def test_model_missing(tmp_path: Path) -> None:
    missing = tmp_path / "no-such-model.onnx"
    _refuses("model-missing", "test_model_missing", *_run_args(f"vision.model={missing}"),
             expect="model missing")  # fmt: skip


def _onnx_with_input(path: Path, px: int, meta_px: int) -> Path:
    onnx = pytest.importorskip("onnx", reason="pip install onnx (train extra) to build a model")
    import numpy as np
    from onnx import TensorProto, helper, numpy_helper

    from robotd.vision.model_meta import META_KEY, ModelMeta

    w = numpy_helper.from_array(np.zeros((3, 108), np.float32), "w")
    nodes = [
        helper.make_node("GlobalAveragePool", ["image"], ["g"]),
        helper.make_node("Flatten", ["g"], ["f"]),
        helper.make_node("MatMul", ["f", "w"], ["z"]),
        helper.make_node("Softmax", ["z"], ["probs"], axis=1),
    ]
    graph = helper.make_graph(
        nodes, "wrong-shape",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, ["N", 3, px, px])],
        [helper.make_tensor_value_info("probs", TensorProto.FLOAT, ["N", 108])],
        initializer=[w],
    )  # fmt: skip
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    entry = model.metadata_props.add()
    entry.key, entry.value = META_KEY, ModelMeta(input_px=meta_px, encoding="derotate").to_json()
    onnx.save(model, str(path))
    return path


def test_model_of_the_wrong_shape(tmp_path: Path) -> None:
    model = _onnx_with_input(tmp_path / "wrong.onnx", px=64, meta_px=96)
    _refuses("model-wrong-shape", "test_model_of_the_wrong_shape",
             *_run_args(f"vision.model={model}"), expect="has shape")  # fmt: skip


def test_model_file_is_not_onnx(tmp_path: Path) -> None:
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(os.urandom(4096))
    _refuses("model-garbage", "test_model_file_is_not_onnx", *_run_args(f"vision.model={junk}"),
             expect="cannot load")  # fmt: skip


@pytest.mark.parametrize(
    ("row_id", "text", "expect"),
    [
        ("config-syntax", "[control\nrate_hz = 100\n", "TOML"),
        ("config-unknown-key", "[control]\nrate_hx = 100.0\n", "rate_hz"),
        ("config-wrong-type", '[control]\nrate_hz = "fast"\n', "rate_hz"),
        ("config-out-of-range", "[control]\nrate_hz = 5.0\n", ">= 10"),
    ],
)
def test_invalid_config(tmp_path: Path, row_id: str, text: str, expect: str) -> None:
    bad = tmp_path / "robotd.toml"
    bad.write_text(text)
    _refuses(row_id, f"test_invalid_config[{row_id}]", "sim", "--config", str(bad),
             "--duration", "3", expect=expect)  # fmt: skip


def test_command_socket_on_the_network_without_keys() -> None:
    _refuses(
        "cmd-network-no-keys", "test_command_socket_on_the_network_without_keys",
        *_run_args("vision.method=none", f"net.cmd_endpoint=tcp://*:{_free_port()}"),
        expect="CURVE keys are required",
    )  # fmt: skip


async def test_sim_without_its_model_runs_on(tmp_path: Path) -> None:
    missing = tmp_path / "gone.onnx"
    async with running_daemon(tmp_path, missing) as rig:
        t0 = time.monotonic()
        await until(lambda: rig.component("vision")["state"] == "failed", what="vision failed")
        detect = time.monotonic() - t0
        said = str(rig.component("vision")["reason"])
        await rig.drive()
        await until(rig.moving, what="turning without vision")
        for _attempt in range(3):  # again only after a host stall, as measure_row does
            samples = moving = 0
            t_start = time.monotonic()
            t_end = t_start + 2.0
            while time.monotonic() < t_end:
                samples += 1
                moving += rig.wheels() > MOVING_RAD_S
                await asyncio.sleep(SAMPLE_S)
            if moving >= 0.8 * samples or rig.host.longest_s(t_start) < HOST_STALL_S:
                break
        others = {k: v["state"] for k, v in rig.health()["components"].items() if k != "vision"}
        sigma = math.sqrt(max(rig.daemon.ekf.estimate().cov3[0][0], 0.0))
    assert "model missing" in said and "robotd train" in said
    assert set(others.values()) == {"ok"}, others
    record(
        "model-missing-sim", outcome=RUNS, health="vision failed",
        motors="keep turning (odometry + gyro)" if moving >= 0.8 * samples else "stopped",
        resumed=NA, detect_s=detect, said=said, test=f"{__name__}::test_sim_without_its_model_runs_on",
        sigma_x_after_m=round(sigma, 3), other_components=json.dumps(others, sort_keys=True),
    )  # fmt: skip
