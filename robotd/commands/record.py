"""`robotd record`: record a real dataset on the robot (the paper's section 4.1 recorder).

Frames come from the omni camera (``[camera]`` in the config: v4l2 on the robot, or a
``file`` recording); labels from the base station's global-camera pose topic on ZeroMQ
(``--endpoint``, ``--topic``; JSON with x, y, theta and t in unix seconds). Frames and labels
are matched by timestamp and written in the dataset layout (robotd/sim/recording.py),
until ``--duration`` seconds, Ctrl-C, the end of a file recording, or the disk cap.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import time
from typing import Any

from robotd.commands.common import (
    add_config_arguments,
    add_json_argument,
    config_from_args,
    print_json_line,
    print_table,
)

DEFAULT_TOPIC = "gpose"
FRAME_TIMEOUT_S = 2.0  # a camera silent this long is reported (and waited for again)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `robotd record`."""
    add_config_arguments(parser)
    parser.add_argument("--out", required=True, metavar="DIR", help="dataset directory")
    parser.add_argument(
        "--endpoint", required=True, help="base-station PUB endpoint, e.g. tcp://base:5560"
    )
    parser.add_argument(
        "--topic", default=DEFAULT_TOPIC, help=f"label topic (default {DEFAULT_TOPIC})"
    )
    parser.add_argument(
        "--duration", type=float, default=0.0, help="stop after S seconds (0: no limit)"
    )
    parser.add_argument(
        "--max-mb", type=float, default=2000.0, help="disk cap in MB (default 2000)"
    )
    parser.add_argument(
        "--min-free-mb", type=float, default=200.0, help="stop below this free space"
    )
    parser.add_argument(
        "--max-gap-s", type=float, default=0.1, help="label must be this close on each side"
    )
    parser.add_argument(
        "--clock-offset-s",
        type=float,
        default=0.0,
        help="base-station clock minus ours (s), if they are not NTP-synced",
    )
    parser.add_argument(
        "--label-latency-s", type=float, default=0.05, help="age of a label without 't' on arrival"
    )
    parser.add_argument("--format", choices=("jpg", "png"), default="jpg")
    parser.add_argument("--quality", type=int, default=90)
    add_json_argument(parser)


async def record(
    source: Any,
    recorder: Any,
    *,
    endpoint: str,
    topic: str,
    robot: str,
    duration_s: float = 0.0,
    clock_offset_s: float = 0.0,
    label_latency_s: float = 0.05,
    frame_timeout_s: float = FRAME_TIMEOUT_S,
) -> None:
    """Run the recording loop until the duration, the source's end, or the disk cap.

    ``source``: a started-or-not FrameSource (``start``, ``async next_frame``, ``close``);
    ``recorder``: a :class:`robotd.sim.recording.Recorder`. Encoding and writing run in
    a worker thread so the loop never blocks.
    """
    import zmq
    import zmq.asyncio

    from robotd.errors import SensorTimeoutError
    from robotd.sensors.camera import EndOfStream
    from robotd.sim.recording import parse_label

    ctx = zmq.asyncio.Context.instance()
    sub = ctx.socket(zmq.SUB)
    sub.setsockopt(zmq.LINGER, 0)
    sub.setsockopt(zmq.SUBSCRIBE, topic.encode())
    sub.connect(endpoint)
    offset_ns = recorder.wall_to_mono_ns + round(clock_offset_s * 1e9)
    latency_ns = round(label_latency_s * 1e9)
    stop = asyncio.Event()

    async def labels() -> None:
        while not stop.is_set():
            try:
                async with asyncio.timeout(0.2):
                    parts = await sub.recv_multipart()
            except TimeoutError:
                continue
            if len(parts) != 2 or parts[0] != topic.encode():
                recorder.stats.bad_labels += 1
                continue
            try:
                label = parse_label(
                    parts[1], robot=robot, wall_to_mono_ns=offset_ns, latency_ns=latency_ns,
                    now_ns=time.monotonic_ns(),
                )  # fmt: skip
            except ValueError:
                recorder.stats.bad_labels += 1
                continue
            if label is not None:
                recorder.add_label(label)

    async def frames() -> None:
        t_end = time.monotonic() + duration_s if duration_s > 0 else float("inf")
        while time.monotonic() < t_end and not recorder.stats.stopped:
            try:
                frame = await source.next_frame(
                    min(frame_timeout_s, max(t_end - time.monotonic(), 0.01))
                )
            except EndOfStream:
                break
            except SensorTimeoutError as err:
                if time.monotonic() < t_end:
                    print(f"robotd record: {err}", file=sys.stderr)
                continue
            recorder.add_frame(frame.t_ns, frame.image)
            await asyncio.to_thread(recorder.process, time.monotonic_ns())
        # Give the last frames the chance of a label after them, then flush.
        await asyncio.sleep(min(recorder.max_wait_ns / 1e9, 1.0))
        await asyncio.to_thread(recorder.process, time.monotonic_ns(), final=True)
        stop.set()

    source.start()
    try:
        await asyncio.gather(labels(), frames())
    finally:
        stop.set()
        sub.close(0)
        source.close()


def run(args: argparse.Namespace) -> int:
    """Record; prints a summary table, with --json a JSON line."""
    from dataclasses import asdict

    from robotd.errors import ConfigError
    from robotd.sensors import open_camera
    from robotd.sim.recording import Recorder

    cfg = config_from_args(args)
    if cfg.camera.backend == "sim":
        raise ConfigError(
            "robotd record records a real camera: set camera.backend to 'v4l2' (or 'file' for "
            "a video); simulated sets come from `robotd dataset`"
        )
    if args.max_mb <= 0:
        raise ConfigError(f"--max-mb {args.max_mb}: must be > 0")
    source = open_camera(cfg.camera)
    with Recorder(
        args.out,
        fmt=args.format,
        quality=args.quality,
        max_gap_s=args.max_gap_s,
        max_bytes=int(args.max_mb * 1e6),
        min_free_bytes=int(args.min_free_mb * 1e6),
    ) as recorder:
        try:
            asyncio.run(
                record(
                    source, recorder, endpoint=args.endpoint, topic=args.topic,
                    robot=cfg.robot.name, duration_s=args.duration,
                    clock_offset_s=args.clock_offset_s, label_latency_s=args.label_latency_s,
                )
            )  # fmt: skip
        except KeyboardInterrupt:
            recorder.process(time.monotonic_ns(), final=True)
        s = recorder.stats
    print_table(
        ["frames", "written", "unlabelled", "off grid", "labels", "bad labels", "MB", "stopped"],
        [[s.frames, s.written, s.unlabelled, s.off_grid, s.labels, s.bad_labels,
          round(s.bytes_written / 1e6, 1), s.stopped or "-"]],
    )  # fmt: skip
    if args.json:
        print_json_line({**asdict(s), "out": args.out})
    return 0
