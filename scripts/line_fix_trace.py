"""Every line fix of a window of a match, with the CNN fix and the filter around it.

    .venv/bin/python scripts/line_fix_trace.py SEED [section.key=value ...]
    T0=160.3 T1=163.1 .venv/bin/python scripts/line_fix_trace.py 11016

Runs the 300 s simulated match of that seed (robotd.evaluation.match), prints the kidnapping and
the five worst errors away from it (more than 3 s after it), then for each frame captured
in [T0, T1] (match seconds; default: the worst error's time - 1.0 s to + 0.3 s): the line
fix's error against the truth, A(ccepted) or R(efused), its inliers, inlier share and
largest std; the filter's live error before and after the frame's fixes; the CNN fix
(accepted, error, top-class probability); whether a slip episode runs; the filter's
position std. The trace behind docs/FUSION.md's readings of seeds 10401, 11003,
11006 and 11016. A research aid, not part of the daemon: it wraps a private method of the
match rig and the pipeline's line-fix method.
"""

from __future__ import annotations

import math
import os
import sys
from typing import Any

import numpy as np

from robotd.config import load_config
from robotd.daemon.pipeline import Pipeline
from robotd.evaluation import match
from robotd.evaluation.report import errors

DURATION_S = 300.0  # the kidnapping's time depends on the duration: keep the evaluation's


def main(argv: list[str]) -> None:
    seed = int(argv[0])
    cfg = load_config(None, overrides=argv[1:])
    rows: dict[int, list[Any]] = {}  # capture time (ns) -> the frame's row
    rigs: list[Any] = []
    deliver_cnn = match.MatchRig._deliver_cnn
    line_fix = Pipeline.line_fix

    def delivering(self: Any, f: Any) -> None:
        if not rigs:
            rigs.append(self)
        before = self._live_error()
        deliver_cnn(self, f)
        e = self.ekf.estimate(max(self.clock.now_ns(), self.ekf.t_ns or 0))
        rows[f.t_capture_ns] = [(f.t_capture_ns - self.t_start_ns) / 1e9, None, before,
                                self._live_error(), self.trace.fixes[-1],
                                self.ekf._slip.active, e.sigma_xy_m, f.true_xy]  # fmt: skip

    def fixing(self: Any, t_ns: int, lf: Any) -> bool:
        ok = line_fix(self, t_ns, lf)
        row = rows.get(t_ns)
        if row is not None and rigs:
            tx, ty = row[7]
            err = math.hypot(lf.xy[0] - tx, lf.xy[1] - ty)
            sd = math.sqrt(float(np.linalg.eigvalsh(lf.cov)[-1]))
            row[1] = (err, ok, lf.inliers, lf.share, sd)
            row[3] = rigs[0]._live_error()  # after the frame's last fix
        return bool(ok)

    match.MatchRig._deliver_cnn = delivering  # type: ignore[method-assign]
    Pipeline.line_fix = fixing  # type: ignore[method-assign]
    trace = match.MatchRig(cfg, DURATION_S, seed).run()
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
    for ts, line, before, after, cnn, slipping, sd, _truth in rows.values():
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
