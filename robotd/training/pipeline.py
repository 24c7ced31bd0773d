"""One trained and exported model: train, export to ONNX, check the export, calibrate.

What `robotd train` does once and its ablation (robotd.training.ablation) does for each
variant. Needs torch and onnx (extra ``train``).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

from robotd.config import Config
from robotd.training.data import FrameSet
from robotd.training.export import calibrate_covariance, check_export, export_onnx
from robotd.training.train import TrainSettings, train
from robotd.vision.cnn import resolve_model_path
from robotd.vision.model_meta import ModelMeta


def train_and_export(
    cfg: Config,
    data: FrameSet,
    settings: TrainSettings,
    work: Path,
    out: Path,
    resume: bool,
    log: Callable[[str], None],
) -> dict[str, Any]:
    """Train on ``data``, export the best net to ``out`` with its metadata; the summary dict."""
    result = train(data, settings, work, resume=resume, log=log)
    best = result.history[result.best_epoch - 1] if result.best_epoch else None
    trained = {
        "data": data.info,
        "settings": asdict(settings),
        "epochs": len(result.history),
        "best_epoch": result.best_epoch,
        "stopped": result.stopped_because,
        "train_minutes": round(result.train_seconds / 60.0, 1),
        "n_train": result.n_train,
        "n_val": result.n_val,
        "val_acc": round(best.val_acc, 4) if best else None,
        "val_loss": round(best.val_loss, 4) if best else None,
        "parameters": result.parameters,
        "date": time.strftime("%Y-%m-%d"),
    }
    meta = ModelMeta(
        input_px=settings.input_px,
        encoding=settings.encoding,
        line_mark_width_px=settings.line_mark_width_px,
        line_mark_length_px=settings.line_mark_length_px,
        ip_px=settings.ip_px,
        trained=trained,
    )
    path = export_onnx(result.net, meta, resolve_model_path(out))
    diff = check_export(result.net, path)
    log(f"exported {path} (max |p_torch - p_onnxruntime| = {diff:.2e})")
    floor = None
    if result.val_set is not None and len(result.val_set) >= 20:
        floor = calibrate_covariance(path, result.val_set, seed=settings.seed)
        log(f"covariance floor {floor:.4f} m² (95 % of validation errors in the 95 % ellipse)")
    (work / "summary.json").write_text(json.dumps(trained, indent=1), encoding="utf-8")
    return {
        "out": str(out),
        "encoding": settings.encoding_spec.tag,
        "epochs": trained["epochs"],
        "best_epoch": trained["best_epoch"],
        "stopped": trained["stopped"],
        "val_acc": trained["val_acc"],
        "val_loss": trained["val_loss"],
        "train_minutes": trained["train_minutes"],
        "parameters": result.parameters,
        "size_kb": round(path.stat().st_size / 1024.0, 1),
        "export_max_abs_diff": diff,
        "cov_floor_m2": floor,
    }
