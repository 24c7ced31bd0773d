"""The performance suite's pieces: interleaving, FLOP counting, peaks, ratios (no timing asserts)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper, numpy_helper

from robotd.bench.core import Stage, Timing, batches, measure, measure_interleaved
from robotd.bench.onnx_flops import count_flops
from robotd.bench.peak import measured_peak, theoretical_peak
from robotd.bench.ratios import compute_ratios, peaks
from robotd.bench.runner import derived_timings


def _timing(name: str, p50: float, p99: float | None = None, **extra: object) -> Timing:
    return Timing(
        name, 10, p50, p99 if p99 is not None else 2 * p50, p50, 1000.0 / p50, p50 / 2, p50,
        extra=dict(extra),
    )  # fmt: skip


# --- core ---------------------------------------------------------------------------------


def test_interleaved_stages_alternate_and_keep_their_own_n() -> None:
    order: list[str] = []

    def stage(name: str, n: int) -> Stage:
        return Stage(name, lambda: lambda: order.append(name), n=n, warmup=1, group="g")

    a, b = stage("a", 3), stage("b", 2)
    ta, tb = measure_interleaved([a, b])
    assert order == ["a", "b", "a", "b", "a", "b", "a"]  # warm-ups first, then round-robin
    assert (ta.n, tb.n) == (3, 2)
    assert ta.min_ms <= ta.p50_ms <= ta.p99_ms
    assert ta.cpu_ms >= 0


def test_batches_group_only_consecutive_members() -> None:
    def s(name: str, group: str | None) -> Stage:
        return Stage(name, lambda: lambda: None, group=group)

    got = batches([s("a", None), s("b", "g"), s("c", "g"), s("d", None), s("e", "g")])
    assert [[x.name for x in b] for b in got] == [["a"], ["b", "c"], ["d"], ["e"]]


def test_failing_extra_keeps_the_timing() -> None:
    def bad() -> dict[str, object]:
        raise RuntimeError("no facts")

    t = measure(Stage("s", lambda: lambda: None, n=3, warmup=0, extra=bad))
    assert t.n == 3 and "no facts" in t.extra["extra_error"]


# --- FLOP counter -------------------------------------------------------------------------


def _tiny_cnn(shuffle: bool = False) -> onnx.ModelProto:
    """image (batch, 3, 8, 8) -> Conv 4x3x3x3 -> Relu -> Flatten -> Gemm 144x10 -> MatMul 10x5."""
    rng = np.random.default_rng(0)
    inits = [
        numpy_helper.from_array(rng.random((4, 3, 3, 3), dtype=np.float32), "w"),
        numpy_helper.from_array(rng.random((144, 10), dtype=np.float32), "g"),
        numpy_helper.from_array(rng.random((10, 5), dtype=np.float32), "m"),
    ]
    nodes = [
        helper.make_node("Conv", ["image", "w"], ["c"], name="conv"),
        helper.make_node("Relu", ["c"], ["r"]),
        helper.make_node("Flatten", ["r"], ["f"]),
        helper.make_node("Gemm", ["f", "g"], ["h"], name="gemm"),
        helper.make_node("MatMul", ["h", "m"], ["out"], name="matmul"),
    ]
    if shuffle:  # producers after consumers, as some converters write them
        nodes = nodes[::-1]
    graph = helper.make_graph(
        nodes,
        "tiny",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, ["batch", 3, 8, 8])],
        [helper.make_tensor_value_info("out", TensorProto.FLOAT, ["batch", 5])],
        initializer=inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    return model


CONV_FLOP = 2 * (4 * 6 * 6) * (3 * 3 * 3)  # outputs x MACs per output
GEMM_FLOP = 2 * 144 * 10
MATMUL_FLOP = 2 * 10 * 5


def test_flops_of_conv_gemm_matmul() -> None:
    g = count_flops(_tiny_cnn())
    assert g.by_op() == {"Conv": CONV_FLOP, "Gemm": GEMM_FLOP, "MatMul": MATMUL_FLOP}
    assert g.total == CONV_FLOP + GEMM_FLOP + MATMUL_FLOP
    assert count_flops(_tiny_cnn(), batch=3).total == 3 * g.total


def test_flops_of_an_unsorted_graph() -> None:
    assert count_flops(_tiny_cnn(shuffle=True)).total == count_flops(_tiny_cnn()).total


def test_flops_of_quantised_graph_match_float(tmp_path: Path) -> None:
    from onnxruntime.quantization import QuantType, quantize_dynamic

    src, dst = tmp_path / "f.onnx", tmp_path / "q.onnx"
    onnx.save(_tiny_cnn(), str(src))
    quantize_dynamic(str(src), str(dst), weight_type=QuantType.QInt8)
    q = count_flops(dst)
    assert "ConvInteger" in q.by_op() or "Conv" in q.by_op()
    assert q.total == count_flops(src).total


def test_flops_refuse_an_unknown_shape() -> None:
    model = _tiny_cnn()
    # the conv's weight now comes from an op onnx cannot infer: the count must not guess
    model.graph.node.insert(0, helper.make_node("Mystery", ["w"], ["w2"], domain="x.custom"))
    model.graph.node[1].input[1] = "w2"
    model.opset_import.append(helper.make_opsetid("x.custom", 1))
    with pytest.raises(ValueError, match="no static shape for 'w2'"):
        count_flops(model)


# --- peaks --------------------------------------------------------------------------------

CPUINFO = """processor\t: 0
model name\t: Intel(R) Core(TM) i7-10710U CPU @ 1.10GHz
cpu MHz\t\t: 3900.000
flags\t\t: fpu sse sse2 avx avx2 fma
"""


def test_theoretical_peak_from_flags_clock_and_cores() -> None:
    p = theoretical_peak(CPUINFO, cores=2)
    assert p is not None
    assert (p.clock_ghz, p.flop_per_cycle, p.simd) == (1.1, 32, "avx2")  # 8 lanes x FMA x 2
    assert p.gflops == pytest.approx(2 * 1.1 * 32)
    vm = theoretical_peak("model name\t: Xeon\ncpu MHz\t: 2600.0\nflags\t: avx512f fma\n", cores=2)
    assert vm is not None and vm.flop_per_cycle == 64 and vm.gflops == pytest.approx(332.8)
    assert theoretical_peak("model name\t: mystery\nflags\t: sse\n", cores=1) is None


def test_measured_peak_reports_both_libraries() -> None:
    got = measured_peak(threads=1, n=64, repeats=2)
    assert set(got) == {"onnxruntime", "numpy", "peak"}
    assert got["peak"] == max(got["onnxruntime"], got["numpy"]) > 0


# --- ratios -------------------------------------------------------------------------------


def test_issue_ratios_from_synthetic_stages() -> None:
    stages = {
        "vision.cnn.shipped": _timing("vision.cnn.shipped", 2.0, 4.0),
        "daemon.frame_to_pose": _timing("daemon.frame_to_pose", 3.0, 10.0),
        "cnn.ort.shipped.all.t1": _timing("cnn.ort.shipped.all.t1", 1.0, flop=100e6),
        "cnn.ort.paper360.all.t1": _timing("cnn.ort.paper360.all.t1", 20.0, flop=1600e6),
        "cnn.ort.paper360.all.t2": _timing("cnn.ort.paper360.all.t2", 16.0, flop=1600e6),
        "markers.locate.track": Timing("markers.locate.track", 5, 20.0, 30.0, 20.0, 50.0),
        # peak: flop / min_ms; min_ms = p50 / 2 in _timing
        "peak.sgemm_ort_t1": _timing("peak.sgemm_ort_t1", 4.0, flop=400e6),  # 200 GFLOP/s
        "peak.sgemm_ort_t2": _timing("peak.sgemm_ort_t2", 2.0, flop=400e6),  # 400 GFLOP/s
    }
    r = {k: v["value"] for k, v in compute_ratios(stages, {"theoretical_peak_gflops": 800}).items()}
    assert r["e2e_over_cnn"] == pytest.approx(1.5)
    assert r["e2e_over_cnn_p99"] == pytest.approx(2.5)
    assert r["shipped_over_paper360"] == pytest.approx(0.05)
    assert r["shipped_over_paper360_flop"] == pytest.approx(1 / 16)
    assert r["marker_solutions_per_s_over_report"] == pytest.approx(50 / 3)
    assert peaks(stages) == {"peak_gflops": 400.0, "peak_1core_gflops": 200.0}
    assert r["cnn_shipped_gflops"] == pytest.approx(100.0)
    assert r["cnn_shipped_over_peak_1core"] == pytest.approx(0.5)
    assert r["cnn_shipped_gflops_per_cpu_s"] == pytest.approx(100.0)  # cpu_ms = p50 here
    assert r["cnn_paper360_t2_over_peak"] == pytest.approx(100.0 / 400.0)
    assert r["cnn_paper360_t2_over_theoretical"] == pytest.approx(100.0 / 800.0)
    assert "variant_fp16_over_fp32" not in r  # not measured: not invented


def test_frame_to_pose_becomes_its_own_stage() -> None:
    rt = Timing(
        "daemon.realtime", 1, 16000.0, 16000.0, 16000.0, 0.06,
        extra={"frame_to_pose_p50_ms": 2.5, "frame_to_pose_p99_ms": 7.0, "cnn_results": 360,
               "run_s": 12.0},
    )  # fmt: skip
    got = derived_timings({"daemon.realtime": rt})["daemon.frame_to_pose"]
    assert (got.p50_ms, got.p99_ms, got.n) == (2.5, 7.0, 360)
    assert got.per_s == pytest.approx(30.0)
    assert derived_timings({}) == {}


# --- model variants and the loopback stream ------------------------------------------------


def test_variant_keeps_the_robotd_metadata(tmp_path: Path) -> None:
    from robotd.bench.variants import make_int8_dynamic
    from robotd.vision.model_meta import META_KEY

    model = _tiny_cnn()
    entry = model.metadata_props.add()
    entry.key, entry.value = META_KEY, json.dumps({"input_px": 8, "trained": {"seed": 1}})
    src = tmp_path / "m.onnx"
    onnx.save(model, str(src))
    dst = make_int8_dynamic(src, tmp_path / "m-int8-dynamic.onnx")
    props = {p.key: p.value for p in onnx.load(str(dst)).metadata_props}
    meta = json.loads(props[META_KEY])
    assert meta["input_px"] == 8 and meta["trained"]["seed"] == 1
    assert meta["trained"]["variant"] == "int8-dynamic"
    assert meta["trained"]["variant_of"] == "m.onnx"


def test_net_stage_round_trips_poses_in_order() -> None:
    from robotd.bench import net
    from robotd.bench.core import close_all

    call = net._pub_recv()  # raises if a pose is lost or out of order
    for _ in range(5):
        call()
    close_all()


def test_results_markdown_from_the_json_line(capsys) -> None:  # type: ignore[no-untyped-def]
    from robotd.cli import main

    assert main(["bench", "--area", "kinematics", "--json"]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    import importlib.util

    path = Path(__file__).resolve().parents[2] / "benchmarks" / "to_markdown.py"
    spec = importlib.util.spec_from_file_location("to_markdown", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    md = mod.render(json.loads(line))
    assert "| kinematics.wheel_speeds |" in md
    assert "| kinematics_inverse_over_forward |" in md
    assert "load average" in md
