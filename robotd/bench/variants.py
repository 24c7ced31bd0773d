"""Faster variants of a localization model: int8 (static, dynamic) and fp16.

Each variant is a plain ONNX file with the same inputs, outputs and ``robotd`` metadata
as its source (the run time loads it like any model), plus a ``variant`` entry in the
metadata's ``trained`` facts saying how it was made:

* ``int8-static``: :func:`onnxruntime.quantization.quantize_static`, QOperator format
  (QLinearConv / QGemm in the file), per-channel signed int8 weights, unsigned int8
  activations, calibrated (min-max) on frames rendered by the simulator and prepared by
  the *run-time* pipeline (:meth:`CnnLocalizer.prepare`), from a seed that neither
  training nor evaluation uses;
* ``int8-qdq``: the same in QDQ format with signed activations (onnxruntime fuses each
  DequantizeLinear -> Conv -> QuantizeLinear into a QLinearConv at load time).
* ``int8-hybrid``: int8 with Relu/MaxPool quantised too and the first convolution left
  in float32 (:mod:`robotd.bench.int8_hybrid` says why, with the profile).
* ``int8-dynamic``: :func:`onnxruntime.quantization.quantize_dynamic` (weights int8,
  activation scales computed per call): no calibration, but ConvInteger is slow on CPU.
* ``fp16``: weights and activations float16, float32 inputs and outputs kept
  (``keep_io_types``), via onnxruntime's float16 converter.

Whether a variant is worth shipping is decided by ``robotd eval`` (accuracy on fresh
seeds) and the benchmark (``robotd bench --area cnn``), never here.

Run ``python -m robotd.bench.variants MODEL --out DIR`` to write them all.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any, Final

import numpy as np

from robotd.bench.int8_hybrid import FeedReader, make_int8_hybrid, quantize
from robotd.config import Config
from robotd.vision.model_meta import INPUT_HEADING, INPUT_IMAGE, META_KEY

CALIBRATION_SEED: Final = 31337  # not a training (1) or evaluation seed used in this project
CALIBRATION_FRAMES: Final = 256
BENCH_CALIBRATION_FRAMES: Final = 64  # a cache miss in `robotd bench` must stay quick
VARIANTS: Final = ("int8-static", "int8-qdq", "int8-hybrid", "int8-dynamic", "fp16")


def calibration_inputs(
    model: Path, n: int = CALIBRATION_FRAMES, seed: int = CALIBRATION_SEED
) -> list[dict[str, np.ndarray]]:
    """``n`` model feeds made like the daemon makes them: render -> prepare -> float input."""
    from robotd.training.data import omni_renderer, sample_scenes
    from robotd.vision.cnn import CnnLocalizer
    from robotd.vision.linemark import heading_features

    cfg = Config()
    loc = CnnLocalizer.from_config(cfg, model_path=model, adopt_model=True)
    rng = np.random.default_rng(seed)
    render = omni_renderer(cfg, seed)
    feeds: list[dict[str, np.ndarray]] = []
    for sc in sample_scenes(rng, n, loc.meta.grid, cfg.sim.opponents):
        frame = render(sc.x, sc.y, sc.theta, obstacles=sc.obstacles, ball=sc.ball, rng=rng)
        img, _ = loc.prepare(frame, sc.theta)
        x = img.transpose(2, 0, 1)[None].astype(np.float32) * np.float32(1.0 / 255.0)
        feed = {INPUT_IMAGE: x}
        if loc.encoding.takes_heading_input:
            feed[INPUT_HEADING] = heading_features([sc.theta])
        feeds.append(feed)
    return feeds


def _copy_meta(src: Path, dst: Path, variant: str) -> None:
    """Put the source's robotd metadata (plus the variant) on the written variant."""
    import onnx

    meta = json.loads(_meta_json(src))
    meta.setdefault("trained", {})["variant"] = variant
    meta["trained"]["variant_of"] = src.name
    proto = onnx.load(str(dst))
    del proto.metadata_props[:]
    entry = proto.metadata_props.add()
    entry.key, entry.value = META_KEY, json.dumps(meta, sort_keys=True)
    onnx.save(proto, str(dst))


def _meta_json(path: Path) -> str:
    import onnx

    for p in onnx.load(str(path), load_external_data=False).metadata_props:
        if p.key == META_KEY:
            return str(p.value)
    raise ValueError(f"{path} has no '{META_KEY}' metadata (not a robotd model)")


def _quantize_static(
    src: Path, dst: Path, feeds: list[dict[str, np.ndarray]], *, qdq: bool
) -> None:
    quantize(src, dst, FeedReader(feeds), qdq=qdq)


