"""FLOPs of one inference, counted from an ONNX graph's convolution and matrix shapes.

Only the layers that dominate a CNN are counted, as multiply-adds x 2 (FLOP):

* ``Conv`` / ``ConvInteger`` / ``QLinearConv``:
  2 · N · C_out · H_out · W_out · (C_in / group) · k_h · k_w;
* ``Gemm`` / ``QGemm``: 2 · M · N · K; ``MatMul`` / ``MatMulInteger`` / ``QLinearMatMul``:
  2 · batch · M · N · K.

Bias adds, ReLU, pooling and softmax are left out (under 1 % for the paper's network);
quantised operators count the same operations, so int8 and float32 runs of one network
are compared on one FLOP figure. Shapes come from onnx's shape inference with every
symbolic dimension (the dynamic batch) set to ``batch``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

CONV_OPS: Final = {"Conv": 1, "ConvInteger": 1, "QLinearConv": 3}  # op -> weight input index
GEMM_OPS: Final = {"Gemm": 1, "QGemm": 3}  # op -> B input index
MATMUL_OPS: Final = {"MatMul": (0, 1), "MatMulInteger": (0, 1), "QLinearMatMul": (0, 3)}


@dataclass(frozen=True)
class LayerFlops:
    """One counted node: its name, op type, output shape and FLOP."""

    name: str
    op: str
    out_shape: tuple[int, ...]
    flop: int


@dataclass(frozen=True)
class GraphFlops:
    """All counted nodes of a graph and their sum (FLOP for one call at ``batch``)."""

    batch: int
    layers: list[LayerFlops] = field(default_factory=list)

    @property
    def total(self) -> int:
        """FLOP of the counted layers."""
        return sum(layer.flop for layer in self.layers)

    def by_op(self) -> dict[str, int]:
        """FLOP per op type."""
        out: dict[str, int] = {}
        for layer in self.layers:
            out[layer.op] = out.get(layer.op, 0) + layer.flop
        return out


def _fix_batch(model: Any, batch: int) -> None:
    for vi in list(model.graph.input) + list(model.graph.output):
        for dim in vi.type.tensor_type.shape.dim:
            if dim.dim_param or not dim.HasField("dim_value"):
                dim.dim_value = batch


def _shapes(model: Any) -> dict[str, tuple[int, ...]]:
    """Every tensor's static shape after shape inference (unknown dims dropped)."""
    out: dict[str, tuple[int, ...]] = {}
    for init in model.graph.initializer:
        out[init.name] = tuple(int(d) for d in init.dims)
    g = model.graph
    for vi in list(g.input) + list(g.value_info) + list(g.output):
        dims = vi.type.tensor_type.shape.dim
        if dims and all(d.HasField("dim_value") for d in dims):
            out[vi.name] = tuple(int(d.dim_value) for d in dims)
    return out


def _toposort(model: Any) -> None:
    """Order the graph's nodes so each comes after its inputs' producers.

    onnx's shape inference walks the nodes in file order; some tools (onnxruntime's
    float16 converter) append nodes at the end, and then every later shape is unknown.
    """
    nodes = list(model.graph.node)
    known = {i.name for i in model.graph.input} | {i.name for i in model.graph.initializer}
    known.add("")  # an omitted optional input
    ordered: list[Any] = []
    while nodes:
        ready = [n for n in nodes if all(i in known for i in n.input)]
        if not ready:  # a cycle or an input from nowhere: leave the rest as they were
            ordered.extend(nodes)
            break
        for n in ready:
            ordered.append(n)
            known.update(n.output)
        taken = {id(n) for n in ready}
        nodes = [n for n in nodes if id(n) not in taken]
    del model.graph.node[:]
    model.graph.node.extend(ordered)


def _attr(node: Any, name: str, default: int) -> int:
    for a in node.attribute:
        if a.name == name:
            return int(a.i)
    return default


def count_flops(model_or_path: Any, batch: int = 1) -> GraphFlops:
    """Count a model's conv/gemm FLOP (see the module docstring).

    ``model_or_path``: an ``onnx.ModelProto`` or a path. Raises ValueError when a counted
    node's shapes cannot be inferred (the count would silently be too low otherwise).
    """
    import onnx

    if isinstance(model_or_path, str | Path):
        model = onnx.load(str(model_or_path))
    else:
        model = onnx.ModelProto()
        model.CopyFrom(model_or_path)
    _fix_batch(model, batch)
    # Stale value_info (the fp16 converter writes types without shapes) would block
    # inference from filling the shapes in: infer them all afresh.
    del model.graph.value_info[:]
    _toposort(model)
    model = onnx.shape_inference.infer_shapes(model)
    shapes = _shapes(model)
    result = GraphFlops(batch=batch)

    def need(node: Any, tensor: str) -> tuple[int, ...]:
        if tensor not in shapes:
            raise ValueError(
                f"no static shape for {tensor!r} (of {node.op_type} {node.name!r}); "
                "cannot count its FLOP"
            )
        return shapes[tensor]

    for node in model.graph.node:
        op = node.op_type
        if op in CONV_OPS:
            w = need(node, node.input[CONV_OPS[op]])
            y = need(node, node.output[0])
            # W is (C_out, C_in / group, k...): the group is already in its second dim
            macs = math.prod(y) * math.prod(w[1:])
            result.layers.append(LayerFlops(node.name, op, y, 2 * macs))
        elif op in GEMM_OPS:
            # from the input shapes: QGemm (com.microsoft) has no onnx shape inference
            a = need(node, node.input[0])
            b = need(node, node.input[GEMM_OPS[op]])
            m = a[1] if _attr(node, "transA", 0) else a[0]
            k = a[0] if _attr(node, "transA", 0) else a[1]
            n = b[0] if _attr(node, "transB", 0) else b[1]
            shapes.setdefault(node.output[0], (m, n))  # for a QGemm that follows
            result.layers.append(LayerFlops(node.name, op, (m, n), 2 * m * n * k))
        elif op in MATMUL_OPS:
            ia, _ = MATMUL_OPS[op]
            a = need(node, node.input[ia])
            y = need(node, node.output[0])
            result.layers.append(LayerFlops(node.name, op, y, 2 * math.prod(y) * a[-1]))
    return result
