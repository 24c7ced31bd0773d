"""Table 2's question on our data: does the heading help, and in which form?

Variants, all trained with the *same* data, epochs, time cap and seed (the budget is
printed with the table): the paper's conventional CNN (no line mark), line marks
w_vm x l_vm in {5, 20} x {40, 160} px (of the 360 px Ip), and beyond the paper the image
de-rotated by the gyro heading and the heading as an extra network input. Each model is
exported to ONNX and scored through onnxruntime on one held-out set rendered from a seed
never used in training (the heading given with the evaluation's gyro noise).
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from robotd.angles import wrap_angle
from robotd.config import Config
from robotd.training.data import FrameSet, render_frames
from robotd.training.evaluate import score
from robotd.training.export import predict
from robotd.training.pipeline import train_and_export
from robotd.training.train import TrainSettings
from robotd.vision.cnn import CnnLocalizer

# (encoding, w_vm, l_vm); the paper's Table 2 accuracy where it has one.
VARIANTS: tuple[tuple[str, float, float], ...] = (
    ("none", 0.0, 0.0),
    ("linemark", 5.0, 40.0),
    ("linemark", 5.0, 160.0),
    ("linemark", 20.0, 40.0),
    ("linemark", 20.0, 160.0),
    ("derotate", 0.0, 0.0),
    ("heading", 0.0, 0.0),
)
PAPER_TABLE2 = {
    "none": 0.3262,
    "lm5x40": 0.6525,
    "lm5x160": 0.6687,
    "lm20x40": 0.6725,
    "lm20x160": 0.6827,
}
EVAL_HEADING_NOISE_DEG = 1.0


def score_on_frames(
    model: Path, cfg: Config, frames: FrameSet, heading_noise_deg: float, seed: int
) -> dict[str, Any]:
    """Accuracy etc. of an ONNX model on pre-processed held-out frames (run-time encoding)."""
    loc = CnnLocalizer.from_config(cfg, model_path=model, adopt_model=True)
    rng = np.random.default_rng([seed, 2])
    theta = wrap_angle(
        frames.theta + math.radians(heading_noise_deg) * rng.normal(size=len(frames))
    )
    probs = predict(model, frames.images, theta)
    xy = np.stack([frames.x, frames.y], axis=1)
    return score(probs, xy, loc.meta.grid, loc.to_position).summary()


def run_ablation(
    cfg: Config,
    data: FrameSet,
    base: TrainSettings,
    args: argparse.Namespace,
    *,
    log: Any = print,
) -> dict[str, Any]:
    """Train every variant on ``data`` with ``base``'s budget, score on a held-out set."""
    root = Path(args.work_dir or Path(args.cache_dir) / "runs" / "ablation")
    log(f"held-out set: {args.eval_frames} frames, seed {args.eval_seed}")
    held = render_frames(cfg, args.eval_frames, args.eval_seed, out_px=(base.input_px,))
    held_out = held[base.input_px]
    rows = []
    for mode, w, length in VARIANTS:
        settings = replace(
            base,
            encoding=mode,
            line_mark_width_px=w if mode == "linemark" else base.line_mark_width_px,
            line_mark_length_px=length if mode == "linemark" else base.line_mark_length_px,
        )
        tag = settings.encoding_spec.tag
        out = root / f"{tag}.onnx"
        t0 = time.monotonic()
        summary = train_and_export(cfg, data, settings, root / tag, out, args.resume, log)
        held_score = score_on_frames(out, cfg, held_out, EVAL_HEADING_NOISE_DEG, args.eval_seed)
        rows.append(
            {
                "variant": tag,
                "paper": PAPER_TABLE2.get(tag),
                "val_acc": summary["val_acc"],
                "accuracy": held_score["accuracy"],
                "mean_error_m": held_score["mean_error_m"],
                "mirror_any": held_score["mirror_confusion"]["any"],
                "epochs": summary["epochs"],
                "train_minutes": summary["train_minutes"],
                "wall_minutes": round((time.monotonic() - t0) / 60.0, 1),
            }
        )
        log(f"{tag}: held-out accuracy {held_score['accuracy']}")
    budget = (
        f"{len(data)} frames (data seed {args.data_seed}, 90/10 split), input "
        f"{base.input_px} px, at most {base.max_epochs} epochs / {base.max_minutes:g} min each, "
        f"batch {base.batch_size}, lr {base.lr:g} ({base.schedule}), soft labels "
        f"σ {base.label_sigma_m:g} m, train heading noise "
        f"{base.heading_noise_deg:g}°; held-out {args.eval_frames} frames seed "
        f"{args.eval_seed}, heading noise {EVAL_HEADING_NOISE_DEG:g}°"
    )
    table = markdown_table(rows, budget)
    print(table)
    if args.table:
        Path(args.table).write_text(table + "\n", encoding="utf-8")
    return {"budget": budget, "rows": rows}


def markdown_table(rows: list[dict[str, Any]], budget: str) -> str:
    """The model card's ablation table."""
    head = (
        "| variant | paper Table 2 (real images) | val acc | held-out acc | mean error m "
        "| mirror confusion | epochs | train min |\n|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for r in rows:
        paper = f"{r['paper']:.4f}" if r["paper"] is not None else "-"
        lines.append(
            f"| {r['variant']} | {paper} | {r['val_acc']} | {r['accuracy']} | "
            f"{r['mean_error_m']} | {r['mirror_any']} | {r['epochs']} | {r['train_minutes']} |"
        )
    return "\n".join(lines) + f"\n\nBudget (identical for every variant): {budget}."
