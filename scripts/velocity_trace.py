"""The filter's velocity against the truth's and the wheels' over a window of a match.

    .venv/bin/python scripts/velocity_trace.py 10401 174.4 176.6 [section.key=value ...]

Runs the 300 s simulated match of that seed (robotd.evaluation.match) and prints, every 20 ms of
the window [T0, T1] (match seconds): the position error (m), the world's moved velocity
(contacts included), the filter's velocity, the wheels' velocity through eq. 3-5 (all
m/s, field frame), whether a slip episode is on and the count of clipped bumps so far.
The trace behind docs/FUSION.md's session-9 reading of seed 10401. A research aid, not
part of the daemon: it wraps a private method of the match rig.
"""

from __future__ import annotations

import math
import sys
from typing import Any

import numpy as np

from robotd.config import load_config
from robotd.evaluation import match

DURATION_S = 300.0  # the kidnapping's time depends on the duration: keep the evaluation's


def main(argv: list[str]) -> None:
    seed, t0, t1 = int(argv[0]), float(argv[1]), float(argv[2])
    cfg = load_config(None, overrides=argv[3:])
    rows: list[tuple[Any, ...]] = []
    record = match.MatchRig._record

    def recording(self: Any, t_ns: int, t_match: float) -> None:
        record(self, t_ns, t_match)
        if t0 <= t_match <= t1:
            e = self.ekf.estimate(max(t_ns, self.ekf.t_ns or 0))
            x, y, th = self.world.pose
            wheels = self.world.drive.body_velocity(np.asarray(self.mcu.omega), th)
            rows.append((t_match, math.hypot(x - e.x, y - e.y), *self.world.moved_velocity,
                         e.vx, e.vy, wheels[0], wheels[1], self.ekf._slip.active,
                         self.ekf.stats.bumps))  # fmt: skip

    match.MatchRig._record = recording  # type: ignore[method-assign]
    match.MatchRig(cfg, DURATION_S, seed).run()
    for t, err, tvx, tvy, evx, evy, wvx, wvy, slipping, bumps in rows[::2]:
        print(f"{t:7.2f} err {err:.3f} m  true v {tvx:+.2f},{tvy:+.2f}  est v {evx:+.2f},"
              f"{evy:+.2f}  wheels {wvx:+.2f},{wvy:+.2f}  slip {int(slipping)}  bumps {bumps}")  # fmt: skip


if __name__ == "__main__":
    if len(sys.argv) < 4:
        sys.exit(__doc__)
    main(sys.argv[1:])
