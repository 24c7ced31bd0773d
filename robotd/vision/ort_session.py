"""One place for how robotd opens an onnxruntime CPU session (run time and benchmark).

Choices, each measured with ``robotd bench --area cnn`` on the 2-core dev machine:

* graph optimisation ``all`` (NCHWc layouts, fused activations): 1.8-2x faster than
  ``basic`` or ``off`` for both the shipped and the paper's 360x360 network;
* no spinning: a spinning 2-thread pool burnt ~20x the CPU per frame between camera
  frames for no gain in latency;
* the ``QDQPropagationTransformer`` disabled: it moves a QuantizeLinear in front of a
  MaxPool, which turns a float32 NCHWc MaxPool (0.5 ms on the 360 network) into a uint8
  NCHW one (7 ms). It changes nothing for float32 models and for QOperator int8 models
  whose pools are already uint8; it matters for the ``int8-hybrid`` variant
  (``robotd.bench.int8_hybrid``), whose first convolution stays float32.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Final

DISABLED_OPTIMIZERS: Final = ("QDQPropagationTransformer",)
GRAPH_LEVELS: Final = ("off", "basic", "extended", "all")


def open_cpu_session(
    path: Path | str,
    *,
    threads: int = 1,
    opt: str = "all",
    spin: bool = False,
    parallel: bool = False,
) -> Any:
    """An ``onnxruntime.InferenceSession`` on the CPU provider.

    ``threads``: intra-op threads; ``opt``: graph optimisation level, one of
    :data:`GRAPH_LEVELS`; ``spin``: let idle pool threads spin; ``parallel``: the
    parallel executor with 2 inter-op threads. Raises whatever onnxruntime raises for an
    unreadable model (callers wrap it in their own error).
    """
    import onnxruntime as ort

    if opt not in GRAPH_LEVELS:
        raise ValueError(f"graph optimisation level {opt!r} unknown; choose from {GRAPH_LEVELS}")
    levels = {
        "off": ort.GraphOptimizationLevel.ORT_DISABLE_ALL,
        "basic": ort.GraphOptimizationLevel.ORT_ENABLE_BASIC,
        "extended": ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED,
        "all": ort.GraphOptimizationLevel.ORT_ENABLE_ALL,
    }
    opts = ort.SessionOptions()
    opts.graph_optimization_level = levels[opt]
    opts.intra_op_num_threads = int(threads)
    opts.inter_op_num_threads = 2 if parallel else 1
    opts.execution_mode = (
        ort.ExecutionMode.ORT_PARALLEL if parallel else ort.ExecutionMode.ORT_SEQUENTIAL
    )
    flag = "1" if spin else "0"
    opts.add_session_config_entry("session.intra_op.allow_spinning", flag)
    opts.add_session_config_entry("session.inter_op.allow_spinning", flag)
    opts.log_severity_level = 3
    return ort.InferenceSession(
        str(path),
        opts,
        providers=["CPUExecutionProvider"],
        disabled_optimizers=list(DISABLED_OPTIMIZERS),
    )
