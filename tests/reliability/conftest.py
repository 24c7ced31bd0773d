"""Fixtures of the reliability suite: the CNN model the daemon runs, the fault-row recorder."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SHIPPED_MODEL = REPO / "models" / "robotd-cnn.onnx"


@pytest.fixture(scope="session")
def cnn_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The shipped model if there is one, else an untrained paper CNN exported for the test.

    The fault tests need a model that loads and matches the config (so the baseline is a
    healthy daemon); they never judge its accuracy.
    """
    if SHIPPED_MODEL.is_file():
        return SHIPPED_MODEL
    torch = pytest.importorskip("torch", reason="no shipped model and no torch to export one")
    pytest.importorskip("onnx", reason="no shipped model and no onnx to export one")
    from robotd.config import Config
    from robotd.training.export import export_onnx
    from robotd.training.model import ArchSpec, PaperCnn
    from robotd.vision.model_meta import ModelMeta

    v = Config().vision
    torch.manual_seed(0)
    net = PaperCnn(ArchSpec(input_px=v.input_px)).eval()
    meta = ModelMeta(
        input_px=v.input_px,
        line_mark_width_px=float(v.line_mark_width_px),
        line_mark_length_px=float(v.line_mark_length_px),
        ip_px=v.ip_px,
        trained={"note": "untrained, made by tests/reliability for fault injection"},
    )
    return export_onnx(net, meta, tmp_path_factory.mktemp("model") / "untrained.onnx")
