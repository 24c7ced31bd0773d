"""Mini-batches for the CNN: heading encoding applied per draw, with gyro-like jitter.

torch-free (numpy + OpenCV); the trainer turns the arrays into tensors.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from robotd.angles import wrap_angle
from robotd.field import Grid
from robotd.training.data import FrameSet
from robotd.vision.linemark import Encoding, heading_features


@dataclass(frozen=True)
class Batch:
    """``image`` float32 (N, 3, S, S) in [0, 1]; ``heading`` (N, 2) or None; labels."""

    image: npt.NDArray[np.float32]
    heading: npt.NDArray[np.float32] | None
    cell: npt.NDArray[np.int64]
    xy: npt.NDArray[np.float64]


def encode_images(
    images: npt.NDArray[np.uint8], thetas: npt.ArrayLike, encoding: Encoding
) -> npt.NDArray[np.float32]:
    """Apply ``encoding`` to each uint8 (N, S, S, 3) image; float32 (N, 3, S, S) in [0, 1]."""
    th = np.asarray(thetas, dtype=np.float64)
    if encoding.mode in ("linemark", "derotate"):
        out = np.stack([encoding.apply(im, float(t)) for im, t in zip(images, th, strict=True)])
    else:
        out = images
    x = out.transpose(0, 3, 1, 2).astype(np.float32)
    x *= 1.0 / 255.0
    return x


def make_batch(
    frames: FrameSet,
    idx: npt.NDArray[np.int64],
    encoding: Encoding,
    *,
    heading_noise_rad: float = 0.0,
    rng: np.random.Generator | None = None,
) -> Batch:
    """The batch of frames ``idx``; the encoder sees θ + N(0, heading_noise_rad²)."""
    theta = frames.theta[idx]
    if heading_noise_rad > 0.0:
        if rng is None:
            raise ValueError("heading noise needs an rng")
        theta = wrap_angle(theta + rng.normal(0.0, heading_noise_rad, size=theta.shape))
    image = encode_images(frames.images[idx], theta, encoding)
    heading = heading_features(theta) if encoding.takes_heading_input else None
    xy = np.stack([frames.x[idx], frames.y[idx]], axis=1)
    return Batch(image, heading, frames.cell[idx], xy)


def iterate_batches(
    frames: FrameSet,
    batch_size: int,
    encoding: Encoding,
    *,
    shuffle_rng: np.random.Generator | None = None,
    heading_noise_rad: float = 0.0,
) -> Iterator[Batch]:
    """All frames once, in batches; shuffled when ``shuffle_rng`` is given."""
    n = len(frames)
    order = shuffle_rng.permutation(n) if shuffle_rng is not None else np.arange(n)
    for start in range(0, n, batch_size):
        idx = order[start : start + batch_size]
        yield make_batch(
            frames, idx, encoding, heading_noise_rad=heading_noise_rad, rng=shuffle_rng
        )


def soft_targets(
    xy: npt.NDArray[np.float64], grid: Grid, sigma_m: float
) -> npt.NDArray[np.float32]:
    """Gaussian soft labels over cells: p_i ∝ exp(-|c_i - xy|² / 2σ²) (N, n_cells).

    With σ well below a cell the label is the true cell; near a border it shares the
    mass with the neighbour, which teaches the network where in the cell it is.
    """
    centers = grid.centers()
    d2 = ((xy[:, None, :] - centers[None, :, :]) ** 2).sum(axis=2)
    logits = -d2 / (2.0 * sigma_m**2)
    logits -= logits.max(axis=1, keepdims=True)
    p = np.exp(logits)
    p /= p.sum(axis=1, keepdims=True)
    return p.astype(np.float32)
