"""Training the localization CNN (Dikairono et al. 2020, section 4.3), with checkpoints and resume.

The paper: 90 % / 10 % training / validation split; stop when the loss changes by less
than 0.001 for 5 epochs; keep the model with the smallest loss. We watch the validation
loss (``monitor="val_loss"``; the paper's Table 1 suggests it watched the training loss,
``monitor="loss"`` does that), and add caps on epochs and wall time so a run on this
project's 2 shared CPU cores ends when planned.

Each epoch logs one line (epoch, loss, acc, val_loss, val_acc, seconds) to the console
and as JSON to ``<out>/train_log.jsonl``, and writes ``<out>/checkpoint.pt`` (model,
optimiser, history, best weights, RNG state); ``resume=True`` continues from it.

Needs torch (extra ``train``).
"""

from __future__ import annotations

import itertools
import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from robotd.field import Grid
from robotd.training.batches import Batch, iterate_batches, soft_targets
from robotd.training.data import FrameSet
from robotd.training.model import ArchSpec, PaperCnn, parameter_count
from robotd.vision.linemark import Encoding

CHECKPOINT = "checkpoint.pt"
LOG = "train_log.jsonl"
# Caps, not the recipe, may change on resume (max_epochs too, unless it shapes the cosine).
RESUME_MAY_CHANGE = frozenset({"max_minutes", "threads"})


@dataclass(frozen=True)
class TrainSettings:
    """Everything that decides a training run (stored in the checkpoint and the model)."""

    input_px: int = 96
    encoding: str = "linemark"
    line_mark_width_px: float = 20.0
    line_mark_length_px: float = 160.0
    ip_px: int = 360
    batch_size: int = 64
    lr: float = 1e-3
    weight_decay: float = 0.0
    schedule: str = "cosine"  # "cosine": lr -> 0 over max_epochs (per step); "plateau": halve
    lr_patience: int = 2  # plateau: halve after this many epochs without a new best
    max_epochs: int = 60
    max_minutes: float = 30.0
    stop_delta: float = 0.001  # the paper's rule: |Δloss| < 0.001 ...
    stop_epochs: int = 5  # ... for 5 epochs
    monitor: str = "val_loss"
    val_fraction: float = 0.1
    heading_noise_deg: float = 2.0  # the encoder sees a gyro-like heading, not the truth
    label_sigma_m: float = 0.0  # > 0: Gaussian soft labels (batches.soft_targets)
    seed: int = 0
    bf16: bool | None = None  # None: use bfloat16 autocast where the CPU has AMX/AVX512-BF16
    threads: int = 2

    @property
    def encoding_spec(self) -> Encoding:
        """The heading encoding these settings train."""
        return Encoding(
            self.encoding, self.line_mark_width_px, self.line_mark_length_px, self.ip_px
        )

    @property
    def arch(self) -> ArchSpec:
        """The network shape."""
        return ArchSpec(input_px=self.input_px, heading_input=self.encoding == "heading")


@dataclass
class EpochRecord:
    """One line of the training log."""

    epoch: int
    loss: float
    acc: float
    val_loss: float
    val_acc: float
    seconds: float
    lr: float


@dataclass
class TrainResult:
    """What :func:`train` returns: the best network and the history."""

    net: PaperCnn
    history: list[EpochRecord]
    best_epoch: int
    stopped_because: str
    train_seconds: float
    n_train: int
    n_val: int
    parameters: int
    val_set: FrameSet | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def cpu_has_bf16() -> bool:
    """True when this CPU runs bfloat16 matmuls natively (AMX or AVX512-BF16)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            flags = fh.read()
    except OSError:
        return False
    return "amx_bf16" in flags or "avx512_bf16" in flags


def split_train_val(n: int, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The paper's 90/10 split as index arrays (deterministic for a seed)."""
    order = np.random.default_rng(seed).permutation(n)
    n_val = max(1, round(n * val_fraction)) if val_fraction > 0 else 0
    return np.sort(order[n_val:]), np.sort(order[:n_val])


def paper_stop(history: list[float], delta: float, epochs: int) -> bool:
    """Section 4.3: the monitored loss changed by < ``delta`` in each of the last ``epochs``."""
    if len(history) <= epochs:
        return False
    recent = history[-(epochs + 1) :]
    return all(abs(b - a) < delta for a, b in itertools.pairwise(recent))


