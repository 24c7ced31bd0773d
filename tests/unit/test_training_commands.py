"""`robotd train` and `robotd eval` end to end on a tiny budget (renderer + torch + onnxruntime)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("torch", reason="needs the train extra (torch)")
pytest.importorskip("robotd.sim.omni", reason="needs the simulator's omni renderer")

from robotd.cli import main

pytestmark = pytest.mark.slow  # renders frames and trains: ~10 s on an idle machine
from robotd.vision.cnn import read_model_meta  # noqa: E402


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("train")
    out = root / "tiny.onnx"
    rc = main(
        [
            "train",
            "--frames", "40", "--data-seed", "3", "--cache-dir", str(root / "cache"),
            "--workers", "1", "--input-px", "61", "--encoding", "linemark",
            "--line-mark", "10", "80", "--epochs", "1", "--threads", "1",
            "--out", str(out), "--work-dir", str(root / "run"),
        ]
    )  # fmt: skip
    assert rc == 0
    return out, root


def test_train_writes_a_described_model(tiny_model: tuple[Path, Path]) -> None:
    out, root = tiny_model
    meta = read_model_meta(out)
    assert meta.input_px == 61 and meta.encoding == "linemark"
    assert (meta.line_mark_width_px, meta.line_mark_length_px) == (10.0, 80.0)
    assert meta.trained["data"]["data_seed"] == 3 and meta.trained["data"]["n"] == 40
    assert meta.trained["epochs"] == 1 and meta.trained["n_val"] == 4
    assert (root / "run" / "checkpoint.pt").exists()
    assert list((root / "cache" / "seed3").glob("chunk000_61px.npz"))


def test_eval_json_last_line(tiny_model: tuple[Path, Path], capsys, tmp_path: Path) -> None:
    out, _ = tiny_model
    heat = tmp_path / "heat.png"
    rc = main(
        ["eval", "--model", str(out), "--sim", "12", "--seed", "11", "--json",
         "--heatmap", str(heat)]
    )  # fmt: skip
    assert rc == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    result = json.loads(last)
    assert {"accuracy", "mean_error_m", "n"} <= set(result) and result["n"] == 12
    assert 0.0 <= result["accuracy"] <= 1.0 and result["mean_error_m"] > 0
    assert result["encoding"] == "lm10x80" and heat.exists()


def test_eval_refuses_only_a_training_renderer_seed(tiny_model: tuple[Path, Path], capsys) -> None:
    from robotd.training.data import chunk_seed

    out, _ = tiny_model
    assert main(["eval", "--model", str(out), "--sim", "4", "--seed", str(chunk_seed(3, 0))]) == 78
    assert "renderer seed of the model's training data" in capsys.readouterr().err
    # The data seed itself names other streams (default_rng(3) vs default_rng([3, k])).
    assert main(["eval", "--model", str(out), "--sim", "4", "--seed", "3"]) == 0


def test_contact_scenes_in_eval_and_a_bad_fraction(tiny_model: tuple[Path, Path], capsys) -> None:
    out, root = tiny_model
    rc = main(
        ["eval", "--model", str(out), "--sim", "6", "--seed", "12", "--contact-p", "1", "--json"]
    )
    assert rc == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["contact_p"] == 1.0
    bad = [
        ["eval", "--model", str(out), "--sim", "4", "--contact-p", "1.5"],
        ["train", "--frames", "40", "--cache-dir", str(root / "c"), "--contact-p", "1.5"],
    ]
    for cmd in bad:
        assert main(cmd) == 78
        assert "--contact-p 1.5: a fraction of scenes, 0..1" in capsys.readouterr().err
