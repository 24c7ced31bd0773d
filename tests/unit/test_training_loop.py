"""Training loop on a tiny synthetic set: it learns, stops by rule, checkpoints and resumes."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="needs the train extra (torch)")

from robotd.field import Grid  # noqa: E402
from robotd.training.batches import make_batch, soft_targets  # noqa: E402
from robotd.training.data import FrameSet  # noqa: E402
from robotd.training.model import (  # noqa: E402
    ArchSpec,
    PaperCnn,
    conv_stack_output_px,
    min_input_px,
    parameter_count,
)
from robotd.training.train import (  # noqa: E402
    CHECKPOINT,
    LOG,
    TrainSettings,
    paper_stop,
    split_train_val,
    train,
)
from robotd.vision.linemark import Encoding  # noqa: E402

PX = 61  # the smallest input the paper's four blocks accept


def test_paper_architecture_shapes() -> None:
    assert conv_stack_output_px(360) == 19  # 357/178, 175/87, 84/42, 39/19 (eq. 10-11)
    assert min_input_px() == PX and conv_stack_output_px(PX) == 1
    with pytest.raises(ValueError, match="too small"):
        conv_stack_output_px(60)
    net = PaperCnn(ArchSpec(input_px=360))
    assert net(torch.zeros(2, 3, 360, 360)).shape == (2, 108)
    # 4 convs (3->32, 3x 32->32, F=4) + dense 19*19*32->256 + 256->108.
    expect = (3 * 16 * 32 + 32) + 3 * (32 * 16 * 32 + 32) + (11552 * 256 + 256) + (256 * 108 + 108)
    assert parameter_count(net) == expect
    h = PaperCnn(ArchSpec(input_px=PX, heading_input=True))
    with pytest.raises(ValueError, match="heading"):
        h(torch.zeros(1, 3, PX, PX))
    assert h(torch.zeros(1, 3, PX, PX), torch.zeros(1, 2)).shape == (1, 108)


def test_paper_stopping_rule() -> None:
    assert not paper_stop([1.0, 0.5, 0.4], 0.001, 5)
    flat = [1.0, 0.5, 0.3, 0.3001, 0.3002, 0.3001, 0.3000, 0.3004]
    assert paper_stop(flat, 0.001, 5)
    assert not paper_stop([*flat[:-1], 0.31], 0.001, 5)


def test_split_and_soft_targets() -> None:
    tr, va = split_train_val(100, 0.1, seed=3)
    assert len(va) == 10 and len(tr) == 90 and not set(tr) & set(va)
    g = Grid()
    xy = np.array([[0.375, 0.375], [0.74, 0.375]])
    t = soft_targets(xy, g, 0.15)
    assert t.sum(axis=1) == pytest.approx(1.0)
    assert t[0, 0] > 0.99 and t[1].argmax() == 0 and 0.3 < t[1, 1] < 0.5


def synthetic_frames(n: int, seed: int) -> FrameSet:
    """Frames whose picture encodes the position: a bright square at (x, y) on black.

    Not an omni image; just something a CNN can learn in seconds, to test the loop.
    Only the 4 cells of the grid's corner block are used so that a few epochs suffice.
    """
    rng = np.random.default_rng(seed)
    g = Grid()
    x = rng.uniform(0.0, 2 * g.cell_m, n)
    y = rng.uniform(0.0, 2 * g.cell_m, n)
    images = np.zeros((n, PX, PX, 3), np.uint8)
    for i in range(n):
        u = int(8 + x[i] / (2 * g.cell_m) * 40)
        v = int(8 + y[i] / (2 * g.cell_m) * 40)
        images[i, v : v + 8, u : u + 8] = 255
    theta = rng.uniform(-np.pi, np.pi, n)
    return FrameSet(images, x, y, theta, g.cells_of(x, y), np.ones(n), {"data_seed": seed})


def test_make_batch_applies_encoding_with_jitter() -> None:
    fs = synthetic_frames(8, 0)
    enc = Encoding("linemark", 20, 160)
    b = make_batch(fs, np.arange(8), enc)
    assert b.image.shape == (8, 3, PX, PX) and b.image.dtype == np.float32
    assert b.image.max() <= 1.0 and b.heading is None
    assert (b.image[:, 2] == 1.0).any() and b.cell.tolist() == fs.cell.tolist()
    with pytest.raises(ValueError, match="rng"):
        make_batch(fs, np.arange(8), enc, heading_noise_rad=0.1)
    hb = make_batch(fs, np.arange(8), Encoding("heading"))
    assert hb.heading is not None and hb.heading.shape == (8, 2)


def test_train_learns_checkpoints_and_resumes(tmp_path: Path) -> None:
    frames = synthetic_frames(400, 1)
    s = TrainSettings(
        input_px=PX,
        encoding="none",
        batch_size=32,
        lr=2e-3,
        max_epochs=2,
        max_minutes=5.0,
        heading_noise_deg=0.0,
        bf16=False,
        seed=0,
        threads=1,
        schedule="plateau",
    )
    logs: list[str] = []
    res = train(frames, s, tmp_path, log=logs.append)
    assert len(res.history) == 2 and res.stopped_because == "max_epochs"
    assert res.history[-1].loss < res.history[0].loss
    assert res.history[-1].val_acc > 0.4  # 4 classes in play: chance is 0.25
    assert (tmp_path / CHECKPOINT).exists()
    lines = (tmp_path / LOG).read_text().splitlines()
    assert [json.loads(x)["epoch"] for x in lines] == [1, 2]
    assert any("epoch   2" in m for m in logs)
    # Resume with a higher cap: carries on at epoch 3 with the same history.
    more = train(frames, replace(s, max_epochs=3), tmp_path, resume=True, log=logs.append)
    assert [h.epoch for h in more.history] == [1, 2, 3]
    assert any("resumed" in m for m in logs)
    with pytest.raises(ValueError, match="other settings"):
        train(frames, replace(s, lr=0.5), tmp_path, resume=True, log=logs.append)


def test_cosine_schedule_reaches_zero(tmp_path: Path) -> None:
    s = TrainSettings(
        input_px=PX, encoding="none", batch_size=50, lr=1e-3, max_epochs=2,
        heading_noise_deg=0.0, bf16=False, threads=1, label_sigma_m=0.2,
    )  # fmt: skip
    res = train(synthetic_frames(100, 2), s, tmp_path, log=lambda m: None)
    # lr is logged at the end of each epoch: half-way down the cosine, then at 0.
    assert [h.lr for h in res.history] == pytest.approx([5e-4, 0.0], abs=1e-9)
    with pytest.raises(ValueError, match="other settings"):
        train(synthetic_frames(100, 2), replace(s, max_epochs=3), tmp_path, resume=True)


def test_train_rejects_wrong_image_size(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="input_px"):
        train(synthetic_frames(20, 0), TrainSettings(input_px=96), tmp_path, log=lambda m: None)