def make_int8_static(src: Path, dst: Path, feeds: list[dict[str, np.ndarray]]) -> Path:
    """Static int8 of ``src``, QOperator format (QLinearConv), calibrated on ``feeds``."""
    _quantize_static(src, dst, feeds, qdq=False)
    _copy_meta(src, dst, "int8-static (QOperator, per-channel s8 weights, u8 activations)")
    return dst


def make_int8_qdq(src: Path, dst: Path, feeds: list[dict[str, np.ndarray]]) -> Path:
    """Static int8 of ``src``, QDQ format (signed activations), calibrated on ``feeds``."""
    _quantize_static(src, dst, feeds, qdq=True)
    _copy_meta(src, dst, "int8-qdq (QDQ, per-channel s8 weights, s8 activations)")
    return dst


def make_int8_dynamic(src: Path, dst: Path) -> Path:
    """Dynamic int8 of ``src`` (weights int8, activations quantised per call)."""
    from onnxruntime.quantization import QuantType, quantize_dynamic

    quantize_dynamic(str(src), str(dst), weight_type=QuantType.QInt8)
    _copy_meta(src, dst, "int8-dynamic")
    return dst


def make_fp16(src: Path, dst: Path) -> Path:
    """float16 weights and activations, float32 inputs/outputs kept."""
    import onnx
    from onnxruntime.transformers.float16 import convert_float_to_float16

    model = convert_float_to_float16(onnx.load(str(src)), keep_io_types=True)
    onnx.save(model, str(dst))
    _copy_meta(src, dst, "fp16 (keep_io_types)")
    return dst


def make_variants(src: Path, out: Path, which: tuple[str, ...] = VARIANTS) -> dict[str, Path]:
    """Write the chosen variants of ``src`` into ``out`` as ``<stem>-<variant>.onnx``."""
    out.mkdir(parents=True, exist_ok=True)
    made: dict[str, Path] = {}
    feeds: list[dict[str, np.ndarray]] = []
    for v in which:
        if v.startswith("int8-") and v != "int8-dynamic" and not feeds:
            feeds = calibration_inputs(src)
        dst = out / f"{src.stem}-{v}.onnx"
        if v == "int8-static":
            made[v] = make_int8_static(src, dst, feeds)
        elif v == "int8-qdq":
            made[v] = make_int8_qdq(src, dst, feeds)
        elif v == "int8-hybrid":
            made[v] = make_int8_hybrid(src, dst, feeds)
            _copy_meta(src, dst, "int8-hybrid (first conv float32, then u8 activations)")
        elif v == "int8-dynamic":
            made[v] = make_int8_dynamic(src, dst)
        elif v == "fp16":
            made[v] = make_fp16(src, dst)
        else:
            raise ValueError(f"variant {v!r} unknown; choose from {VARIANTS}")
    return made


def max_prob_difference(a: Path, b: Path, feeds: list[dict[str, np.ndarray]]) -> dict[str, Any]:
    """How far ``b``'s probabilities are from ``a``'s on ``feeds``: max |dp|, arg-max agreement."""
    import onnxruntime as ort

    sa = ort.InferenceSession(str(a), providers=["CPUExecutionProvider"])
    sb = ort.InferenceSession(str(b), providers=["CPUExecutionProvider"])
    worst, agree = 0.0, 0
    for feed in feeds:
        (pa,) = sa.run(None, feed)
        (pb,) = sb.run(None, feed)
        worst = max(worst, float(np.abs(pa - pb).max()))
        agree += int(np.argmax(pa) == np.argmax(pb))
    return {"max_abs_dp": worst, "argmax_agreement": agree / max(len(feeds), 1)}


def main(argv: list[str] | None = None) -> int:
    """``python -m robotd.bench.variants MODEL --out DIR [--variant V ...]``."""
    ap = argparse.ArgumentParser(prog="python -m robotd.bench.variants", description=__doc__)
    ap.add_argument("model", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--variant", action="append", choices=VARIANTS)
    args = ap.parse_args(argv)
    made = make_variants(args.model, args.out, tuple(args.variant or VARIANTS))
    check = calibration_inputs(args.model, n=64, seed=CALIBRATION_SEED + 1)
    for name, path in made.items():
        diff = max_prob_difference(args.model, path, check)
        kb = math.ceil(path.stat().st_size / 1024)
        print(f"{name}: {path} ({kb} KiB) {json.dumps(diff)}", file=sys.stdout)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
