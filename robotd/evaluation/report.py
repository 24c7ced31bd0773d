"""Metrics and the picture of a simulated match (:mod:`robotd.evaluation.match`).

Definitions (all from the 100 Hz trace of true and estimated pose):

- kidnapping window: from the jump until the position error has come back under
  ``RECOVER_ERR_M`` (the issue's max-error bound) and stayed there ``RECOVER_HOLD_S``;
  ``recover_s`` is its length (None if the filter never recovered);
- ``rmse_m``, ``max_err_m``: position error outside that window (``rmse_all_m``: with it);
- ``rmse_away_from_contacts_m``, ``max_err_away_from_contacts_m``: the same, leaving out
  also the ``CONTACT_AFTER_S`` after every contact with another robot or the carpet's
  edge (a diagnostic: a shove moves the robot without its wheels knowing);
- ``heading_rmse_deg``, ``heading_max_err_deg``: over the whole match (a kidnapping
  does not turn the robot);
- ``reinits_outside_kidnap``: position re-initialisations other than the one that found
  the kidnapped robot (pushes by other robots cause legitimate ones);
  ``false_reinits``: re-initialisations that left the position further off than before;
- ``vision_reject_frac``: share of usable CNN fixes the EKF's gate refused;
- ``line_headings`` / ``line_headings_refused``: line-compass headings the EKF used / refused;
  ``line_fixes`` / ``line_fixes_refused``: line-fit positions the EKF used / refused (frames
  whose lines did not fix the position are in neither);
  ``cnn_cell_accuracy``: share of frames whose arg-max cell was the true cell;
  ``cnn_fix_rmse_m``: the raw CNN position error, to compare the fused one with.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from robotd.angles import wrap_angle
from robotd.field import CELL_M, GRID_COLS, GRID_ROWS

RECOVER_ERR_M = 0.5
RECOVER_HOLD_S = 1.0
DETECT_WINDOW_S = 5.0
FALSE_REINIT_M = 0.1
CONTACT_AFTER_S = 3.0


@dataclass
class MatchTrace:
    """What one match recorded: per-sample truth/estimate and per-fix vision outcomes.

    ``fixes``: (t_s, accepted True/False/None-if-unusable, cell right, fix error m, p).
    """

    duration_s: float
    seed: int
    kidnap_t_s: float
    kidnap_m: float = math.nan  # how far the robot was carried (m)
    t_s: list[float] = field(default_factory=list)
    truth: list[tuple[float, float, float]] = field(default_factory=list)
    est: list[tuple[float, float, float]] = field(default_factory=list)
    sigma_m: list[float] = field(default_factory=list)
    ref: list[tuple[float, float, float]] = field(default_factory=list)
    fixes: list[tuple[float, bool | None, bool, float, float]] = field(default_factory=list)
    infer_s: list[float] = field(default_factory=list)
    ekf_stats: dict[str, Any] = field(default_factory=dict)
    gate_stops: int = 0
    contacts: int = 0  # physics steps our robot spent touching another robot or the edge
    detections_s: list[float] = field(default_factory=list)  # kidnap verdicts (match time)
    reinits: list[tuple[float, float, float]] = field(default_factory=list)  # t, err before, after
    contact_t_s: list[float] = field(default_factory=list)  # physics steps in contact (match time)
    gyro_bias_error_dps: float = math.nan
    wall_s: float = math.nan
    pipeline_counts: dict[str, int] = field(default_factory=dict)  # Pipeline.counts and drops

    def add(self, t_s: float, truth: Any, est: Any, sigma_m: float, ref: Any) -> None:
        """One trace sample."""
        self.t_s.append(t_s)
        self.truth.append(tuple(truth))
        self.est.append(tuple(est))
        self.sigma_m.append(sigma_m)
        self.ref.append(tuple(ref))


def errors(trace: MatchTrace) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t s, position error m, heading error rad wrapped) per sample."""
    t = np.asarray(trace.t_s)
    tr, es = np.asarray(trace.truth), np.asarray(trace.est)
    pos = np.hypot(tr[:, 0] - es[:, 0], tr[:, 1] - es[:, 1])
    dth = wrap_angle(tr[:, 2] - es[:, 2])
    return t, pos, dth


def recovery(t: np.ndarray, err: np.ndarray, t_k: float) -> float | None:
    """Seconds from the kidnapping until the error stays under RECOVER_ERR_M for RECOVER_HOLD_S."""
    after = t >= t_k
    ok = err < RECOVER_ERR_M
    idx = np.flatnonzero(after)
    for i in idx:
        if not ok[i]:
            continue
        hold = (t >= t[i]) & (t <= t[i] + RECOVER_HOLD_S)
        if t[i] + RECOVER_HOLD_S <= t[-1] and np.all(ok[hold]):
            return float(t[i] - t_k)
    return None


