"""A small synthetic robot for testing and timing the EKF in isolation.

This is NOT the simulated match (that one, :mod:`robotd.evaluation.match`, renders frames and
runs the real CNN). It produces, deterministically from a seed, a smooth random motion
on the 6.75 m x 9 m grid and the sensor streams a filter sees:

- gyro at ``gyro_hz``: true turn rate + constant bias + white noise;
- wheel odometry at ``odo_hz``: true body velocity scaled by a slowly wandering slip
  factor (1 − s, s ≥ 0: wheels over-report when they slip) plus white noise;
- vision at ``vision_hz``: a *cell-level* position like the CNN's (the centre of the
  0.75 m cell the robot is in, so the error repeats while the robot stays in one cell),
  wrong cells with probability ``outlier_p``, the cell-quantisation covariance, and
  delivered ``vision_delay_s`` after capture (one inference later);
- optionally a kidnapping: at ``kidnap_at_s`` the true robot jumps by ``kidnap_offset_m``
  (heading kept, so a gyro keeps telling the truth).

Inputs are yielded in *arrival* order as :class:`Sample` records.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from robotd.angles import wrap_angle
from robotd.field import CELL_M, GRID_COLS, GRID_ROWS

QUANT_VAR_M2 = CELL_M**2 / 12.0  # variance of a uniform error over one cell


@dataclass(frozen=True)
class Sample:
    """One input (``kind`` gyro/odo/pos) or a truth record (``kind`` truth).

    ``t_ns`` is the capture time, ``arrive_ns`` when it reaches the filter. ``value``:
    gyro (rate,), odo (u, v, ω) body frame, pos (x, y, var), truth (x, y, θ).
    """

    kind: str
    t_ns: int
    arrive_ns: int
    value: tuple[float, ...]


@dataclass(frozen=True)
class ScenarioSpec:
    """Knobs of :func:`scenario`; defaults are a mid-quality robot."""

    duration_s: float = 60.0
    gyro_hz: float = 200.0
    odo_hz: float = 100.0
    vision_hz: float = 10.0
    vision_delay_s: float = 0.08
    gyro_bias_rad_s: float = 0.01
    gyro_noise_rad_s: float = 0.002
    odo_noise_m_s: float = 0.02
    slip_mean: float = 0.02
    outlier_p: float = 0.1
    max_speed_m_s: float = 1.5
    kidnap_at_s: float | None = None
    kidnap_offset_m: tuple[float, float] = (2.5, -2.0)


def scenario(spec: ScenarioSpec, seed: int) -> Iterator[Sample]:
    """Yield the samples of one run in arrival order (truth at every gyro tick)."""
    rng = np.random.default_rng(seed)
    dt = 1.0 / spec.gyro_hz
    n = int(spec.duration_s * spec.gyro_hz)
    w_x, w_y = GRID_COLS * CELL_M, GRID_ROWS * CELL_M
    x, y, th = w_x / 2, w_y / 2, math.pi / 2
    goal = rng.uniform([1.0, 1.0], [w_x - 1.0, w_y - 1.0])
    vf = np.zeros(2)
    om = 0.0
    slip = spec.slip_mean
    odo_every = max(1, round(spec.gyro_hz / spec.odo_hz))
    vis_every = max(1, round(spec.gyro_hz / spec.vision_hz))
    delay_ns = int(spec.vision_delay_s * 1e9)
    pending: list[Sample] = []
    phase = rng.uniform(0, 2 * math.pi)
    kidnapped = False
    for k in range(n):
        t = k * dt
        t_ns = round(t * 1e9)
        # Steering: head for a random goal, new goal on arrival; accel-limited.
        d = goal - (x, y)
        if np.hypot(*d) < 0.3:
            goal = rng.uniform([1.0, 1.0], [w_x - 1.0, w_y - 1.0])
        want = d / max(np.hypot(*d), 1e-9) * min(spec.max_speed_m_s, np.hypot(*d))
        dv = want - vf
        vf = vf + dv * min(1.0, 3.0 * dt / max(np.hypot(*dv), 1e-9))
        om = 1.5 * math.sin(0.4 * t + phase) + 0.8 * math.sin(1.3 * t)
        x, y, th = x + vf[0] * dt, y + vf[1] * dt, th + om * dt
        th = wrap_angle(th)
        if spec.kidnap_at_s is not None and not kidnapped and t >= spec.kidnap_at_s:
            kidnapped = True
            x = min(max(x + spec.kidnap_offset_m[0], 0.5), w_x - 0.5)
            y = min(max(y + spec.kidnap_offset_m[1], 0.5), w_y - 0.5)
            goal = np.array([x, y])
        while pending and pending[0].arrive_ns <= t_ns:
            yield pending.pop(0)
        yield Sample("truth", t_ns, t_ns, (x, y, th))
        gz = om + spec.gyro_bias_rad_s + rng.normal(0.0, spec.gyro_noise_rad_s)
        yield Sample("gyro", t_ns, t_ns, (gz,))
        if k % odo_every == 0:
            slip = float(np.clip(slip + rng.normal(0.0, 0.01), 0.0, 3 * spec.slip_mean + 0.01))
            s, c = math.sin(th), math.cos(th)
            u, v = s * vf[0] - c * vf[1], c * vf[0] + s * vf[1]  # eq. 3
            gain = 1.0 + slip
            noise = rng.normal(0.0, spec.odo_noise_m_s, 3)
            yield Sample(
                "odo", t_ns, t_ns, (gain * u + noise[0], gain * v + noise[1], gain * om + noise[2])
            )
        if k % vis_every == 0:
            col = int(np.clip(x // CELL_M, 0, GRID_COLS - 1))
            row = int(np.clip(y // CELL_M, 0, GRID_ROWS - 1))
            if rng.random() < spec.outlier_p:
                if rng.random() < 0.5:  # a neighbour cell
                    col = int(np.clip(col + rng.integers(-1, 2), 0, GRID_COLS - 1))
                    row = int(np.clip(row + rng.choice([-1, 1]), 0, GRID_ROWS - 1))
                else:  # anywhere
                    col, row = int(rng.integers(GRID_COLS)), int(rng.integers(GRID_ROWS))
            xy = ((col + 0.5) * CELL_M, (row + 0.5) * CELL_M)
            pending.append(Sample("pos", t_ns, t_ns + delay_ns, (*xy, QUANT_VAR_M2)))
    yield from pending
