"""The accelerated soak: 30 minutes of match in simulated time through the daemon's parts.

The daemon itself runs on the wall clock (its loops, the MCU link's timeouts, the threads
of the simulated robot) and needs about a core at real time, so it cannot be soaked for
30 minutes faster than real time; ``test_soak.py`` soaks the running daemon for a short
real-time stretch and this module soaks, for the full match length, every part that does
per-event work and could grow with time, at the daemon's own rates:

- the microcontroller model (firmware_iface.mcu_model.McuModel: motors, encoders,
  watchdog) and the real wire codec both ways: every WHEEL_SPEEDS the controller sends is
  encoded, decoded by the MCU's FrameDecoder and applied; every ODOMETRY / STATUS the
  MCU sends is encoded, decoded by the host's FrameDecoder and turned into wheel speeds
  the way robotd.daemon.mcu_bridge does;
- the world (robotd.sim.world.World, slip, other robots) at 200 Hz;
- the filter (robotd.fusion.PoseEkf): gyro at 200 Hz (true rate + noise), odometry at the
  MCU's telemetry rate, and position fixes at 12 Hz from the true position + 0.1 m noise
  applied 80 ms late (the replay path the CNN's results take);
- control (robotd.control.MotionController + SafetyGate) at 100 Hz driving to random goals;
- health (robotd.daemon.health: rates, latencies, faults), the pose message at 100 Hz and
  the health message at 1 Hz built and JSON-encoded (robotd.net.schema), and one command
  per second parsed and validated (valid and malformed ones).

Not in it: rendering and the CNN (replaced by the fixes above), sockets, threads. RSS is
sampled every simulated minute. Run ``python -m tests.reliability.soak --duration 1800``;
it prints one JSON object.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import time
from typing import Any, Final

import numpy as np

PHYSICS_DT_S: Final = 0.005  # world, gyro: 200 Hz
CONTROL_EVERY: Final = 2  # 100 Hz
VISION_EVERY: Final = 17  # ~12 Hz
VISION_DELAY_NS: Final = 80_000_000
VISION_SIGMA_M: Final = 0.1
GYRO_NOISE_RAD_S: Final = 0.002
GOAL_TIMEOUT_S: Final = 8.0
SAMPLE_EVERY_S: Final = 60.0
WARMUP_S: Final = 120.0
T0_NS: Final = 1_000_000_000
AREA: Final = (1.0, 1.0, 5.75, 8.0)  # goals inside the grid (m)
COMMANDS: Final = (
    b'{"cmd": "status"}', b'{"cmd": "goto", "x": 3.0, "y": 4.0}', b'{"cmd": "goto", "x": "far"}',
    b'{"cmd": "set_rate", "hz": 1e9}', b'not json', b'{"cmd": "velocity", "vx": 0.1, "vy": 0, "omega": 0}',
)  # fmt: skip


def rss_mb() -> float:
    """Resident set size of this process now (MB), from /proc."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 1e6


def _wrap_i32(d: int) -> int:
    return ((d + 0x8000_0000) & 0xFFFF_FFFF) - 0x8000_0000


