"""Every line fix of a window of a match, with the CNN fix and the filter around it.

    .venv/bin/python scripts/line_fix_trace.py SEED [section.key=value ...]
    T0=160.3 T1=163.1 .venv/bin/python scripts/line_fix_trace.py 11016

Runs the 300 s simulated match of that seed (robotd.sim.match), prints the kidnapping and
the five worst errors away from it (more than 3 s after it), then for each frame captured
in [T0, T1] (match seconds; default: the worst error's time - 1.0 s to + 0.3 s): the line
fix's error against the truth, A(ccepted) or R(efused), its inliers, inlier share and
largest std; the filter's live error before and after the frame's fixes; the CNN fix
(accepted, error, top-class probability); whether a slip episode runs; the filter's
position std. The trace behind docs/FUSION.md's session-11 readings of seeds 10401, 11003,
11006 and 11016. A research aid, not part of the daemon: it wraps a private method of the
match rig.
"""

from __future__ import annotations

import math
import os
import sys
from typing import Any

import numpy as np

from robotd.config import load_config
from robotd.sim import match
from robotd.sim.match_report import errors

DURATION_S = 300.0  # the kidnapping's time depends on the duration: keep the evaluation's


def main(argv: list[str]) -> None:
    seed = int(argv[0])
    cfg = load_config(None, overrides=argv[1:])
    rows: list[tuple[Any, ...]] = []
    deliver = match._MatchRig._deliver

    def delivering(self: Any, p: Any) -> None:
        before = self._live_error()
        accepted0 = self.ekf.stats.accepted.get("line_fix", 0)
        deliver(self, p)
        lf = p.line_fix
        line = None
        if lf is not None:
            err = math.hypot(lf.xy[0] - p.true_xy[0], lf.xy[1] - p.true_xy[1])
            ok = self.ekf.stats.accepted.get("line_fix", 0) > accepted0
            sd = math.sqrt(float(np.linalg.eigvalsh(lf.cov)[-1]))
            line = (err, ok, lf.inliers, lf.share, sd)
        e = self.ekf.estimate(self.clock.now_ns())
        rows.append(((p.t_capture_ns - self.t_start_ns) / 1e9, line, before,
                     self._live_error(), self.trace.fixes[-1], self.ekf._slip.active,
                     e.sigma_xy_m))  # fmt: skip

    match._MatchRig._deliver = delivering  # type: ignore[method-assign]
    trace = match._MatchRig(cfg, DURATION_S, seed).run()
    t, pos, _ = errors(trace)
    k = trace.kidnap_t_s
    print(f"kidnap at {k:.2f} s, detected at {trace.detections_s}")
    shown: list[float] = []
    for i in np.argsort(-pos):
        if k <= t[i] <= k + 3.0 or any(abs(t[i] - s) < 1.0 for s in shown):
            continue
        shown.append(float(t[i]))
        print(f"error {pos[i]:.3f} m at {t[i]:.2f} s")
        if len(shown) >= 5:
            break
    t0 = float(os.environ.get("T0", shown[0] - 1.0))
    t1 = float(os.environ.get("T1", shown[0] + 0.3))
    for ts, line, before, after, cnn, slipping, sd in rows:
        if not t0 <= ts <= t1:
            continue
        head = "no line fix" + " " * 44
        if line is not None:
            err, ok, inl, share, lsd = line
            head = (f"line err {err:.3f} {'A' if ok else 'R'} inliers {inl:3d} share "
                    f"{share:.2f} sd {lsd:.3f}")  # fmt: skip
        verdict = "-" if cnn[1] is None else ("A" if cnn[1] else "R")
        print(f"{ts:7.2f} {head} | filter {before:.2f} -> {after:.2f} | cnn {verdict} err "
              f"{cnn[3]:.2f} p {cnn[4]:.2f} | slip {int(slipping)} std {sd:.2f}")  # fmt: skip


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
