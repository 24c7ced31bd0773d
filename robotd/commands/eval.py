"""`robotd eval --model M --sim N --seed S [--json]`: a CNN model on freshly rendered frames.

Renders N scenes from seed S through the omni simulator (noise, surroundings and
occluding robots on) and runs each through the full run-time pipeline (pre-processing,
the model's heading encoding, onnxruntime, probability -> position). Prints accuracy,
position error, mirror-cell confusion and calibration; with --json one JSON object is
the last line. ``--heatmap FILE.png`` writes the per-cell accuracy over the field.

The scenes of seed S come from ``default_rng(S)``, a stream no training chunk used (chunk
k of data seed D draws from ``default_rng([D, k])``); a seed equal to one of the training
renderer seeds (recorded via the metadata) is refused, since it would repeat the venues.
"""

from __future__ import annotations

import argparse
import sys

from robotd.commands.common import (
    add_config_arguments,
    add_json_argument,
    check_contact_p,
    config_from_args,
    print_json_line,
    print_table,
)
from robotd.errors import ConfigError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `robotd eval`."""
    add_config_arguments(parser)
    add_json_argument(parser)
    parser.add_argument("--model", help="ONNX file (default: vision.model)")
    parser.add_argument("--sim", type=int, default=1000, metavar="N", help="frames to render")
    parser.add_argument("--seed", type=int, default=12345, help="scene + renderer seed")
    parser.add_argument(
        "--heading-noise-deg",
        type=float,
        default=1.0,
        help="σ of the Gaussian error added to the true heading given to the model",
    )
    parser.add_argument(
        "--contact-p",
        type=float,
        default=0.0,
        help="fraction of scenes with another robot touching ours (1: only such scenes)",
    )
    parser.add_argument("--heatmap", metavar="PNG", help="write per-cell accuracy as a heat map")
    parser.add_argument("--threads", type=int, help="onnxruntime threads (default: config)")


def run(args: argparse.Namespace) -> int:
    """Evaluate and report; exit 0 (the numbers are the result, not a pass/fail)."""
    from dataclasses import replace

    from robotd.training.data import chunk_seed
    from robotd.training.evaluate import evaluate_model, heatmap_png
    from robotd.vision.cnn import CnnLocalizer

    cfg = config_from_args(args)
    if args.sim < 1:
        raise ConfigError(f"--sim {args.sim}: need at least one frame")
    check_contact_p(args.contact_p)
    if args.threads:
        cfg = replace(cfg, vision=replace(cfg.vision, intra_op_threads=args.threads))
    loc = CnnLocalizer.from_config(cfg, model_path=args.model, adopt_model=True)
    data = loc.meta.trained.get("data") or {}
    if data.get("data_seed") is not None:
        # Training chunk k used scenes from default_rng([data_seed, k]) and a renderer seeded
        # chunk_seed(data_seed, k); eval seed S uses default_rng(S) and renderer seed S, so
        # only S equal to a chunk's renderer seed would show the network a venue it knows.
        used = {chunk_seed(int(data["data_seed"]), k) for k in range(int(data.get("chunks", 1)))}
        if args.seed in used:
            raise ConfigError(
                f"--seed {args.seed} is a renderer seed of the model's training data; pick "
                f"another to evaluate on unseen frames"
            )
    report = evaluate_model(
        cfg,
        loc,
        args.sim,
        args.seed,
        heading_noise_deg=args.heading_noise_deg,
        contact_p=args.contact_p,
        progress=lambda i, n: print(f"... {i}/{n} frames", file=sys.stderr, flush=True),
    )
    s = report.summary()
    s["model"] = args.model or cfg.vision.model
    print_table(
        ["metric", "value"],
        [
            ["frames", s["n"]],
            ["cell accuracy", s["accuracy"]],
            ["accuracy within 1 cell", s["neighbour_accuracy"]],
            ["mean position error m", s["mean_error_m"]],
            ["median / p90 error m", f"{s['median_error_m']} / {s['p90_error_m']}"],
            ["arg-max centre error m", s["argmax_mean_error_m"]],
            ["mirror confusion x / y / xy", "{x} / {y} / {xy}".format(**s["mirror_confusion"])],
            ["NEES mean (2 = honest)", s["nees_mean"]],
            ["inside 95 % ellipse", s["within_2sigma"]],
            ["worst cell accuracy", s["worst_cell_accuracy"]],
            ["pipeline ms / frame", s["pipeline_ms"]],
            ["onnxruntime ms / frame (batched)", s["infer_ms"]],
        ],
    )
    if args.heatmap:
        path = heatmap_png(
            report.per_cell_accuracy,
            loc.meta.grid,
            args.heatmap,
            title=f"{loc.encoding.tag} {loc.meta.input_px}px seed {args.seed}: acc {s['accuracy']}",
            field_name=cfg.field.preset,
        )
        print(f"heat map: {path}")
        s["heatmap"] = str(path)
    if args.json:
        print_json_line(s)
    return 0
