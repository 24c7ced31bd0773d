"""The line fit's accuracy on match-like rendered frames: error, NEES, refusals, wrong locks.

    .venv/bin/python scripts/linefit_accuracy.py SEED FRAMES PRIOR_SIGMA_M

Renders FRAMES randomised omni frames (scene variants, people, lighting, noise, mirror-centre
jitter, 0-3 other robots 0.5-2.5 m from ours) at random poses on the grid, gives the fit
(robotd.vision.linefit, the default config) a prior off by N(0, PRIOR_SIGMA_M) per axis
and the heading 0.5° off, and prints: frames refused; the position error's median, 90th
percentile and max (m); the NEES (mean 2 for a right covariance); fits more than 0.2 m off
(wrong locks) with their inlier share; and the inlier share of the right fits. The command
behind docs/FUSION.md's line-fit numbers (seed 1, 150 frames, 0.12 m; seed 21, 200 frames,
0.4 m). A research aid, not part of the daemon.
"""

from __future__ import annotations

import math
import sys

import numpy as np

from robotd.config.schema import Config
from robotd.sim.omni import OmniRenderer
from robotd.vision.linefit import FieldLines

WRONG_M = 0.2  # a fit further than this from the truth locked on the wrong marking


def main(argv: list[str]) -> None:
    seed, frames, prior_sigma = int(argv[0]), int(argv[1]), float(argv[2])
    cfg = Config()
    renderer = OmniRenderer(cfg, seed=seed)
    lines = FieldLines.from_config(cfg)
    assert lines is not None and lines.fit is not None
    rng = np.random.default_rng(seed)
    errs, nees, right_share, wrong = [], [], [], []
    refused = 0
    for _ in range(frames):
        x, y, th = rng.uniform(0.0, 6.75), rng.uniform(0.0, 9.0), rng.uniform(-math.pi, math.pi)
        obstacles = []
        for _ in range(int(rng.integers(0, 4))):
            a, d = rng.uniform(0, 2 * math.pi), rng.uniform(0.5, 2.5)
            obstacles.append((x + d * math.cos(a), y + d * math.sin(a), 0.25))
        image = renderer.render(x, y, th, obstacles=obstacles, rng=rng)
        off = rng.normal(0.0, prior_sigma, 2)
        white = lines.grid.whiteness(image)
        fix = lines.fit.fit(white, (x + off[0], y + off[1]), th + math.radians(0.5))
        if fix is None:
            refused += 1
            continue
        e = np.array([fix.xy[0] - x, fix.xy[1] - y])
        errs.append(float(np.hypot(*e)))
        nees.append(float(e @ np.linalg.solve(fix.cov, e)))
        if errs[-1] > WRONG_M:
            wrong.append((round(errs[-1], 3), round(fix.share, 2)))
        else:
            right_share.append(fix.share)
    err = np.asarray(errs)
    print(f"refused {refused} of {frames}; error median {np.median(err):.3f} p90 "
          f"{np.percentile(err, 90):.3f} max {err.max():.3f} m; NEES mean "
          f"{np.mean(nees):.2f} median {np.median(nees):.2f}")  # fmt: skip
    print(f"wrong locks (> {WRONG_M} m) {len(wrong)} of {len(errs)} (error m, share): {wrong}")
    pct = np.percentile(right_share, [1, 5, 50]) if right_share else []
    print("inlier share of the right fits, 1st / 5th / 50th percentile:", np.round(pct, 2))


if __name__ == "__main__":
    if len(sys.argv) < 4:
        sys.exit(__doc__)
    main(sys.argv[1:])
