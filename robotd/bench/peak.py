"""The machine's float32 peak, to judge how well inference uses the CPU.

Two figures, both reported; the ``cnn_*_over_peak*`` ratios (robotd.bench.ratios)
divide by the *measured* one, ``cnn_paper360_t2_over_theoretical`` by the other:

* **measured** (the ``peak.*`` stages the suite runs, and :func:`measured_peak`): the
  fastest of several float32 matrix products (``GEMM_N`` cubed, 2·N³ FLOP each)
  through onnxruntime's own MatMul (MLAS, the kernels our convolutions run on) on one
  thread and on all cores, and through numpy's BLAS. The fastest call, not the median:
  a peak is what the machine can do, and on a shared machine the fastest call is the
  least disturbed one. It runs just before the inference stages it is compared with.
* **theoretical** (:func:`theoretical_peak`): cores x clock x float32 FLOP per cycle,
  where FLOP per cycle = SIMD lanes (16 with avx512f, 8 with avx/avx2, 4 with SSE) x 2
  if the CPU has FMA x ``FMA_UNITS``. The number of FMA units per core is not in the
  CPU flags (some AVX-512 parts have one, server parts two): we assume two and say so.
  The clock is the "@ x.xxGHz" of the model name, else /proc/cpuinfo's "cpu MHz" (a
  virtual machine reports the host's nominal clock there). AVX-512 turbo licences and
  other tenants of a shared machine make it an upper bound nobody reaches.
"""

from __future__ import annotations

import contextlib
import os
import re
import time
from dataclasses import asdict, dataclass
from typing import Any, Final

import numpy as np

from robotd.bench.core import Stage

# 0.27 GFLOP per product. On this machine (2 MB L2 per core) 256-512 gave the best rate
# (~160 GFLOP/s on one core, the theoretical figure); 1024 spills the cache and drops to
# 50-110, so a bigger product would understate the peak.
GEMM_N: Final = 512
REPEATS: Final = 30
FMA_UNITS: Final = 2  # assumed: not derivable from the CPU flags (see the module docstring)


@dataclass(frozen=True)
class TheoreticalPeak:
    """cores x clock_ghz x flop_per_cycle = gflops (float32); ``how`` says what was assumed."""

    gflops: float
    cores: int
    clock_ghz: float
    flop_per_cycle: int
    simd: str
    how: str


def cpuinfo_text() -> str:
    """The first processor's block of /proc/cpuinfo ("" where there is none)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            return fh.read().split("\n\n", 1)[0]
    except OSError:
        return ""


def _field(text: str, key: str) -> str | None:
    m = re.search(rf"^{re.escape(key)}\s*:\s*(.*)$", text, re.MULTILINE)
    return m.group(1).strip() if m else None


def usable_cores() -> int:
    """CPUs this process may run on (the affinity mask, else os.cpu_count())."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def theoretical_peak(
    cpuinfo: str | None = None, cores: int | None = None
) -> TheoreticalPeak | None:
    """The float32 peak from CPU flags, clock and cores; None when the clock is unknown."""
    text = cpuinfo_text() if cpuinfo is None else cpuinfo
    flags = set((_field(text, "flags") or "").split())
    model = _field(text, "model name") or ""
    m = re.search(r"@\s*([0-9.]+)\s*GHz", model)
    if m:
        clock, clock_how = float(m.group(1)), "model name"
    else:
        mhz = _field(text, "cpu MHz")
        if not mhz:
            return None
        clock, clock_how = float(mhz) / 1000.0, "cpu MHz"
    if "avx512f" in flags:
        lanes, simd = 16, "avx512f"
    elif "avx2" in flags or "avx" in flags:
        lanes, simd = 8, "avx2" if "avx2" in flags else "avx"
    else:
        lanes, simd = 4, "sse"
    fma = 2 if "fma" in flags else 1
    units = FMA_UNITS if fma == 2 else 1
    per_cycle = lanes * fma * units
    n = usable_cores() if cores is None else cores
    how = (
        f"{n} cores x {clock:g} GHz ({clock_how}) x {per_cycle} FLOP/cycle "
        f"({simd}: {lanes} float32 lanes{', FMA x 2' if fma == 2 else ''}, "
        f"{units} FMA unit(s) per core assumed)"
    )
    return TheoreticalPeak(n * clock * per_cycle, n, clock, per_cycle, simd, how)


