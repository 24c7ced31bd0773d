"""Ratios measured within one run, so that they survive a noisy, shared machine.

Each ratio is computed only when the stages it needs were measured in this run. Where a
ratio compares stages of one interleaved group (robotd.bench.core), both sides saw the
same load; others compare stages measured a few seconds apart.

Peaks: ``peak_gflops`` is the best float32 GEMM rate of the ``peak.*`` stages with all
cores (flop / fastest call), ``peak_1core_gflops`` the same on one thread; inference at
one thread (what the daemon runs) is judged against the one-core figure.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Final

from robotd.bench.core import Timing

# The angle-of-arrival report (robotd.markers): "2.1-3 positions per second"
REPORT_MARKER_SOLUTIONS_PER_S: Final = 3.0
SHIPPED_T1: Final = "cnn.ort.shipped.all.t1"
PAPER_T1: Final = "cnn.ort.paper360.all.t1"
PAPER_T2: Final = "cnn.ort.paper360.all.t2"
E2E: Final = "daemon.frame_to_pose"
# robotd.bench.markers: steady state (tracking with a prior) and a cold ring search
MARKER_STAGES: Final = {
    "marker_solutions_per_s_over_report": "markers.locate.track",
    "marker_search_solutions_per_s_over_report": "markers.locate.search",
}


def gflops(t: Timing, field: str = "p50_ms") -> float | None:
    """Achieved GFLOP/s of a stage whose extras carry ``flop`` (per call)."""
    flop = t.extra.get("flop")
    ms = getattr(t, field)
    if not flop or not ms or ms != ms:  # missing, zero or NaN
        return None
    return float(flop) / (ms * 1e6)


def peaks(stages: Mapping[str, Timing]) -> dict[str, float]:
    """{"peak_gflops", "peak_1core_gflops"} from the ``peak.*`` stages that ran."""
    rates = {name: gflops(t, "min_ms") for name, t in stages.items() if name.startswith("peak.")}
    ok = {k: v for k, v in rates.items() if v}
    out: dict[str, float] = {}
    if ok:
        out["peak_gflops"] = max(ok.values())
    if ok.get("peak.sgemm_ort_t1"):
        out["peak_1core_gflops"] = float(ok["peak.sgemm_ort_t1"])
    return out


def compute_ratios(
    stages: Mapping[str, Timing], machine: Mapping[str, Any] | None = None
) -> dict[str, dict[str, Any]]:
    """Each ratio whose stages were measured in this run: {name: {"value", "meaning"}}."""
    out: dict[str, dict[str, Any]] = {}

    def put(name: str, value: float | None, meaning: str) -> None:
        if value is not None and value == value:
            out[name] = {"value": float(value), "meaning": meaning}

    def ratio(name: str, num: str, den: str, meaning: str, field: str = "p50_ms") -> None:
        if num in stages and den in stages:
            a, b = getattr(stages[num], field), getattr(stages[den], field)
            if b:
                put(name, a / b, meaning)

    # --- daemon overhead, shipped vs paper, markers vs the report, GFLOP/s vs the peak ---
    cnn = "vision.cnn.shipped" if "vision.cnn.shipped" in stages else SHIPPED_T1
    ratio("e2e_over_cnn", E2E, cnn, f"daemon frame->pose p50 / {cnn} p50 (daemon overhead)")
    ratio("e2e_over_cnn_p99", E2E, cnn, f"daemon frame->pose p99 / {cnn} p99", "p99_ms")
    rt = stages.get("daemon.realtime")
    if rt is not None and rt.extra.get("onnx_ms_p50") and E2E in stages:
        put(
            "e2e_over_cnn_in_daemon",
            stages[E2E].p50_ms / float(rt.extra["onnx_ms_p50"]),
            "frame->pose p50 / onnxruntime p50, both inside the same real-time daemon run",
        )
    if rt is not None and rt.extra.get("onnx_ms_p50") and "daemon.received_to_pose" in stages:
        put(
            "daemon_share_over_cnn_in_daemon",
            stages["daemon.received_to_pose"].p50_ms / float(rt.extra["onnx_ms_p50"]),
            "frame received by the daemon -> pose p50 / onnxruntime p50, same real-time run "
            "(leaves out the simulated camera's render)",
        )
    ratio(
        "shipped_over_paper360",
        SHIPPED_T1,
        PAPER_T1,
        "shipped model / paper's 360x360 network, one inference, same settings (all, 1 thread)",
    )
    if SHIPPED_T1 in stages and PAPER_T1 in stages:
        fa, fb = stages[SHIPPED_T1].extra.get("flop"), stages[PAPER_T1].extra.get("flop")
        if fa and fb:
            put("shipped_over_paper360_flop", fa / fb, "FLOP of the shipped model / paper's")
    for name, m in MARKER_STAGES.items():
        if m in stages:
            put(
                name,
                stages[m].per_s / REPORT_MARKER_SOLUTIONS_PER_S,
                f"{m} solutions per second (at p50) / the report's 3 per second",
            )
    pk = peaks(stages)
    for name, t in (("shipped", SHIPPED_T1), ("paper360", PAPER_T1)):
        g = gflops(stages[t]) if t in stages else None
        put(f"cnn_{name}_gflops", g, f"achieved GFLOP/s of {t} (FLOP from the ONNX graph / p50)")
        if g and pk.get("peak_1core_gflops"):
            put(
                f"cnn_{name}_over_peak_1core",
                g / pk["peak_1core_gflops"],
                f"{t} GFLOP/s / measured one-core float32 GEMM peak",
            )
        # FLOP per CPU-second: what the kernels achieve while they hold a core, which a
        # shared machine's preemption (wall >> CPU at one thread) does not dilute
        gc = gflops(stages[t], "cpu_ms") if t in stages else None
        put(f"cnn_{name}_gflops_per_cpu_s", gc, f"{t} FLOP / process CPU time per call")
        if gc and pk.get("peak_1core_gflops"):
            put(
                f"cnn_{name}_cpu_over_peak_1core",
                gc / pk["peak_1core_gflops"],
                f"{t} GFLOP per CPU-second / measured one-core float32 GEMM peak",
            )
    g2 = gflops(stages[PAPER_T2]) if PAPER_T2 in stages else None
    if g2 and pk.get("peak_gflops"):
        put(
            "cnn_paper360_t2_over_peak",
            g2 / pk["peak_gflops"],
            f"{PAPER_T2} GFLOP/s / measured all-core float32 GEMM peak",
        )
    theory = (machine or {}).get("theoretical_peak_gflops")
    if g2 and theory:
        put(
            "cnn_paper360_t2_over_theoretical",
            g2 / float(theory),
            f"{PAPER_T2} GFLOP/s / theoretical float32 peak (flags x clock x cores)",
        )
    for k, v in pk.items():
        put(k, v, "measured float32 GEMM peak, GFLOP/s (flop / fastest call)")

    # --- what the settings and variants buy (interleaved groups) -----------------------
    for setting in ("basic.t1", "off.t1", "all.t2", "all.t1.parallel"):
        ratio(
            f"shipped_{setting}_over_all.t1",
            f"cnn.ort.shipped.{setting}",
            SHIPPED_T1,
            f"shipped model, {setting} / all.t1 (p50, interleaved)",
        )
    ratio(
        "shipped_spin_cpu_over_no_spin",
        "cnn.ort.shipped.all.t2.spin.gap",
        "cnn.ort.shipped.all.t2.gap",
        "process CPU per frame (inference + idle gap), 2 threads, spinning / not spinning",
        "cpu_ms",
    )
    for setting in ("all.t2", "basic.t1", "off.t1"):
        ratio(
            f"paper360_{setting}_over_all.t1",
            f"cnn.ort.paper360.{setting}",
            PAPER_T1,
            f"paper 360 network, {setting} / all.t1 (p50, interleaved)",
        )
    for variant in ("int8", "fp16"):
        ratio(
            f"paper360_{variant}_over_fp32",
            f"cnn.ort.paper360.{variant}.all.t1",
            PAPER_T1,
            f"paper 360 network as {variant} / float32, all.t1 (p50, interleaved)",
        )
    for variant in ("int8", "int8-hybrid"):
        ratio(
            f"paper360_{variant}_t2_over_fp32_t2",
            f"cnn.ort.paper360.{variant}.all.t2",
            PAPER_T2,
            f"paper 360 network as {variant} / float32, all.t2 (p50, interleaved)",
        )
    for variant in ("int8-static", "int8-qdq", "int8-hybrid", "int8-dynamic", "fp16"):
        ratio(
            f"variant_{variant}_over_fp32",
            f"cnn.variant.{variant}",
            "cnn.variant.fp32",
            f"shipped model as {variant} / float32 (p50, interleaved)",
        )
    ratio(
        "kinematics_inverse_over_forward",
        "kinematics.body_velocity",
        "kinematics.wheel_speeds",
        "odometry inverse cost / forward eq. 3-5 cost",
    )
    return out