def _tensors(b: Batch, channels_last: bool) -> tuple[torch.Tensor, torch.Tensor | None]:
    x = torch.from_numpy(b.image)
    if channels_last:
        x = x.contiguous(memory_format=torch.channels_last)
    h = torch.from_numpy(b.heading) if b.heading is not None else None
    return x, h


def _loss(logits: torch.Tensor, b: Batch, grid: Grid, sigma_m: float) -> torch.Tensor:
    if sigma_m > 0:
        target = torch.from_numpy(soft_targets(b.xy, grid, sigma_m))
        return -(target * F.log_softmax(logits.float(), dim=1)).sum(dim=1).mean()
    return F.cross_entropy(logits.float(), torch.from_numpy(b.cell))


def evaluate_loss(
    net: PaperCnn, frames: FrameSet, settings: TrainSettings, *, bf16: bool
) -> tuple[float, float]:
    """(mean cross-entropy on the hard labels, accuracy) of ``net`` on ``frames``."""
    net.eval()
    total, correct, n = 0.0, 0, 0
    with torch.no_grad():
        for b in iterate_batches(frames, 256, settings.encoding_spec):
            x, h = _tensors(b, bf16)
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                logits = net(x, h)
            y = torch.from_numpy(b.cell)
            total += float(F.cross_entropy(logits.float(), y, reduction="sum"))
            correct += int((logits.argmax(dim=1) == y).sum())
            n += len(b.cell)
    return total / max(n, 1), correct / max(n, 1)