def _best_gflops(fn: Any, flop: float, repeats: int) -> float:
    fn()  # warm: thread pools up, pages touched
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return flop / best / 1e9


def _ort_matmul(n: int, threads: int) -> Any:
    import onnx
    import onnxruntime as ort
    from onnx import TensorProto, helper

    graph = helper.make_graph(
        [helper.make_node("MatMul", ["a", "b"], ["c"])],
        "peak",
        [
            helper.make_tensor_value_info("a", TensorProto.FLOAT, [n, n]),
            helper.make_tensor_value_info("b", TensorProto.FLOAT, [n, n]),
        ],
        [helper.make_tensor_value_info("c", TensorProto.FLOAT, [n, n])],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = min(model.ir_version, onnx.IR_VERSION)
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.log_severity_level = 3
    session = ort.InferenceSession(
        model.SerializeToString(), opts, providers=["CPUExecutionProvider"]
    )
    rng = np.random.default_rng(0)
    feed = {"a": rng.random((n, n), dtype=np.float32), "b": rng.random((n, n), dtype=np.float32)}
    return lambda: session.run(None, feed)


def measured_peak(
    threads: int | None = None, n: int = GEMM_N, repeats: int = REPEATS
) -> dict[str, float]:
    """Best float32 GFLOP/s of an n x n x n product: {"onnxruntime", "numpy", "peak"}."""
    flop = 2.0 * n**3
    t = usable_cores() if threads is None else threads
    out: dict[str, float] = {}
    # onnxruntime is a runtime dependency; should it be missing, numpy still says something
    with contextlib.suppress(ImportError):
        out["onnxruntime"] = _best_gflops(_ort_matmul(n, t), flop, repeats)
    rng = np.random.default_rng(1)
    a = rng.random((n, n), dtype=np.float32)
    b = rng.random((n, n), dtype=np.float32)
    c = np.empty((n, n), np.float32)
    out["numpy"] = _best_gflops(lambda: np.matmul(a, b, out=c), flop, repeats)
    out["peak"] = max(out.values())
    return out


def peak_facts(threads: int | None = None) -> dict[str, Any]:
    """Both peaks and how they were found, for the suite's JSON ("peak" key)."""
    measured = measured_peak(threads)
    theory = theoretical_peak()
    return {
        "measured_gflops": measured["peak"],
        "measured_by": {k: v for k, v in measured.items() if k != "peak"},
        "measured_how": (
            f"best of {REPEATS} float32 {GEMM_N}^3 matrix products (onnxruntime MatMul with "
            f"{usable_cores() if threads is None else threads} threads, numpy BLAS); the higher"
        ),
        "theoretical_gflops": theory.gflops if theory else None,
        "theoretical": asdict(theory) if theory else None,
        "used": "measured",
    }


def _sgemm_ort(threads: int) -> Any:
    return lambda: _ort_matmul(GEMM_N, threads)


def _sgemm_numpy() -> Any:
    rng = np.random.default_rng(1)
    a = rng.random((GEMM_N, GEMM_N), dtype=np.float32)
    b = rng.random((GEMM_N, GEMM_N), dtype=np.float32)
    c = np.empty((GEMM_N, GEMM_N), np.float32)
    return lambda: np.matmul(a, b, out=c)


def stages() -> list[Stage]:
    """float32 GEMM on onnxruntime (1 thread, all cores) and numpy; peak = flop / min_ms."""
    flop = 2 * GEMM_N**3
    cores = usable_cores()

    def facts(threads: int | str, lib: str) -> Any:
        return lambda: {"flop": flop, "threads": threads, "library": lib, "gemm_n": GEMM_N}

    out = [Stage("peak.sgemm_ort_t1", _sgemm_ort(1), n=REPEATS, warmup=1, extra=facts(1, "ort"))]
    if cores > 1:
        out.append(
            Stage(
                f"peak.sgemm_ort_t{cores}",
                _sgemm_ort(cores),
                n=REPEATS,
                warmup=1,
                extra=facts(cores, "ort"),
            )
        )
    out.append(
        Stage("peak.sgemm_numpy", _sgemm_numpy, n=REPEATS, warmup=1, extra=facts("blas", "numpy"))
    )
    return out
