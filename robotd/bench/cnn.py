"""Benchmark stages: CNN inference settings, model variants, the line mark.

Beside ``robotd.bench.vision`` (the vision helper's stages: pre-processing, the shipped
model at the config's threads, the whole ``CnnLocalizer.infer``, the paper's 360 px
network at 2 threads), this module asks which onnxruntime settings and which model
variant to run:

* ``cnn.linemark_360``: eq. 9 at the paper's size (w 20, l 160 px on the 360 px Ip),
  copy included; ``cnn.encoding.shipped``: the shipped model's own heading encoding at
  its input size; ``cnn.to_input.shipped``: uint8 HWC -> float32 NCHW / 255, the one
  copy ``CnnLocalizer.run_prepared`` makes.
* ``cnn.ort.<model>.<setting>``: one inference (batch 1) of the shipped model and of the
  paper's architecture at 360x360 (untrained weights: the time does not depend on them)
  under graph optimisation off / basic / all, 1 or 2 intra-op threads, sequential or
  parallel execution (spinning off), and for the 360 px network also its int8 and fp16
  variants (timing only: random weights and calibration). Each model's settings are one
  interleaved group, so they see the same load. ``all.t1`` is what the daemon runs.
* ``cnn.ort.shipped.all.t2[.spin].gap``: 2 threads without and with thread-pool
  spinning, each call followed by an idle gap like the daemon's between frames (the wall
  time includes the gap; compare ``cpu_ms``: a spinning pool burns CPU after the call).
* ``cnn.variant.<v>``: int8 (static QOperator and QDQ, dynamic) and fp16 variants of the
  shipped model at ``all.t1``, interleaved with the float32 original
  (``cnn.variant.fp32``): the shipped variant from models/ where there is one, else one
  made into the cache (calibrated on rendered frames, :mod:`robotd.bench.variants`).
* ``cnn.model.<stem>``: every other ONNX file shipped in models/, at ``all.t1``.

Every inference stage's extras carry its settings and ``flop`` (from the ONNX graph,
:mod:`robotd.bench.onnx_flops`), so the ratios can state GFLOP/s against the peak.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any, Final

import numpy as np

from robotd.bench.core import Stage
from robotd.bench.onnx_flops import count_flops
from robotd.config import Config
from robotd.vision.ort_session import open_cpu_session

SHIPPED: Final = "models/robotd-cnn.onnx"
MODELS_DIR: Final = "models"
PAPER_PX: Final = 360
SHIPPED_N: Final = 300
GAP_N: Final = 100
FRAME_GAP_S: Final = 0.03  # a 30 fps camera's frame period minus one inference, about
PAPER_N: Final = 40  # ~15-60 ms each on this machine: 40 calls x 4 settings stays under 10 s
# The 2-thread stages carry the 360 px network's p99 <= 10 ms target: enough calls that p99 is not
# simply the slowest of 40 (~7 ms each, ~5 s for both).
PAPER_TARGET_N: Final = 300


@dataclass(frozen=True)
class OrtSetting:
    """One onnxruntime configuration: graph optimisation, threads, spinning, execution mode."""

    name: str
    opt: str = "all"  # off | basic | extended | all
    threads: int = 1
    spin: bool = False
    parallel: bool = False

    def facts(self) -> dict[str, Any]:
        """The settings as JSON extras."""
        return {
            "graph_opt": self.opt,
            "intra_op_threads": self.threads,
            "inter_op_threads": 2 if self.parallel else 1,
            "execution_mode": "parallel" if self.parallel else "sequential",
            "spinning": self.spin,
        }


SHIPPED_SETTINGS: Final = (
    OrtSetting("all.t1"),
    OrtSetting("basic.t1", opt="basic"),
    OrtSetting("off.t1", opt="off"),
    OrtSetting("all.t2", threads=2),
    OrtSetting("all.t1.parallel", parallel=True),
)
PAPER_SETTINGS: Final = (
    OrtSetting("all.t1"),
    OrtSetting("all.t2", threads=2),
    OrtSetting("basic.t1", opt="basic"),
    OrtSetting("off.t1", opt="off"),
)
VARIANT_FILES: Final = ("int8-static", "int8-qdq", "int8-hybrid", "int8-dynamic", "fp16")


def ort_session(path: Path | str, setting: OrtSetting) -> Any:
    """An onnxruntime CPU session configured as ``setting`` says (run-time defaults else)."""
    return open_cpu_session(
        path, threads=setting.threads, opt=setting.opt, spin=setting.spin, parallel=setting.parallel
    )


def shipped_path() -> Path:
    """The default model (``vision.model``), resolved like the run time does."""
    from robotd.vision.cnn import resolve_model_path

    return resolve_model_path(Config().vision.model)


def _feed(path: Path, seed: int = 0) -> dict[str, np.ndarray]:
    """A random input of the model's shape (and a heading, if it takes one)."""
    import onnx

    model = onnx.load(str(path), load_external_data=False)
    rng = np.random.default_rng(seed)
    feed: dict[str, np.ndarray] = {}
    for vi in model.graph.input:
        dims = [d.dim_value if d.dim_value > 0 else 1 for d in vi.type.tensor_type.shape.dim]
        feed[vi.name] = rng.random(dims, dtype=np.float32)
    return feed


