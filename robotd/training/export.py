"""ONNX export of the localization CNN, with a dynamic batch and the robotd metadata.

Uses torch's TorchScript-based exporter (``dynamo=False``): it needs no onnxscript and
gives a plain opset-17 graph that onnxruntime runs as is. The paper's softmax is part of
the graph (output ``probs``). The metadata (:mod:`robotd.vision.model_meta`) records the
input size, the line mark and the grid, so the run time draws exactly what was trained.

Needs torch and onnx (extra ``train``).
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import onnx
import torch

from robotd.angles import wrap_angle
from robotd.config import Config
from robotd.training.data import FrameSet
from robotd.training.model import PaperCnn, ProbabilityHead
from robotd.vision.model_meta import (
    INPUT_HEADING,
    INPUT_IMAGE,
    META_KEY,
    OUTPUT_PROBS,
    ModelMeta,
)

OPSET = 17


def export_onnx(net: PaperCnn, meta: ModelMeta, path: str | Path) -> Path:
    """Write ``net`` (with softmax) to ``path``; checks it with onnx.checker and returns it.

    Raises ValueError when ``meta`` does not describe ``net``'s input.
    """
    spec = net.spec
    if spec.input_px != meta.input_px or spec.n_classes != meta.n_classes:
        raise ValueError(
            f"network is {spec.input_px} px / {spec.n_classes} classes, metadata says "
            f"{meta.input_px} px / {meta.n_classes} classes"
        )
    if spec.heading_input != meta.encoding_spec.takes_heading_input:
        raise ValueError(f"encoding {meta.encoding!r} does not match the network's inputs")
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    plain = net.to(memory_format=torch.contiguous_format)  # type: ignore[call-overload]
    model = ProbabilityHead(plain).eval()
    image = torch.zeros(1, 3, spec.input_px, spec.input_px)
    names = [INPUT_IMAGE]
    args: tuple[torch.Tensor, ...] = (image,)
    if spec.heading_input:
        args = (image, torch.tensor([[1.0, 0.0]]))
        names.append(INPUT_HEADING)
    dynamic = {n: {0: "batch"} for n in [*names, OUTPUT_PROBS]}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the legacy exporter's deprecation notice
        torch.onnx.export(
            model,
            args,
            str(out),
            input_names=names,
            output_names=[OUTPUT_PROBS],
            dynamic_axes=dynamic,
            opset_version=OPSET,
            dynamo=False,
        )
    write_meta(out, meta)
    return out


def write_meta(path: str | Path, meta: ModelMeta) -> None:
    """(Re)write the ``robotd`` metadata of an ONNX file in place, checked."""
    out = Path(path)
    proto = onnx.load(str(out))
    del proto.metadata_props[:]
    entry = proto.metadata_props.add()
    entry.key, entry.value = META_KEY, meta.to_json()
    proto.producer_name = "robotd"
    proto.doc_string = (
        f"Dikairono et al. 2020 CNN, {meta.input_px}px, encoding {meta.encoding_spec.tag}, "
        f"{meta.grid_cols}x{meta.grid_rows} cells"
    )
    onnx.checker.check_model(proto)
    onnx.save(proto, str(out))


def calibrate_covariance(path: str | Path, frames: FrameSet, *, seed: int = 0) -> float:
    """Fit the model's covariance floor on ``frames`` (validation) and store it; returns it.

    Runs the exported file through the run-time code (heading encoding, onnxruntime) with
    the training's gyro-like heading noise, so the floor covers what the EKF will see.
    """
    from dataclasses import replace

    from robotd.vision.cnn import read_model_meta
    from robotd.vision.estimate import calibrate_floor

    meta = read_model_meta(Path(path))
    noise = math.radians(float(meta.trained.get("settings", {}).get("heading_noise_deg", 0.0)))
    rng = np.random.default_rng(seed)
    theta = wrap_angle(frames.theta + noise * rng.normal(size=len(frames)))
    probs = predict(Path(path), frames.images, theta)
    floor = calibrate_floor(probs, np.stack([frames.x, frames.y], axis=1), meta.grid)
    write_meta(path, replace(meta, cov_floor_m2=round(floor, 6)))
    return floor


def predict(path: Path, images: np.ndarray, theta: np.ndarray, batch: int = 256) -> np.ndarray:
    """Probabilities (N, n) of an exported model on pre-processed uint8 images (N, S, S, 3),
    each encoded with its heading ``theta`` exactly as at run time."""
    from robotd.vision.cnn import CnnLocalizer

    loc = CnnLocalizer.from_config(Config(), model_path=path, adopt_model=True)
    out = []
    for a in range(0, len(images), batch):
        b = min(a + batch, len(images))
        enc = np.stack([loc.encoding.apply(images[i], float(theta[i])) for i in range(a, b)])
        out.append(loc.run_prepared(enc, theta[a:b]))
    return np.concatenate(out)


def check_export(net: PaperCnn, path: str | Path, n: int = 2, seed: int = 0) -> float:
    """Max |p_torch - p_onnxruntime| on ``n`` random inputs (a batch, so the axis is dynamic)."""
    import onnxruntime as ort

    spec = net.spec
    rng = np.random.default_rng(seed)
    x = rng.random((n, 3, spec.input_px, spec.input_px), dtype=np.float32)
    feed = {INPUT_IMAGE: x}
    h = None
    if spec.heading_input:
        ang = rng.uniform(-np.pi, np.pi, n)
        h = np.stack([np.cos(ang), np.sin(ang)], 1).astype(np.float32)
        feed[INPUT_HEADING] = h
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    (p_ort,) = session.run(None, feed)
    with torch.no_grad():
        p_torch = ProbabilityHead(net).eval()(
            torch.from_numpy(x), torch.from_numpy(h) if h is not None else None
        )
    return float(np.abs(p_torch.numpy() - p_ort).max())
