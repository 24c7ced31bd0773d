"""Evaluation of a shipped ONNX model through the full run-time pipeline (`robotd eval`).

Fresh scenes are rendered from a seed (:func:`robotd.training.data.sample_scenes`, the
omni renderer with its noise, surroundings and occluding robots), and each frame goes
through exactly what the daemon runs: :class:`robotd.vision.cnn.CnnLocalizer`
(pre-processing, heading encoding, onnxruntime) and the probability -> position step.
The heading handed to the localizer is the true one plus ``heading_noise_deg`` of
Gaussian noise (a gyro is never exact).

Reported: cell accuracy (the paper's metric), position error in metres (the sub-cell
estimate and the arg-max cell centre), how often the prediction is a mirror cell of the
truth that is not next to it (the paper's symmetry problem), per-cell accuracy (and a heat-map PNG), the
normalised estimation error squared of the covariance (≈ 2 when it is honest in 2-D),
and the run time per frame. torch-free.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from robotd.config import Config
from robotd.field import Grid
from robotd.training.data import RenderFn, omni_renderer, sample_scenes
from robotd.vision.cnn import CnnLocalizer
from robotd.vision.estimate import ProbabilityToPosition

BATCH = 64


@dataclass
class EvalReport:
    """The numbers of one evaluation; :meth:`summary` is the JSON line."""

    n: int
    accuracy: float
    mean_error_m: float
    median_error_m: float
    p90_error_m: float
    argmax_mean_error_m: float
    neighbour_accuracy: float
    mirror_confusion: dict[str, float]
    nees_mean: float
    within_2sigma: float
    mean_p: float
    per_cell_accuracy: npt.NDArray[np.float64]
    per_cell_count: npt.NDArray[np.int64]
    pipeline_ms: float
    infer_ms: float
    extra: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """JSON-ready dict (without the per-cell arrays)."""
        return {
            "n": self.n,
            "accuracy": round(self.accuracy, 4),
            "mean_error_m": round(self.mean_error_m, 4),
            "median_error_m": round(self.median_error_m, 4),
            "p90_error_m": round(self.p90_error_m, 4),
            "argmax_mean_error_m": round(self.argmax_mean_error_m, 4),
            "neighbour_accuracy": round(self.neighbour_accuracy, 4),
            "mirror_confusion": {k: round(v, 4) for k, v in self.mirror_confusion.items()},
            "nees_mean": round(self.nees_mean, 3),
            "within_2sigma": round(self.within_2sigma, 4),
            "mean_p": round(self.mean_p, 4),
            "worst_cell_accuracy": round(float(np.nanmin(self.per_cell_accuracy)), 4)
            if np.isfinite(self.per_cell_accuracy).any()
            else None,
            "pipeline_ms": round(self.pipeline_ms, 3),
            "infer_ms": round(self.infer_ms, 3),
            **self.extra,
        }


def score(
    probs: npt.NDArray[np.float32],
    xy_true: npt.NDArray[np.float64],
    grid: Grid,
    localizer_to_position: ProbabilityToPosition | None = None,
) -> EvalReport:
    """Metrics of predicted probabilities (N, n_cells) against true positions (N, 2) m."""
    to_pos = localizer_to_position or ProbabilityToPosition(grid)
    cells, xy, cov = to_pos.batch(probs)
    true = grid.cells_of(xy_true[:, 0], xy_true[:, 1])
    n = len(true)
    ok = cells == true
    err = np.hypot(*(xy - xy_true).T)
    centers = grid.centers()
    argmax_err = np.hypot(*(centers[cells] - xy_true).T)
    tr, tc = np.divmod(true, grid.cols)
    pr, pc = np.divmod(cells, grid.cols)
    neighbour = (np.abs(tr - pr) <= 1) & (np.abs(tc - pc) <= 1)
    # A mirror cell next to the true one (rows 5/6, column 4) is an ordinary border miss,
    # not the symmetry problem: count only predictions in a mirror cell farther away.
    mirror = {"x": 0, "y": 0, "xy": 0}
    for t, c, near in zip(true, cells, neighbour, strict=True):
        if near:
            continue
        for key, m in grid.mirror_cells(int(t)).items():
            if m == c:
                mirror[key] += 1
    d = xy - xy_true
    inv = np.linalg.inv(cov)
    nees = np.einsum("ni,nij,nj->n", d, inv, d)
    per_acc = np.full(grid.n_cells, np.nan)
    per_n = np.bincount(true, minlength=grid.n_cells)
    hits = np.bincount(true, weights=ok.astype(np.float64), minlength=grid.n_cells)
    seen = per_n > 0
    per_acc[seen] = hits[seen] / per_n[seen]
    return EvalReport(
        n=n,
        accuracy=float(ok.mean()),
        mean_error_m=float(err.mean()),
        median_error_m=float(np.median(err)),
        p90_error_m=float(np.percentile(err, 90)),
        argmax_mean_error_m=float(argmax_err.mean()),
        neighbour_accuracy=float(neighbour.mean()),
        mirror_confusion={k: v / n for k, v in mirror.items()} | {"any": sum(mirror.values()) / n},
        nees_mean=float(nees.mean()),
        within_2sigma=float((nees <= 5.991).mean()),  # chi2(2) 95 % quantile
        mean_p=float(probs[np.arange(n), cells].mean()),
        per_cell_accuracy=per_acc,
        per_cell_count=per_n.astype(np.int64),
        pipeline_ms=math.nan,
        infer_ms=math.nan,
    )


def evaluate_model(
    cfg: Config,
    localizer: CnnLocalizer,
    n: int,
    seed: int,
    *,
    heading_noise_deg: float = 0.0,
    render: RenderFn | None = None,
    progress: Callable[[int, int], None] | None = None,
    contact_p: float = 0.0,
) -> EvalReport:
    """Render ``n`` scenes from ``seed`` and run them through ``localizer``.

    ``contact_p``: the fraction of scenes with another robot touching ours
    (:func:`robotd.training.data.sample_scenes`).
    """
    grid = localizer.meta.grid
    rng = np.random.default_rng(seed)
    noise_rng = np.random.default_rng([seed, 1])
    render = render or omni_renderer(cfg, seed)
    prepared: list[npt.NDArray[np.uint8]] = []
    thetas, truth = np.empty(n), np.empty((n, 2))
    probs = np.empty((n, grid.n_cells), np.float32)
    prep_s = infer_s = 0.0
    done = 0

    def flush() -> None:
        nonlocal infer_s, done, prepared
        if not prepared:
            return
        t0 = time.perf_counter()
        k = len(prepared)
        probs[done : done + k] = localizer.run_prepared(np.stack(prepared), thetas[done : done + k])
        infer_s += time.perf_counter() - t0
        done += k
        prepared = []

    scenes = sample_scenes(rng, n, grid, cfg.sim.opponents, contact_p=contact_p)
    for i, sc in enumerate(scenes):
        frame = render(sc.x, sc.y, sc.theta, obstacles=sc.obstacles, ball=sc.ball, rng=rng)
        measured = sc.theta + math.radians(heading_noise_deg) * float(noise_rng.normal())
        thetas[i], truth[i] = measured, (sc.x, sc.y)
        t0 = time.perf_counter()
        img, _ = localizer.prepare(frame, measured)
        prep_s += time.perf_counter() - t0
        prepared.append(img)
        if len(prepared) == BATCH:
            flush()
        if progress is not None and (i + 1) % 200 == 0:
            progress(i + 1, n)
    flush()
    report = score(probs, truth, grid, localizer.to_position)
    report.pipeline_ms = 1000.0 * (prep_s + infer_s) / max(n, 1)
    report.infer_ms = 1000.0 * infer_s / max(n, 1)
    report.extra.update(
        {
            "seed": int(seed),
            "heading_noise_deg": float(heading_noise_deg),
            "contact_p": float(contact_p),
            "encoding": localizer.encoding.tag,
            "input_px": localizer.meta.input_px,
        }
    )
    return report


def heatmap_png(
    per_cell_accuracy: npt.NDArray[np.float64],
    grid: Grid,
    path: str | Path,
    *,
    title: str = "",
    px_per_cell: int = 60,
    field_name: str = "krsbi",
) -> Path:
    """Write per-cell accuracy over the field as a PNG (red 0 -> green 1, grey = no data).

    Drawn as seen from above with +y_f up; each cell shows its number and accuracy.
    """
    import cv2

    from robotd.field import field_preset

    s = px_per_cell
    top = 30 if title else 0
    w, h = grid.cols * s, grid.rows * s
    img = np.full((h + top, w, 3), 255, np.uint8)
    for cell in range(grid.n_cells):
        row, col = divmod(cell, grid.cols)
        x0, y0 = col * s, top + (grid.rows - 1 - row) * s  # +y_f up
        a = per_cell_accuracy[cell]
        color = (160, 160, 160) if not np.isfinite(a) else (0, int(255 * a), int(255 * (1 - a)))
        cv2.rectangle(img, (x0, y0), (x0 + s - 1, y0 + s - 1), color, -1)
        cv2.rectangle(img, (x0, y0), (x0 + s - 1, y0 + s - 1), (60, 60, 60), 1)
        cv2.putText(img, str(cell), (x0 + 3, y0 + 14), cv2.FONT_HERSHEY_PLAIN, 0.9, (0, 0, 0), 1)
        label = "-" if not np.isfinite(a) else f"{a:.2f}"
        cv2.putText(img, label, (x0 + 8, y0 + s - 12), cv2.FONT_HERSHEY_PLAIN, 1.2, (0, 0, 0), 1)
    geo = field_preset(field_name)
    scale = s / grid.cell_m

    def to_px(x: float, y: float) -> tuple[int, int]:
        return round(x * scale), round(top + h - y * scale)

    for seg in geo.segments:
        cv2.line(img, to_px(seg.x0, seg.y0), to_px(seg.x1, seg.y1), (255, 255, 255), 2)
    if title:
        cv2.putText(img, title, (5, 21), cv2.FONT_HERSHEY_PLAIN, 1.3, (0, 0, 0), 1)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), img):
        raise OSError(f"could not write {out}")
    return out