def _flop(path: Path) -> int:
    return count_flops(path).total


def _infer_stage(
    name: str,
    path_fn: Callable[[], Path],
    setting: OrtSetting,
    n: int,
    group: str | None,
    *,
    gap_s: float = 0.0,
    **facts: Any,
) -> Stage:
    def setup() -> Callable[[], Any]:
        path = path_fn()
        session = ort_session(path, setting)
        feed = _feed(path)
        if gap_s <= 0:
            return lambda: session.run(None, feed)

        def with_gap() -> None:
            session.run(None, feed)
            time.sleep(gap_s)  # idle like the daemon between frames: spinning shows in CPU

        return with_gap

    def extra() -> dict[str, Any]:
        path = path_fn()
        return {**setting.facts(), "flop": _flop(path), "model": path.name, **facts}

    warm = 5 if n < 100 else 20
    return Stage(name, setup, n=n, warmup=warm, extra=extra, group=group)


def _paced_stage(name: str, path_fn: Callable[[], Path], setting: OrtSetting, n: int) -> Stage:
    """Inference paced like a 30 fps camera: idle FRAME_GAP_S, then one timed run.

    The stage's own timing includes the idle gap; the inference alone is in the extras
    (``infer_p50_ms`` / ``infer_p99_ms``). On this VM an idle gap slows a 2-thread run
    that does not spin (~2x, probably the halted vCPU's wake-up), which back-to-back
    stages never show.
    """
    inner: list[float] = []

    def setup() -> Callable[[], Any]:
        path = path_fn()
        session = ort_session(path, setting)
        feed = _feed(path)
        inner.clear()

        def paced() -> None:
            time.sleep(FRAME_GAP_S)
            t0 = time.perf_counter_ns()
            session.run(None, feed)
            inner.append((time.perf_counter_ns() - t0) / 1e6)

        return paced

    def extra() -> dict[str, Any]:
        done = np.asarray(inner[-n:]) if inner else np.asarray([np.nan])
        return {
            **setting.facts(),
            "idle_gap_ms": FRAME_GAP_S * 1e3,
            "infer_p50_ms": float(np.percentile(done, 50)),
            "infer_p99_ms": float(np.percentile(done, 99)),
            "n_infer": len(inner[-n:]),
            "model": path_fn().name,
        }

    return Stage(name, setup, n=n, warmup=5, extra=extra)


def paper360_path() -> Path:
    """The untrained 360 px paper network (exported once by robotd.bench.vision)."""
    from robotd.bench.vision import paper360_fp32

    return paper360_fp32()


def paper360_int8_path() -> Path:
    """robotd.bench.vision's static int8 (QOperator) of the 360 px network, random calibration."""
    from robotd.bench.vision import paper360_int8

    return paper360_int8()


def paper360_hybrid_path() -> Path:
    """robotd.bench.vision's int8-hybrid of the 360 px network (first conv float32)."""
    from robotd.bench.vision import paper360_int8_hybrid

    return paper360_int8_hybrid()


def paper360_fp16_path() -> Path:
    """float16 of the 360 px network (cached)."""
    from robotd.bench import variants
    from robotd.bench.vision import CACHE

    path = CACHE / "paper360-untrained-fp16.onnx"
    if not path.is_file():
        tmp = path.with_suffix(".tmp.onnx")
        variants.make_fp16(paper360_path(), tmp)
        tmp.replace(path)
    return path


def _file_hash(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:12]


def variant_path(variant: str) -> Path:
    """The shipped ``<stem>-<variant>.onnx`` if models/ has it, else a cached one made now."""
    src = shipped_path()
    shipped = src.with_name(f"{src.stem}-{variant}.onnx")
    if shipped.is_file():
        return shipped
    from robotd.bench import variants
    from robotd.bench.vision import CACHE

    cached = CACHE / f"{src.stem}-{_file_hash(src)}-{variant}.onnx"
    if cached.is_file():
        return cached
    CACHE.mkdir(parents=True, exist_ok=True)
    tmp = cached.with_suffix(".tmp.onnx")
    if variant in ("int8-static", "int8-qdq"):
        feeds = variants.calibration_inputs(src, n=variants.BENCH_CALIBRATION_FRAMES)
        make = variants.make_int8_static if variant == "int8-static" else variants.make_int8_qdq
        make(src, tmp, feeds)
    elif variant == "int8-dynamic":
        variants.make_int8_dynamic(src, tmp)
    else:
        variants.make_fp16(src, tmp)
    tmp.replace(cached)
    return cached