def run_soak(duration_s: float, seed: int = 0) -> dict[str, Any]:
    """Run the soak for ``duration_s`` simulated seconds; the figures as a JSON-ready dict.

    RSS is sampled every SAMPLE_EVERY_S (more often in short runs); the growth is measured
    from the first sample after the warm-up (the first quarter, at most WARMUP_S): allocator
    pools, the filter's history window and the meters' windows fill during it.
    """
    from firmware_iface import codec
    from firmware_iface import messages as m
    from firmware_iface.mcu_model import McuModel
    from robotd.config import load_config
    from robotd.control.motion import MotionController
    from robotd.daemon.health import Health
    from robotd.fusion.ekf import PoseEkf
    from robotd.net.schema import CommandLimits, encode, parse_command, pose_message
    from robotd.sim.world import World

    clock = {"ns": T0_NS}
    # No other robots: the soak has no obstacle avoidance (run_match's driver has), and
    # collisions would make the filter re-initialise for reasons that are not the soak's.
    cfg = load_config(env={}, overrides=["sim.opponents=0"])
    rng = np.random.default_rng(seed)
    world = World(cfg, seed)
    mcu = McuModel(ticks_per_rev=cfg.drive.ticks_per_rev, t_s=0.0)
    to_mcu, from_mcu = codec.FrameEncoder(), codec.FrameEncoder()
    mcu_rx = codec.FrameDecoder(on_error=lambda _e: mcu.note_rx_error())
    host_rx = codec.FrameDecoder()
    ekf = PoseEkf.from_config(cfg)
    ctl = MotionController(cfg)
    gate = ctl.gate
    health = Health(clock_ns=lambda: clock["ns"])
    limits = CommandLimits.from_config(cfg)
    pending: list[tuple[int, np.ndarray]] = []
    prev_odo: tuple[int, tuple[int, ...]] | None = None
    counts = {"wire_frames": 0, "odometry": 0, "gyro": 0, "fixes": 0, "fixes_accepted": 0,
              "goals": 0, "goals_reached": 0, "poses": 0, "healths": 0, "commands": 0,
              "payload_bytes": 0}  # fmt: skip
    samples: list[tuple[float, float]] = []

    def now_s() -> float:
        return (clock["ns"] - T0_NS) / 1e9

    def to_host(msgs: list[m.Message]) -> list[m.Message]:
        data = b"".join(from_mcu.encode(x) for x in msgs)
        counts["wire_frames"] += len(msgs)
        return host_rx.feed(data)

    # start: robot placed, filter told, motion allowed (what the operator does at kick-off)
    start = (3.0, 4.5, math.pi / 2)
    world.kidnap(*start)
    ekf.set_pose(clock["ns"], *start)
    to_host(mcu.boot(0.0))
    gate.start(clock["ns"])
    goal_t = -1e9
    wall0 = time.perf_counter()
    n_steps = round(duration_s / PHYSICS_DT_S)
    next_sample = 0.0
    sample_every = min(SAMPLE_EVERY_S, duration_s / 8)
    warmup = min(WARMUP_S, duration_s / 4)
    for k in range(n_steps):
        t_ns = clock["ns"]
        t_s = now_s()
        if t_s >= next_sample:
            gc.collect()
            samples.append((t_s, rss_mb()))
            next_sample += sample_every
        # --- control at 100 Hz -----------------------------------------------------------
        if k % CONTROL_EVERY == 0:
            if ctl.mode == "idle" or t_s - goal_t > GOAL_TIMEOUT_S:
                gx, gy = rng.uniform(AREA[0], AREA[2]), rng.uniform(AREA[1], AREA[3])
                ctl.goto(t_ns, float(gx), float(gy), float(rng.uniform(-math.pi, math.pi)))
                goal_t = t_s
                counts["goals"] += 1
            est = ekf.estimate(t_ns)
            gate.pose_seen(t_ns, est.sigma_xy_m)
            step = ctl.step(t_ns, est.x, est.y, est.theta)
            counts["goals_reached"] += int(step.goal_reached and ctl.mode == "idle")
            w = step.output.wheel_rad_s
            frame = to_mcu.encode(m.WheelSpeeds(wheel_rad_s=tuple(float(v) for v in w)))  # type: ignore[arg-type]
            for msg in mcu_rx.feed(frame):
                to_host(mcu.handle(msg, t_s))
            health.component("control").tick("ticks")
            # the pose message, as the publisher builds it
            cov = [float(c) for c in est.cov3.reshape(-1)]
            pose = pose_message(robot="soak", seq=counts["poses"], t=time.time(), x=est.x,
                                y=est.y, theta=est.theta, vx=est.vx, vy=est.vy,
                                omega=est.omega, cov=cov, source=est.source, cell=None,
                                cell_p=None)  # fmt: skip
            counts["payload_bytes"] += len(encode(pose))
            counts["poses"] += 1
            health.component("publisher").tick("pose")
        # --- MCU telemetry -> odometry, as McuBridge does ---------------------------------
        for msg in to_host(mcu.advance(t_s + PHYSICS_DT_S)):
            if isinstance(msg, m.Odometry):
                health.component("mcu").tick("odometry")
                if prev_odo is not None:
                    dt = ((msg.mcu_time_us - prev_odo[0]) & 0xFFFF_FFFF) / 1e6
                    if 0 < dt <= 0.5:
                        dticks = np.array([_wrap_i32(b - a) for a, b in
                                           zip(prev_odo[1], msg.ticks, strict=True)])  # fmt: skip
                        wheels = dticks * (2 * math.pi / cfg.drive.ticks_per_rev) / dt
                        ekf.update_wheels(t_ns, wheels)
                        gate.sensor_seen("odometry", t_ns)
                        counts["odometry"] += 1
                prev_odo = (msg.mcu_time_us, msg.ticks)
                gate.mcu_seen(t_ns)
            elif isinstance(msg, m.Status) and msg.faults:
                health.component("mcu").fault("status_faults")
        # --- world and gyro at 200 Hz ----------------------------------------------------
        world.step(PHYSICS_DT_S, np.asarray(mcu.omega, dtype=np.float64))
        clock["ns"] += round(PHYSICS_DT_S * 1e9)
        t_ns = clock["ns"]
        omega = world.velocity[2] + rng.normal(0.0, GYRO_NOISE_RAD_S)
        ekf.update_gyro(t_ns, float(omega), None)
        gate.sensor_seen("gyro", t_ns)
        health.component("imu").tick("samples")
        counts["gyro"] += 1
        # --- vision: a fix captured now, delivered 80 ms later -------------------------
        if k % VISION_EVERY == 0:
            x, y, _ = world.pose
            pending.append((t_ns, np.array([x, y]) + rng.normal(0.0, VISION_SIGMA_M, 2)))
        while pending and pending[0][0] + VISION_DELAY_NS <= t_ns:
            t_cap, xy = pending.pop(0)
            ok = ekf.update_position(t_cap, xy, np.eye(2) * VISION_SIGMA_M**2, "cnn")
            counts["fixes"] += 1
            counts["fixes_accepted"] += int(ok)
            comp = health.component("vision")
            comp.tick("results")
            comp.latency_ms("frame_to_pose", VISION_DELAY_NS / 1e6)
        # --- health at 1 Hz, one command per second ----------------------------------------
        if k % 200 == 0:
            snap = {"components": health.snapshot(), "status": health.status_line()}
            counts["payload_bytes"] += len(json.dumps(snap))
            counts["healths"] += 1
            raw = COMMANDS[counts["commands"] % len(COMMANDS)]
            try:
                parse_command(raw, limits)
            except Exception as err:  # CommandError expected for the malformed ones
                health.component("commands").fault(type(err).__name__)
            counts["commands"] += 1
    wall = time.perf_counter() - wall0
    gc.collect()
    samples.append((now_s(), rss_mb()))
    x, y, _ = world.pose
    est = ekf.estimate()
    warm = [r for t, r in samples if t >= warmup]
    return {
        "match_s": now_s(),
        "wall_s": wall,
        "speedup": now_s() / wall if wall > 0 else None,
        "rss_mb": [round(r, 1) for _, r in samples],
        "rss_sample_every_s": sample_every,
        "warmup_s": warmup,
        "rss_start_mb": round(samples[0][1], 1),
        "rss_after_warmup_mb": round(warm[0], 1) if warm else None,
        "rss_end_mb": round(samples[-1][1], 1),
        "rss_growth_after_warmup_mb": round(max(warm) - warm[0], 2) if warm else None,
        "mcu_watchdog_trips": mcu.watchdog_trips,
        "mcu_rx_errors": mcu.rx_errors,
        "host_decoder_errors": host_rx.errors if hasattr(host_rx, "errors") else None,
        "gate_history": len(gate.history),
        "ekf_history_events": len(ekf._history),  # the soak watches the replay buffer
        "ekf_stats": ekf.stats.as_dict(),
        "final_error_m": math.hypot(est.x - x, est.y - y),
        **counts,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=1800.0, help="simulated seconds")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    print(json.dumps(run_soak(args.duration, args.seed), sort_keys=True))


if __name__ == "__main__":
    main()
