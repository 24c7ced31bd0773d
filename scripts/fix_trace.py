"""Every CNN fix of a window of a match: its cell, confidence, error, and what it did.

    .venv/bin/python scripts/fix_trace.py 10903 134.2 135.6 [section.key=value ...]

Runs the 300 s simulated match of that seed (robotd.evaluation.match) and prints, for each usable
CNN fix captured in [T0, T1] (match seconds): the named cell and the fix (m), the truth at
capture, A(ccepted) or R(efused), the fix's error (m) and top-class probability, and the
filter's live error (m) just before and after the fix was delivered. The trace behind
docs/FUSION.md's reading of seed 10903. A research aid, not part of the daemon:
it wraps a private method of the match rig.
"""

from __future__ import annotations

import sys
from typing import Any

from robotd.config import load_config
from robotd.evaluation import match

DURATION_S = 300.0  # the kidnapping's time depends on the duration: keep the evaluation's


def main(argv: list[str]) -> None:
    seed, t0, t1 = int(argv[0]), float(argv[1]), float(argv[2])
    cfg = load_config(None, overrides=argv[3:])
    rows: list[tuple[Any, ...]] = []
    deliver = match.MatchRig._deliver_cnn

    def delivering(self: Any, p: Any) -> None:
        t_s = (p.t_capture_ns - self.t_start_ns) / 1e9
        if not (t0 <= t_s <= t1 and p.result.usable):
            deliver(self, p)
            return
        before = self._live_error()
        deliver(self, p)
        _t, accepted, _right, fix_err, prob = self.trace.fixes[-1]
        rows.append((t_s, int(p.result.cell), p.result.xy, p.true_xy, accepted, fix_err, prob,
                     before, self._live_error()))  # fmt: skip

    match.MatchRig._deliver_cnn = delivering  # type: ignore[method-assign]
    match.MatchRig(cfg, DURATION_S, seed).run()
    for t, cell, z, truth, ok, fix_err, prob, before, after in rows:
        print(f"{t:7.2f} cell {cell:3d} fix {z[0]:5.2f},{z[1]:5.2f} truth {truth[0]:5.2f},"
              f"{truth[1]:5.2f} {'A' if ok else 'R'} error {fix_err:.2f} p {prob:.2f} | "
              f"filter error {before:.2f} -> {after:.2f} m")  # fmt: skip


if __name__ == "__main__":
    if len(sys.argv) < 4:
        sys.exit(__doc__)
    main(sys.argv[1:])
