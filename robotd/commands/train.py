"""`robotd train`: render a data set, train the localization CNN, export it to ONNX.

Needs the ``train`` extra (torch, onnx). Typical use (the model card's command):

    robotd train --data-seed 1 --frames 30000 --input-px 96 --encoding derotate \\
        --out models/robotd-cnn.onnx

Data chunks are cached under ``--cache-dir`` (never in the repo) and reused; training
writes its checkpoint and log into ``--work-dir`` and ``--resume`` continues it.
``--ablation`` runs Table 2's comparison instead (robotd.training.ablation).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path
from typing import Any

from robotd.cache import cache_dir
from robotd.commands.common import (
    add_config_arguments,
    add_json_argument,
    check_contact_p,
    config_from_args,
    print_json_line,
    print_table,
)
from robotd.errors import ConfigError, RobotdError
from robotd.vision.linemark import ENCODINGS


def default_cache_dir() -> str:
    """``--cache-dir``'s default: $ROBOTD_DATA_DIR, else the XDG cache's ``cnn`` folder."""
    return os.environ.get("ROBOTD_DATA_DIR") or str(cache_dir("cnn"))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `robotd train`."""
    add_config_arguments(parser)
    add_json_argument(parser)
    g = parser.add_argument_group("data")
    g.add_argument("--data-seed", type=int, default=1, help="names the training set exactly")
    g.add_argument("--frames", type=int, default=30000, help="frames to render (90/10 split)")
    g.add_argument(
        "--cache-dir",
        default=default_cache_dir(),
        help="where rendered chunks live (default: $ROBOTD_DATA_DIR, else "
        "$XDG_CACHE_HOME/robotd/cnn or ~/.cache/robotd/cnn)",
    )
    g.add_argument("--workers", type=int, default=2, help="rendering processes")
    g.add_argument(
        "--contact-p",
        type=float,
        default=0.0,
        help="fraction of scenes with another robot touching ours (0.5-0.7 m, centres)",
    )
    m = parser.add_argument_group("model")
    m.add_argument("--input-px", type=int, default=96, help="CNN input side (paper: 360)")
    m.add_argument("--encoding", choices=ENCODINGS, default="linemark")
    m.add_argument(
        "--line-mark",
        nargs=2,
        type=float,
        metavar=("W", "L"),
        help="w_vm l_vm in px of the 360 px Ip (default: vision.line_mark_*_px)",
    )
    t = parser.add_argument_group("training")
    t.add_argument("--epochs", type=int, default=60, help="max epochs")
    t.add_argument("--max-minutes", type=float, default=30.0, help="wall-time cap")
    t.add_argument("--batch", type=int, default=64)
    t.add_argument("--lr", type=float, default=1e-3)
    t.add_argument("--heading-noise-deg", type=float, default=2.0, help="gyro jitter in training")
    t.add_argument("--label-sigma-m", type=float, default=0.0, help=">0: soft labels")
    t.add_argument("--monitor", choices=("val_loss", "loss"), default="val_loss")
    t.add_argument("--schedule", choices=("cosine", "plateau"), default="cosine", help="lr")
    t.add_argument("--seed", type=int, default=0, help="weights init, shuffling, split")
    t.add_argument("--threads", type=int, default=2, help="torch threads")
    t.add_argument("--work-dir", help="checkpoint + log (default: <cache-dir>/runs/<tag>)")
    t.add_argument("--resume", action="store_true", help="continue from the checkpoint")
    parser.add_argument("--out", default="models/robotd-cnn.onnx", help="ONNX file to write")
    a = parser.add_argument_group("ablation")
    a.add_argument("--ablation", action="store_true", help="run Table 2's variants instead")
    a.add_argument("--eval-frames", type=int, default=2000, help="ablation: held-out frames")
    a.add_argument("--eval-seed", type=int, default=777, help="ablation: held-out seed")
    a.add_argument("--table", help="ablation: write the markdown table here")


def run(args: argparse.Namespace) -> int:
    """Train (or run the ablation); prints progress, a summary table and --json last."""
    try:
        import torch  # noqa: F401
    except ImportError as err:
        raise RobotdError("robotd train needs the train extra: pip install -e '.[train]'") from err
    import cv2

    from robotd.training.data import build_dataset
    from robotd.training.pipeline import train_and_export
    from robotd.training.train import TrainSettings

    cv2.setNumThreads(1)  # torch owns the cores; OpenCV's pool would fight it
    cfg = config_from_args(args)
    if args.frames < 20:
        raise ConfigError(f"--frames {args.frames}: need at least 20 frames (10 % validate)")
    check_contact_p(args.contact_p)
    w, length = args.line_mark or (cfg.vision.line_mark_width_px, cfg.vision.line_mark_length_px)
    settings = TrainSettings(
        input_px=args.input_px,
        encoding=args.encoding,
        line_mark_width_px=float(w),
        line_mark_length_px=float(length),
        ip_px=cfg.vision.ip_px,
        batch_size=args.batch,
        lr=args.lr,
        max_epochs=args.epochs,
        max_minutes=args.max_minutes,
        monitor=args.monitor,
        schedule=args.schedule,
        heading_noise_deg=args.heading_noise_deg,
        label_sigma_m=args.label_sigma_m,
        seed=args.seed,
        threads=args.threads,
    )

    def log(msg: str) -> None:
        print(msg, flush=True)

    t0 = time.monotonic()
    data = build_dataset(
        cfg,
        args.frames,
        args.data_seed,
        args.cache_dir,
        out_px=(args.input_px,),
        workers=args.workers,
        log=log,
        contact_p=args.contact_p,
    )[args.input_px]
    data_s = time.monotonic() - t0
    if args.ablation:
        from robotd.training.ablation import run_ablation

        summary = run_ablation(cfg, data, settings, args, log=log)
        if args.json:
            print_json_line(summary)
        return 0
    tag = _tag(settings, args.data_seed, args.contact_p)
    work = Path(args.work_dir or Path(args.cache_dir) / "runs" / tag)
    summary = train_and_export(cfg, data, settings, work, Path(args.out), args.resume, log)
    summary["data_s"] = round(data_s, 1)
    print_table(
        ["model", "encoding", "input px", "epochs", "val acc", "train min", "size kB"],
        [
            [
                summary["out"],
                summary["encoding"],
                settings.input_px,
                summary["epochs"],
                summary["val_acc"],
                summary["train_minutes"],
                summary["size_kb"],
            ]
        ],
    )
    if args.json:
        print_json_line(summary)
    return 0


def _tag(settings: Any, data_seed: int, contact_p: float = 0.0) -> str:
    contact = f"_c{contact_p:g}" if contact_p else ""
    return (
        f"{settings.encoding_spec.tag}_{settings.input_px}px_d{data_seed}{contact}_s{settings.seed}"
    )
