"""The vision benchmark stages build and run once (timing is judged in `robotd bench`)."""

from __future__ import annotations

import numpy as np
import pytest

from robotd.bench import vision


def test_stage_names() -> None:
    names = [s.name for s in vision.stages()]
    assert names == [
        "vision.preprocess",
        "vision.compass",
        "vision.linefit",
        "vision.cnn.shipped",
        "vision.pipeline.shipped",
        "vision.cnn360.fp32",
        "vision.cnn360.int8",
    ]


def test_shipped_stages_run_once() -> None:
    if not vision.resolve_shipped().is_file():
        pytest.skip("no shipped model in models/ (run `robotd train`)")
    by_name = {s.name: s for s in vision.stages()}
    probs = by_name["vision.cnn.shipped"].setup()()
    assert probs.shape == (1, 108) and np.isclose(probs.sum(), 1.0, atol=1e-4)
    result = by_name["vision.pipeline.shipped"].setup()()
    assert 0 <= result.cell < 108
    lines = by_name["vision.linefit"].setup()()
    assert lines.compass is not None and lines.fix is not None  # a frame with lines, 0.15 m off
    facts = by_name["vision.cnn.shipped"].extra()
    assert facts["input_px"] >= 61