def summarize(trace: MatchTrace) -> dict[str, Any]:
    """The match metrics (see the module docstring) as a JSON-ready dict."""
    t, pos, dth = errors(trace)
    rec = recovery(t, pos, trace.kidnap_t_s)
    end = trace.kidnap_t_s + (rec if rec is not None else math.inf)
    window = (t >= trace.kidnap_t_s) & (t < end)
    out = ~window
    # Diagnostic: the same errors away from contacts with other robots (pushes the robot
    # cannot sense until vision disagrees), i.e. outside [contact, contact + CONTACT_AFTER_S].
    calm = out.copy()
    for tc in trace.contact_t_s:
        calm &= ~((t >= tc) & (t < tc + CONTACT_AFTER_S))
    fixes = trace.fixes
    usable = [f for f in fixes if f[1] is not None]
    rejected = sum(1 for f in usable if f[1] is False)
    kidnaps = int(trace.ekf_stats.get("kidnaps", len(trace.detections_s)))
    # A verdict counts as the kidnapping's if it came after the jump and before the
    # recovery (or within DETECT_WINDOW_S when the run ended first); others are false.
    t_true_end = trace.kidnap_t_s + (rec if rec is not None else DETECT_WINDOW_S)
    true_hits = sum(1 for d in trace.detections_s if trace.kidnap_t_s <= d <= t_true_end + 0.1)
    infer = np.asarray(trace.infer_s) if trace.infer_s else np.asarray([math.nan])
    return {
        "seed": trace.seed,
        "duration_s": trace.duration_s,
        "rmse_m": float(np.sqrt(np.mean(pos[out] ** 2))) if out.any() else math.nan,
        "max_err_m": float(pos[out].max()) if out.any() else math.nan,
        "rmse_all_m": float(np.sqrt(np.mean(pos**2))),
        "rmse_away_from_contacts_m": float(np.sqrt(np.mean(pos[calm] ** 2)))
        if calm.any()
        else math.nan,
        "max_err_away_from_contacts_m": float(pos[calm].max()) if calm.any() else math.nan,
        "time_near_contacts_frac": float(1.0 - calm.sum() / max(out.sum(), 1)),
        "heading_rmse_deg": math.degrees(float(np.sqrt(np.mean(dth**2)))),
        "heading_max_err_deg": math.degrees(float(np.abs(dth).max())),
        "recover_s": rec,
        "kidnap_t_s": trace.kidnap_t_s,
        "kidnap_m": trace.kidnap_m,
        "kidnap_detections": kidnaps,
        "reinits_outside_kidnap": max(0, kidnaps - min(true_hits, 1)),
        # A re-initialisation that left the position worse than it found it.
        "false_reinits": sum(1 for _, b, a in trace.reinits if a > b + FALSE_REINIT_M),
        "vision_fixes": len(fixes),
        "vision_hz": len(fixes) / trace.duration_s,
        "vision_unusable_frac": (len(fixes) - len(usable)) / len(fixes) if fixes else math.nan,
        "vision_reject_frac": rejected / len(usable) if usable else math.nan,
        "cnn_cell_accuracy": sum(1 for f in fixes if f[2]) / len(fixes) if fixes else math.nan,
        "cnn_fix_rmse_m": float(np.sqrt(np.mean([f[3] ** 2 for f in fixes])))
        if fixes
        else math.nan,
        "cnn_infer_ms_p50": float(np.median(infer) * 1e3),
        "gyro_bias_calibration_error_dps": trace.gyro_bias_error_dps,
        "gate_stops": trace.gate_stops,
        "contact_s": trace.contacts * 0.005,
        "replays": trace.ekf_stats.get("replays"),
        "still_updates": trace.ekf_stats.get("still_updates"),
        "push_resets": trace.ekf_stats.get("pushes"),
        "bumps": trace.ekf_stats.get("bumps"),
        "hits": trace.ekf_stats.get("hits"),
        "slip_events": trace.ekf_stats.get("slip_events"),
        "odo_skipped": trace.ekf_stats.get("odo_skipped"),
        "skids": trace.ekf_stats.get("skids"),
        "vouched": trace.ekf_stats.get("vouched"),
        # Line-compass headings (robotd.vision.compass): used, and refused (gate, or the
        # filter's heading too uncertain to pick the 90° candidate).
        "line_headings": trace.ekf_stats.get("accepted", {}).get("lines", 0),
        "line_headings_refused": trace.ekf_stats.get("rejected", {}).get("lines", 0),
        # Line-fit positions (robotd.vision.linefit): used, and refused (gate, or the
        # filter's position too uncertain for a local fit).
        "line_fixes": trace.ekf_stats.get("accepted", {}).get("line_fix", 0),
        "line_fixes_refused": trace.ekf_stats.get("rejected", {}).get("line_fix", 0),
        "pipeline": dict(trace.pipeline_counts),
        "wall_s": trace.wall_s,
        "realtime_factor": trace.duration_s / trace.wall_s if trace.wall_s > 0 else math.nan,
    }


# --- the picture ----------------------------------------------------------------------------

PX_PER_M = 60
MARGIN = 30
PLOT_H = 260


