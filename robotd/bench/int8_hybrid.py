"""The ``int8-hybrid`` variant: int8 everywhere except the first convolution.

Why this shape, measured with onnxruntime's profiler on the paper's 360x360 network
(2 threads, AMX/VNNI machine):

* quantising only Conv/Gemm (the quantiser's default) leaves every Relu in float32
  between a DequantizeLinear and a QuantizeLinear over the 357x357x32 map: those two
  cost ~2.8 ms of ~7, more than int8 saves. Quantising Relu and MaxPool too
  (:func:`quantize_fused`) keeps the tensors uint8 from end to end;
* the first convolution sees only 3 input channels (K = 3 x 4 x 4 = 48): its int8 kernel
  took 3.0-3.3 ms where float32 NCHWc takes 1.8-1.9 ms, so :func:`first_conv_float` puts
  the float32 Conv -> Relu -> MaxPool back in front and quantises the pooled map (4x
  smaller than the conv's output) with the scale the int8 graph already uses there;
* onnxruntime would then move that QuantizeLinear in front of the MaxPool (a uint8 NCHW
  pool, 7 ms): :mod:`robotd.vision.ort_session` disables that rewrite for every session.

Accuracy is judged the usual way: ``robotd eval --model`` on fresh seeds.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import numpy as np

PLAIN_OPS = ("Conv", "Gemm", "MatMul")  # the quantiser's usual choice
FUSED_OPS = (*PLAIN_OPS, "Relu", "MaxPool")  # no float island between the convolutions


def quantize(
    src: Path, dst: Path, reader: Any, *, qdq: bool = False, ops: tuple[str, ...] = PLAIN_OPS
) -> Path:
    """Static int8 of ``src``: per-channel s8 weights, min-max calibration on ``reader``
    (an onnxruntime ``CalibrationDataReader``); QOperator with u8 activations, or QDQ with
    s8 activations (QDQ with unsigned ones left Dequantize/Quantize pairs around every
    pool on onnxruntime 1.32, 20 % slower than float32; signed ones fuse cleanly)."""
    from onnxruntime.quantization import (
        CalibrationMethod,
        QuantFormat,
        QuantType,
        quant_pre_process,
        quantize_static,
    )

    with tempfile.TemporaryDirectory(prefix="robotd-quant-") as tmp:
        pre = Path(tmp) / "pre.onnx"
        # shape inference first: without it the quantiser cannot fuse Relu into QLinearConv
        quant_pre_process(str(src), str(pre), skip_symbolic_shape=True)
        quantize_static(
            str(pre),
            str(dst),
            reader,
            quant_format=QuantFormat.QDQ if qdq else QuantFormat.QOperator,
            per_channel=True,
            activation_type=QuantType.QInt8 if qdq else QuantType.QUInt8,
            weight_type=QuantType.QInt8,
            calibrate_method=CalibrationMethod.MinMax,
            op_types_to_quantize=list(ops),
        )
    return dst


def quantize_fused(src: Path, dst: Path, reader: Any) -> Path:
    """:func:`quantize` (QOperator) with Relu and MaxPool quantised too."""
    return quantize(src, dst, reader, ops=FUSED_OPS)


def first_conv_float(int8_path: Path, fp32_path: Path, dst: Path) -> Path:
    """Replace the int8 graph's QuantizeLinear -> QLinearConv -> MaxPool head by float32.

    The float32 Conv takes its weights and bias from ``fp32_path`` (the model the int8
    one was made from); the pooled map is quantised with the scale and zero point the
    int8 graph gives the first convolution's output (a max pool keeps the scale), so the
    rest of the graph is untouched. Raises ValueError if the graphs do not start that way.
    """
    import onnx
    from onnx import helper

    q = onnx.load(str(int8_path))
    f = onnx.load(str(fp32_path))
    head = list(q.graph.node[:3])
    if [n.op_type for n in head] != ["QuantizeLinear", "QLinearConv", "MaxPool"]:
        raise ValueError(
            f"{int8_path} does not start QuantizeLinear -> QLinearConv -> MaxPool "
            f"(found {[n.op_type for n in head]}); make it with quantize_fused()"
        )
    fconv = next(n for n in f.graph.node if n.op_type == "Conv")
    frelu = next(n for n in f.graph.node if n.op_type == "Relu")
    if frelu.input[0] != fconv.output[0]:
        raise ValueError(f"{fp32_path}: the first Conv is not followed by a Relu")
    qin, qconv, pool = head
    out_scale, out_zero = qconv.input[6], qconv.input[7]

    def attrs(node: Any) -> dict[str, Any]:
        return {a.name: helper.get_attribute_value(a) for a in node.attribute}

    image = qin.input[0]
    new = [
        helper.make_node(
            "Conv", [image, *fconv.input[1:3]], ["conv0_f32"], "conv0_f32", **attrs(fconv)
        ),
        helper.make_node("Relu", ["conv0_f32"], ["relu0_f32"], "relu0_f32"),
        helper.make_node("MaxPool", ["relu0_f32"], ["pool0_f32"], "pool0_f32", **attrs(pool)),
        helper.make_node(
            "QuantizeLinear", ["pool0_f32", out_scale, out_zero], [pool.output[0]], "pool0_q"
        ),
    ]
    del q.graph.node[:3]
    for i, node in enumerate(new):
        q.graph.node.insert(i, node)
    floats = {i.name: i for i in f.graph.initializer}
    q.graph.initializer.extend(floats[name] for name in fconv.input[1:3] if name in floats)
    used = {name for node in q.graph.node for name in node.input}
    kept = [i for i in q.graph.initializer if i.name in used]
    del q.graph.initializer[:]
    q.graph.initializer.extend(kept)
    onnx.checker.check_model(q)
    onnx.save(q, str(dst))
    return dst


class FeedReader:
    """onnxruntime ``CalibrationDataReader`` protocol over a list of feeds."""

    def __init__(self, feeds: list[dict[str, np.ndarray]]) -> None:
        self._it = iter(feeds)

    def get_next(self) -> dict[str, np.ndarray] | None:
        return next(self._it, None)


def make_int8_hybrid(src: Path, dst: Path, feeds: list[dict[str, np.ndarray]]) -> Path:
    """``quantize_fused`` then ``first_conv_float``: the int8-hybrid variant of ``src``."""
    with tempfile.TemporaryDirectory(prefix="robotd-hybrid-") as tmp:
        fused = quantize_fused(src, Path(tmp) / "fused.onnx", FeedReader(feeds))
        return first_conv_float(fused, src, dst)
