"""Benchmark stages of the CNN localizer (target: p99 <= 10 ms for the 360x360 network).

* ``vision.preprocess``: paper 3.1 on a rendered 640x360 frame -> the shipped model's input;
* ``vision.compass``: the field-line compass (robotd.vision.compass) on the same frame;
* ``vision.linefit``: the line fit's position (robotd.vision.linefit) on the same frame,
  with the compass sharing its top-down warp, from a prior 0.15 m off, as the daemon runs
  them together;
* ``vision.cnn.shipped``: onnxruntime on the shipped model (config threads), one frame;
* ``vision.pipeline.shipped``: ``CnnLocalizer.infer`` end to end (pre-processing, heading
  encoding, onnxruntime, probabilities -> position);
* ``vision.cnn360.fp32`` / ``vision.cnn360.int8``: the paper's architecture at 360x360
  (section 3.4), 2 onnxruntime threads, one frame. It is *untrained* (random weights,
  seed 0; timing does not depend on the weights), exported here with torch into a cache
  folder; the int8 file is onnxruntime's static QDQ quantisation of it, calibrated on
  random inputs — for timing only, not a model to localize with.

Needs the shipped model (models/robotd-cnn.onnx); the 360 stages need torch (extra
``train``) the first time, to export.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from robotd.bench.core import Stage
from robotd.config import Config
from robotd.vision.ort_session import open_cpu_session

PAPER_PX = 360
CACHE = Path(os.environ.get("ROBOTD_BENCH_CACHE", Path(tempfile.gettempdir()) / "robotd-bench"))


FRAME_POSE = (2.0, 3.0, 0.7)  # where the benchmark's frame is rendered (m, m, rad)


def _frame(cfg: Config) -> np.ndarray:
    """One rendered omni frame (the simulator; a flat green disc if it is absent)."""
    try:
        from robotd.sim.omni import OmniRenderer

        x, y, th = FRAME_POSE
        return OmniRenderer(cfg, seed=99).render(x, y, th, rng=np.random.default_rng(1))
    except ImportError:
        import cv2

        img = np.zeros((cfg.camera.height, cfg.camera.width, 3), np.uint8)
        cv2.circle(img, (cfg.camera.width // 2, cfg.camera.height // 2), 175, (40, 160, 40), -1)
        return img


def paper360_fp32() -> Path:
    """The untrained 360x360 paper network as ONNX (exported once into the cache)."""
    path = CACHE / "paper360-untrained-fp32.onnx"
    if path.exists():
        return path
    import torch

    from robotd.training.export import export_onnx
    from robotd.training.model import ArchSpec, PaperCnn
    from robotd.vision.model_meta import ModelMeta

    torch.manual_seed(0)
    net = PaperCnn(ArchSpec(input_px=PAPER_PX)).eval()
    meta = ModelMeta(input_px=PAPER_PX, trained={"note": "untrained, for timing only"})
    tmp = export_onnx(net, meta, path.with_suffix(".tmp.onnx"))
    tmp.replace(path)
    return path


def _random_feeds(n: int = 8) -> list[dict[str, np.ndarray]]:
    rng = np.random.default_rng(0)
    return [{"image": rng.random((1, 3, PAPER_PX, PAPER_PX), dtype=np.float32)} for _ in range(n)]


def paper360_int8() -> Path:
    """Static int8 of :func:`paper360_fp32` (Relu/MaxPool fused), random calibration.

    See :mod:`robotd.bench.int8_hybrid` for why Relu and MaxPool are quantised too.
    """
    path = CACHE / "paper360-untrained-int8-fused.onnx"
    if not path.exists():
        from robotd.bench.int8_hybrid import FeedReader, quantize_fused

        tmp = path.with_suffix(".tmp.onnx")
        quantize_fused(paper360_fp32(), tmp, FeedReader(_random_feeds()))
        tmp.replace(path)
    return path


def paper360_int8_hybrid() -> Path:
    """:func:`paper360_int8` with its first convolution back in float32 (int8-hybrid)."""
    path = CACHE / "paper360-untrained-int8-hybrid.onnx"
    if not path.exists():
        from robotd.bench.int8_hybrid import first_conv_float

        tmp = path.with_suffix(".tmp.onnx")
        first_conv_float(paper360_int8(), paper360_fp32(), tmp)
        tmp.replace(path)
    return path


def _cnn360(which: Callable[[], Path]) -> Callable[[], Callable[[], Any]]:
    def setup() -> Callable[[], Any]:
        session = open_cpu_session(which(), threads=2)
        x = np.random.default_rng(0).random((1, 3, PAPER_PX, PAPER_PX), dtype=np.float32)
        return lambda: session.run(None, {"image": x})

    return setup


def resolve_shipped() -> Path:
    """Where the configured (shipped) model file is."""
    from robotd.vision.cnn import resolve_model_path

    return resolve_model_path(Config().vision.model)


def _localizer() -> Any:
    from robotd.vision.cnn import CnnLocalizer

    return CnnLocalizer.from_config(Config(), adopt_model=True)


def _preprocess() -> Callable[[], Any]:
    loc = _localizer()
    frame = _frame(Config())
    return lambda: loc.preprocessor.run(frame)


def _compass() -> Callable[[], Any]:
    from robotd.vision.compass import LineCompass

    cfg = Config()
    compass, frame = LineCompass.from_config(cfg), _frame(cfg)
    return lambda: compass.measure(frame)


def _linefit() -> Callable[[], Any]:
    from robotd.vision.linefit import FieldLines

    cfg = Config()
    lines, frame = FieldLines.from_config(cfg), _frame(cfg)
    assert lines is not None  # both are on by default
    x, y, th = FRAME_POSE
    return lambda: lines.read(frame, (x + 0.1, y - 0.11, th))


def _cnn_shipped() -> Callable[[], Any]:
    loc = _localizer()
    img, _ = loc.prepare(_frame(Config()), 0.7)
    batch = img[None]
    return lambda: loc.run_prepared(batch, [0.7])


def _pipeline() -> Callable[[], Any]:
    loc = _localizer()
    frame = _frame(Config())
    return lambda: loc.infer(frame, 0.7)


def _shipped_facts() -> dict[str, Any]:
    loc = _localizer()
    return {"input_px": loc.meta.input_px, "encoding": loc.encoding.tag}


def stages() -> list[Stage]:
    """The vision stages (see the module docstring)."""
    return [
        Stage("vision.preprocess", _preprocess, n=300, warmup=10),
        Stage("vision.compass", _compass, n=300, warmup=10),
        Stage("vision.linefit", _linefit, n=300, warmup=10),
        Stage("vision.cnn.shipped", _cnn_shipped, n=500, warmup=20, extra=_shipped_facts),
        Stage("vision.pipeline.shipped", _pipeline, n=300, warmup=10),
        Stage(
            "vision.cnn360.fp32",
            _cnn360(paper360_fp32),
            n=100,  # 40-90 ms a call on the loaded 2-core machine: keeps `robotd bench` < 5 min
            warmup=5,
            extra=lambda: {"threads": 2, "weights": "untrained", "input_px": PAPER_PX},
        ),
        Stage(
            "vision.cnn360.int8",
            _cnn360(paper360_int8),
            n=100,
            warmup=5,
            extra=lambda: {"threads": 2, "weights": "untrained", "quant": "static QOperator"},
        ),
    ]
