"""How much of a clipped push the accelerometer could not read, in simulated matches.

    .venv/bin/python scripts/clipped_pushes.py 300 9001 9002 9003 ...   # duration s, seeds

Runs each match (robotd.sim.match, ``fusion.bump_excess_m_s`` off) with two wrappers: the
fake MPU6050 records the true acceleration of every sample beyond 15 g, and the filter's
``_bump`` records each clipped axis and whether the body, the measured part added, moves
along the reading (where ``fusion.bump_excess_m_s`` would add its prior). For those axes
it prints the true unmeasured velocity change (m/s) and its RMS: the half-normal prior's
fitted scale (docs/FUSION.md: 0.20 m/s from 9 axes in seeds 9001-9016).
A research aid, not part of the daemon: it wraps private methods.
"""

from __future__ import annotations

import math
import sys
from typing import Any

import numpy as np

from robotd.config import load_config
from robotd.const import STANDARD_GRAVITY_M_S2
from robotd.fusion import ekf as ekf_module
from robotd.fusion import model as m
from robotd.fusion import resets
from robotd.sim import fake_mpu6050 as fm
from robotd.sim.match import _MatchRig

truth: dict[int, tuple[float, float]] = {}  # chip sample time (ns) -> true chip ax, ay
hits: list[tuple[int, int, float, bool, float]] = []  # t_ns, axis, reading, applies, span
now: dict[str, Any] = {"t": 0, "first": False}


def _wrap() -> None:
    sample, apply_gyro, bump = (
        fm.FakeMPU6050._sample,
        ekf_module.PoseEkf._apply_gyro,
        resets.PoseResets._bump,
    )

    def _sample(self: Any, t_ns: int, period_ns: float) -> None:
        if self._motion_fn is not None:
            delay_ns = round(fm.GYRO_DELAY_S[self._regs[fm.CONFIG] & 0x07] * 1e9)
            _, a = self._motion_fn(t_ns - delay_ns)
            if max(abs(a[0]), abs(a[1])) > 15 * STANDARD_GRAVITY_M_S2:
                truth[t_ns] = (float(a[0]), float(a[1]))
        sample(self, t_ns, period_ns)

    def _apply_gyro(self: Any, ev: Any, first: bool) -> bool:
        now["t"], now["first"] = ev.t_ns, first
        return bool(apply_gyro(self, ev, first))

    def _bump(self: Any, ax: float, ay: float, span_s: float = 0.0, rails: int = 0) -> None:
        if now["first"]:
            u, v = float(self._kf.x[m.U]), float(self._kf.x[m.V])
            for bit, axis, a, vel in ((resets.RAIL_X, 0, ax, u), (resets.RAIL_Y, 1, ay, v)):
                if rails & bit:
                    hits.append((now["t"], axis, a, (vel + a * span_s) * a > 0, span_s))
        bump(self, ax, ay, span_s, rails)

    fm.FakeMPU6050._sample = _sample  # type: ignore[method-assign]
    ekf_module.PoseEkf._apply_gyro = _apply_gyro  # type: ignore[method-assign]
    resets.PoseResets._bump = _bump  # type: ignore[method-assign]


def main(argv: list[str]) -> None:
    duration_s, seeds = float(argv[0]), [int(s) for s in argv[1:]]
    _wrap()
    cfg = load_config(None, overrides=["fusion.bump_excess_m_s=0"])
    z = cfg.imu.z_sign
    excess = []
    for seed in seeds:
        truth.clear()
        hits.clear()
        _MatchRig(cfg, duration_s, seed).run()
        times = np.array(sorted(truth))
        for t_ns, axis, a, applies, span_s in hits:
            if not applies or not len(times):
                continue
            cx, cy = truth[int(times[np.argmin(np.abs(times - t_ns))])]
            true_a = -z * cx if axis == 0 else cy  # robot frame (robotd.sensors.imu.accel)
            if true_a * a > 0:
                excess.append((abs(true_a) - abs(a)) * span_s)
                print(f"seed {seed} t {t_ns / 1e9:.2f} s axis {'xy'[axis]}: {excess[-1]:.3f} m/s")
    if excess:
        x = np.array(excess)
        print(
            f"{len(x)} axes, unmeasured {np.round(np.sort(x), 3)} m/s, RMS {math.sqrt(float((x**2).mean())):.3f}"
        )


if __name__ == "__main__":
    main(sys.argv[1:])