def write_plot(path: str, trace: MatchTrace, result: dict[str, Any]) -> None:
    """PNG: the field with true (white) and estimated (red) paths; error over time below.

    Raises OSError when the file cannot be written.
    """
    import cv2

    w_m, h_m = GRID_COLS * CELL_M, GRID_ROWS * CELL_M
    fw, fh = int(w_m * PX_PER_M), int(h_m * PX_PER_M)
    width = max(fw + 2 * MARGIN, 900)
    img = np.full((fh + 2 * MARGIN + PLOT_H + MARGIN, width, 3), 255, np.uint8)
    ox = (width - fw) // 2

    def to_px(x: float, y: float) -> tuple[int, int]:
        return (ox + round(x * PX_PER_M), MARGIN + fh - round(y * PX_PER_M))

    cv2.rectangle(img, (ox, MARGIN), (ox + fw, MARGIN + fh), (60, 140, 60), -1)
    for c in range(GRID_COLS + 1):
        cv2.line(img, to_px(c * CELL_M, 0), to_px(c * CELL_M, h_m), (80, 165, 80), 1)
    for r in range(GRID_ROWS + 1):
        cv2.line(img, to_px(0, r * CELL_M), to_px(w_m, r * CELL_M), (80, 165, 80), 1)
    t, pos, dth = errors(trace)
    truth, est = np.asarray(trace.truth), np.asarray(trace.est)
    k = int(np.searchsorted(t, trace.kidnap_t_s))
    for seg in (slice(0, k), slice(k, len(t))):  # no line across the jump
        pts_t = np.array([to_px(x, y) for x, y, _ in truth[seg]], np.int32)
        pts_e = np.array([to_px(x, y) for x, y, _ in est[seg]], np.int32)
        if len(pts_t) > 1:
            cv2.polylines(img, [pts_t], False, (255, 255, 255), 2, cv2.LINE_AA)
            cv2.polylines(img, [pts_e], False, (40, 40, 230), 1, cv2.LINE_AA)
    if 0 < k < len(t):
        cv2.arrowedLine(
            img, to_px(*truth[k - 1][:2]), to_px(*truth[k][:2]), (0, 200, 255), 2, tipLength=0.05
        )
    _text(img, "true (white) / estimated (red); kidnapping: orange arrow", (ox, MARGIN - 10))

    # Error over time.
    y0 = fh + 2 * MARGIN
    x0, x1 = MARGIN + 40, width - MARGIN
    top = max(1.0, min(3.0, float(pos.max()) if pos.size else 1.0))

    def plot_px(ts: float, v: float) -> tuple[int, int]:
        return (
            x0 + round(ts / max(trace.duration_s, 1e-9) * (x1 - x0)),
            y0 + PLOT_H - round(min(v, top) / top * PLOT_H),
        )

    rec = result.get("recover_s")
    k_end = trace.kidnap_t_s + (rec if rec is not None else trace.duration_s)
    cv2.rectangle(
        img,
        plot_px(trace.kidnap_t_s, top),
        plot_px(min(k_end, trace.duration_s), 0),
        (220, 235, 255),
        -1,
    )
    cv2.rectangle(img, (x0, y0), (x1, y0 + PLOT_H), (0, 0, 0), 1)
    for level, colour in ((RECOVER_ERR_M, (0, 140, 255)), (0.1, (0, 160, 0))):
        cv2.line(img, plot_px(0, level), plot_px(trace.duration_s, level), colour, 1)
        _text(img, f"{level:g} m", (MARGIN - 25, plot_px(0, level)[1] + 4))
    pts = np.array([plot_px(a, b) for a, b in zip(t, pos, strict=True)], np.int32)
    hpts = np.array(
        [plot_px(a, abs(math.degrees(b)) / 10.0) for a, b in zip(t, dth, strict=True)], np.int32
    )
    if len(pts) > 1:
        cv2.polylines(img, [hpts], False, (200, 120, 0), 1, cv2.LINE_AA)
        cv2.polylines(img, [pts], False, (40, 40, 230), 1, cv2.LINE_AA)
    rec_txt = "never" if rec is None else f"{rec:.2f} s"
    _text(
        img,
        f"position error (red, m) and heading error (blue, deg/10) over {trace.duration_s:g} s; seed {trace.seed}",
        (x0, y0 - 8),
    )
    _text(
        img,
        f"RMSE {result['rmse_m']:.3f} m  max {result['max_err_m']:.3f} m  heading RMSE "
        f"{result['heading_rmse_deg']:.2f} deg  recover {rec_txt}  vision rejected "
        f"{result['vision_reject_frac']:.1%}",
        (x0, y0 + PLOT_H + 20),
    )
    if not cv2.imwrite(str(path), img):
        raise OSError(f"could not write the plot to {path} (does the folder exist?)")


def _text(img: np.ndarray, s: str, org: tuple[int, int]) -> None:
    import cv2

    cv2.putText(img, s, org, cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
