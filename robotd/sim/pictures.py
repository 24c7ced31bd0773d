"""Regenerate the renderer pictures in docs/img: ``python -m robotd.sim.pictures [DIR]``.

- ``omni_plain.png``: the plain reference frame (randomize=False) at the centre spot;
- ``omni_match.png``: a randomized frame with three robots and the ball;
- ``omni_variations.png``: four randomized frames (scene variants, people, lighting,
  blur, noise, centre jitter) at one pose, half size, in a 2 x 2 grid.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import cv2
import numpy as np

from robotd.config import Config
from robotd.sim.omni import OmniRenderer


def make_pictures(out_dir: str | Path, seed: int = 5) -> list[Path]:
    """Write the pictures into ``out_dir``; returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    r = OmniRenderer(Config(), seed=seed)
    cx, cy = r.field.center
    rng = np.random.default_rng(seed)
    pics = {
        "omni_plain.png": r.render(cx, cy, math.pi / 2, randomize=False),
        "omni_match.png": r.render(
            2.2, 2.6, 1.2, obstacles=[(3.0, 3.4, 0.25), (1.2, 4.2, 0.25), (4.6, 1.6, 0.25)],
            ball=(2.6, 3.6), rng=rng,
        ),
    }  # fmt: skip
    tiles = [
        cv2.resize(r.render(5.2, 7.1, -0.7, obstacles=[(4.0, 6.0, 0.25)], rng=rng), (320, 180))
        for _ in range(4)
    ]
    pics["omni_variations.png"] = np.vstack([np.hstack(tiles[:2]), np.hstack(tiles[2:])])
    paths = []
    for name, img in pics.items():
        path = out / name
        cv2.imwrite(str(path), img, [cv2.IMWRITE_PNG_COMPRESSION, 9])
        paths.append(path)
    return paths


if __name__ == "__main__":
    for p in make_pictures(sys.argv[1] if len(sys.argv) > 1 else "docs/img"):
        print(p)