def _linemark() -> Callable[[], Any]:
    from robotd.vision.linemark import draw_line_mark

    ip = np.zeros((PAPER_PX, PAPER_PX, 3), np.uint8)
    return lambda: draw_line_mark(ip, 0.7, 20.0, 160.0)


def _shipped_meta() -> Any:
    from robotd.vision.cnn import read_model_meta

    return read_model_meta(shipped_path())


def _encoding() -> Callable[[], Any]:
    meta = _shipped_meta()
    img = np.zeros((meta.input_px, meta.input_px, 3), np.uint8)
    enc = meta.encoding_spec
    return lambda: enc.apply(img, 0.7)


def _to_input() -> Callable[[], Any]:
    meta = _shipped_meta()
    img = np.zeros((1, meta.input_px, meta.input_px, 3), np.uint8)

    def call() -> np.ndarray:  # exactly the conversion in CnnLocalizer.run_prepared
        x = np.ascontiguousarray(img.transpose(0, 3, 1, 2), dtype=np.float32)
        x *= 1.0 / 255.0
        return x

    return call


def _encoding_facts() -> dict[str, Any]:
    meta = _shipped_meta()
    return {"encoding": meta.encoding_spec.tag, "input_px": meta.input_px}


def _other_models() -> list[Path]:
    from robotd.vision.cnn import resolve_model_path

    folder = resolve_model_path(MODELS_DIR)
    main = shipped_path()
    variant_names = {f"{main.stem}-{v}.onnx" for v in VARIANT_FILES}
    return sorted(p for p in folder.glob("*.onnx") if p != main and p.name not in variant_names)


def stages() -> list[Stage]:
    """The stages listed in the module docstring."""
    out = [
        Stage("cnn.linemark_360", _linemark, n=1000, warmup=20),
        Stage("cnn.encoding.shipped", _encoding, n=1000, warmup=20, extra=_encoding_facts),
        Stage("cnn.to_input.shipped", _to_input, n=1000, warmup=20, extra=_encoding_facts),
    ]
    for s in SHIPPED_SETTINGS:
        out.append(_infer_stage(f"cnn.ort.shipped.{s.name}", shipped_path, s, SHIPPED_N, "ship"))
    for s in (OrtSetting("all.t2", threads=2), OrtSetting("all.t2.spin", threads=2, spin=True)):
        out.append(
            _infer_stage(
                f"cnn.ort.shipped.{s.name}.gap",
                shipped_path,
                s,
                GAP_N,
                None,  # alone: a spinning pool would steal CPU from interleaved neighbours
                gap_s=FRAME_GAP_S,
                idle_gap_ms=FRAME_GAP_S * 1e3,
            )
        )
    for s in PAPER_SETTINGS:
        out.append(
            _infer_stage(
                f"cnn.ort.paper360.{s.name}",
                paper360_path,
                s,
                PAPER_TARGET_N if s.threads == 2 else PAPER_N,
                "paper",
                weights="untrained",
            )
        )
    base = OrtSetting("all.t1")
    for tag, fn in (("int8", paper360_int8_path), ("fp16", paper360_fp16_path)):
        out.append(
            _infer_stage(
                f"cnn.ort.paper360.{tag}.all.t1", fn, base, PAPER_N, "paper", weights="untrained"
            )
        )
    for tag, fn in (("int8", paper360_int8_path), ("int8-hybrid", paper360_hybrid_path)):
        out.append(
            _infer_stage(
                f"cnn.ort.paper360.{tag}.all.t2",
                fn,
                OrtSetting("all.t2", threads=2),
                PAPER_TARGET_N,
                "paper",
                weights="untrained",
            )
        )
    for tag, fn in (("fp32", paper360_path), ("int8-hybrid", paper360_hybrid_path)):
        for spin in (False, True):
            setting = OrtSetting("all.t2.spin" if spin else "all.t2", threads=2, spin=spin)
            out.append(
                _paced_stage(f"cnn.ort.paper360.{tag}.{setting.name}.paced", fn, setting, GAP_N)
            )
    out.append(_infer_stage("cnn.variant.fp32", shipped_path, base, SHIPPED_N, "variant"))
    for v in VARIANT_FILES:
        n = SHIPPED_N if v != "int8-dynamic" else SHIPPED_N // 3  # ConvInteger is slow
        out.append(
            _infer_stage(
                f"cnn.variant.{v}", partial(variant_path, v), base, n, "variant", variant=v
            )
        )
    for p in _other_models():
        out.append(_infer_stage(f"cnn.model.{p.stem}", partial(Path, p), base, SHIPPED_N, "models"))
    return out