def train(
    frames: FrameSet,
    settings: TrainSettings,
    out_dir: str | Path,
    *,
    resume: bool = False,
    log: Callable[[str], None] = print,
    val_frames: FrameSet | None = None,
) -> TrainResult:
    """Train on ``frames`` (split 90/10 unless ``val_frames`` is given) and return the best net.

    Writes the checkpoint and log into ``out_dir``. Raises ValueError for inconsistent
    data (image size not ``settings.input_px``).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(settings.threads)
    torch.manual_seed(settings.seed)
    if frames.images.shape[1] != settings.input_px:
        raise ValueError(
            f"frames are {frames.images.shape[1]} px, settings.input_px is {settings.input_px}"
        )
    bf16 = cpu_has_bf16() if settings.bf16 is None else settings.bf16
    if val_frames is None:
        tr_idx, va_idx = split_train_val(len(frames), settings.val_fraction, settings.seed)
        train_set, val_set = frames.subset(tr_idx), frames.subset(va_idx)
    else:
        train_set, val_set = frames, val_frames
    grid = Grid()
    net = PaperCnn(settings.arch)
    if bf16:
        net = net.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
    opt = torch.optim.Adam(net.parameters(), lr=settings.lr, weight_decay=settings.weight_decay)
    if settings.schedule not in ("cosine", "plateau"):
        raise ValueError(f"schedule {settings.schedule!r}: choose 'cosine' or 'plateau'")
    steps_per_epoch = math.ceil(len(train_set) / settings.batch_size)
    # Epoch-based (not time-based) so that a run's result does not depend on machine load.
    cosine = torch.optim.lr_scheduler.CosineAnnealingLR(
        opt, T_max=max(settings.max_epochs * steps_per_epoch, 1)
    )
    plateau = torch.optim.lr_scheduler.ReduceLROnPlateau(
        opt, factor=0.5, patience=max(settings.lr_patience, 1)
    )
    rng = np.random.default_rng(settings.seed + 1)
    history: list[EpochRecord] = []
    best_state: dict[str, torch.Tensor] | None = None
    best_value, best_epoch, elapsed = math.inf, 0, 0.0
    ckpt_path = out / CHECKPOINT
    if resume and ckpt_path.exists():
        ck = torch.load(ckpt_path, weights_only=False)
        now = asdict(settings)
        differ = {
            k: v
            for k, v in ck["settings"].items()
            if now.get(k) != v
            and k not in RESUME_MAY_CHANGE
            and not (k == "max_epochs" and settings.schedule == "plateau")
        }
        if differ:
            raise ValueError(
                f"{ckpt_path} was written with other settings {differ}; pass the same ones "
                f"or train into a new --work-dir"
            )
        net.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        cosine.load_state_dict(ck["cosine"])
        plateau.load_state_dict(ck["plateau"])
        history = [EpochRecord(**h) for h in ck["history"]]
        best_state, best_value, best_epoch = ck["best_state"], ck["best_value"], ck["best_epoch"]
        elapsed = ck["elapsed"]
        rng.bit_generator.state = ck["rng"]
        log(f"resumed from {ckpt_path} after epoch {len(history)}")
    elif (out / LOG).exists():
        (out / LOG).unlink()  # a fresh run starts a fresh log
    noise = math.radians(settings.heading_noise_deg)
    stopped = "max_epochs"
    log(
        f"training {settings.encoding_spec.tag} {settings.input_px}px on {len(train_set)} frames "
        f"(val {len(val_set)}), {parameter_count(net)} parameters, bf16={bf16}"
    )
    for epoch in range(len(history) + 1, settings.max_epochs + 1):
        if elapsed >= settings.max_minutes * 60.0:
            stopped = "time_cap"
            break
        t0 = time.monotonic()
        net.train()
        tot, correct, n = 0.0, 0, 0
        for b in iterate_batches(
            train_set, settings.batch_size, settings.encoding_spec,
            shuffle_rng=rng, heading_noise_rad=noise,
        ):  # fmt: skip
            x, h = _tensors(b, bf16)
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                logits = net(x, h)
            loss = _loss(logits, b, grid, settings.label_sigma_m)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            if settings.schedule == "cosine":
                cosine.step()
            tot += float(loss.detach()) * len(b.cell)
            correct += int((logits.argmax(dim=1) == torch.from_numpy(b.cell)).sum())
            n += len(b.cell)
        val_loss, val_acc = evaluate_loss(net, val_set, settings, bf16=bf16)
        dt = time.monotonic() - t0
        elapsed += dt
        lr_now = float(opt.param_groups[0]["lr"])
        rec = EpochRecord(epoch, tot / n, correct / n, val_loss, val_acc, round(dt, 1), lr_now)
        history.append(rec)
        value = rec.val_loss if settings.monitor == "val_loss" else rec.loss
        if settings.schedule == "plateau":
            plateau.step(value)
        if value < best_value:
            best_value, best_epoch = value, epoch
            best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
        log(
            f"epoch {epoch:3d}  loss {rec.loss:.4f}  acc {rec.acc:.4f}  val_loss "
            f"{rec.val_loss:.4f}  val_acc {rec.val_acc:.4f}  lr {lr_now:.2g}  {dt:.0f}s"
            + ("  *best" if best_epoch == epoch else "")
        )
        with (out / LOG).open("a", encoding="utf-8") as fh:
            fh.write(json.dumps(asdict(rec)) + "\n")
        torch.save(
            {
                "settings": asdict(settings),
                "model": net.state_dict(),
                "optimizer": opt.state_dict(),
                "cosine": cosine.state_dict(),
                "plateau": plateau.state_dict(),
                "history": [asdict(h) for h in history],
                "best_state": best_state,
                "best_value": best_value,
                "best_epoch": best_epoch,
                "elapsed": elapsed,
                "rng": rng.bit_generator.state,
            },
            ckpt_path.with_suffix(".tmp"),
        )
        ckpt_path.with_suffix(".tmp").replace(ckpt_path)  # never a half-written checkpoint
        monitored = [h.val_loss if settings.monitor == "val_loss" else h.loss for h in history]
        if paper_stop(monitored, settings.stop_delta, settings.stop_epochs):
            stopped = "paper_rule"
            break
    else:
        stopped = "max_epochs"
    if best_state is not None:
        net.load_state_dict(best_state)
    net = net.to(memory_format=torch.contiguous_format).eval()  # type: ignore[call-overload]
    log(f"stopped ({stopped}); best epoch {best_epoch} ({settings.monitor} {best_value:.4f})")
    return TrainResult(
        net=net,
        history=history,
        best_epoch=best_epoch,
        stopped_because=stopped,
        train_seconds=elapsed,
        n_train=len(train_set),
        n_val=len(val_set),
        parameters=parameter_count(net),
        val_set=val_set,
    )
