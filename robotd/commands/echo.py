"""`robotd echo`: print the pose / health / cnn / markers / truth stream of a daemon.

The pose, health and truth messages are read as robotd.client reads them (a message
that breaks the contract counts as malformed); cnn and markers by their header.

One line per message (``--raw``: the topic and the JSON exactly as received), until
``--count`` messages or ``--duration`` seconds or Ctrl-C; then a summary of what arrived
(messages and rate per topic, sequence gaps, malformed messages), with ``--json`` as one
JSON object on the last line.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import Any

import zmq

from robotd import untrusted_json
from robotd.client import BadMessageError, parse_message
from robotd.client.robot import TOPICS as CLIENT_TOPICS
from robotd.commands.common import add_json_argument, print_json_line, print_table
from robotd.net.schema import SCHEMA_VERSION, TOPICS

DEFAULT_ENDPOINT = "tcp://127.0.0.1:5556"
POLL_MS = 100


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `robotd echo`."""
    parser.add_argument(
        "--endpoint", default=DEFAULT_ENDPOINT, help=f"PUB endpoint (default {DEFAULT_ENDPOINT})"
    )
    parser.add_argument(
        "--topic",
        action="append",
        choices=[t.decode() for t in TOPICS],
        help="topic to print (repeatable; default pose)",
    )
    parser.add_argument("--count", type=int, default=0, help="stop after N messages")
    parser.add_argument("--duration", type=float, default=0.0, help="stop after S seconds")
    parser.add_argument("--raw", action="store_true", help="print the JSON as received")
    parser.add_argument("--quiet", action="store_true", help="print only the summary")
    add_json_argument(parser)


def format_message(topic: str, msg: dict[str, Any]) -> str:
    """A one-line human form of one message."""
    if topic == "pose":
        cell = "" if msg.get("cell") is None else f" cell={msg['cell']} p={msg['cell_p']:.2f}"
        sx, sy, st = (math.sqrt(max(msg["cov"][i], 0.0)) for i in (0, 4, 8))
        return (
            f"pose #{msg['seq']} x={msg['x']:.3f} y={msg['y']:.3f} m "
            f"theta={math.degrees(msg['theta']):.1f}° v=({msg['vx']:.2f}, {msg['vy']:.2f}) m/s "
            f"omega={msg['omega']:.2f} rad/s σ=({sx:.3f}, {sy:.3f} m, {math.degrees(st):.1f}°) "
            f"src={msg['source']}{cell}"
        )
    if topic == "truth":
        return (
            f"truth #{msg['seq']} x={msg['x']:.3f} y={msg['y']:.3f} m "
            f"theta={math.degrees(msg['theta']):.1f}° source={msg['source']}"
        )
    if topic == "health":
        return f"health #{msg['seq']} {msg['status']} (motion {msg['motion']['mode']})"
    if topic == "cnn":
        return (
            f"cnn #{msg['seq']} frame {msg['frame_seq']} cell={msg['cell']} p={msg['p']:.2f} "
            f"({msg['x']:.2f}, {msg['y']:.2f}) m {msg['latency_ms']:.1f} ms "
            f"{'accepted' if msg['accepted'] else 'rejected'}"
        )
    return f"{topic} {json.dumps(msg)}"


class Tally:
    """Per-topic counts, rates and sequence gaps."""

    def __init__(self) -> None:
        self.count: dict[str, int] = {}
        self.first_ns: dict[str, int] = {}
        self.last_ns: dict[str, int] = {}
        self.last_seq: dict[str, int] = {}
        self.gaps: dict[str, int] = {}
        self.malformed = 0

    def add(self, topic: str, msg: dict[str, Any], now_ns: int) -> None:
        self.count[topic] = self.count.get(topic, 0) + 1
        self.first_ns.setdefault(topic, now_ns)
        self.last_ns[topic] = now_ns
        seq = msg.get("seq")
        if isinstance(seq, int):
            prev = self.last_seq.get(topic)
            if prev is not None and seq > prev + 1:
                self.gaps[topic] = self.gaps.get(topic, 0) + seq - prev - 1
            self.last_seq[topic] = seq

    def rate_hz(self, topic: str) -> float:
        n = self.count.get(topic, 0)
        span = (self.last_ns.get(topic, 0) - self.first_ns.get(topic, 0)) / 1e9
        return (n - 1) / span if n > 1 and span > 0 else 0.0

    def summary(self) -> dict[str, Any]:
        return {
            "topics": {
                t: {"messages": n, "rate_hz": self.rate_hz(t), "seq_gaps": self.gaps.get(t, 0)}
                for t, n in self.count.items()
            },
            "malformed": self.malformed,
        }


def run(args: argparse.Namespace) -> int:
    """Subscribe and print; returns 1 if nothing arrived, else 0."""
    topics = args.topic or ["pose"]
    ctx = zmq.Context()
    sock = ctx.socket(zmq.SUB)
    sock.setsockopt(zmq.LINGER, 0)
    for topic in topics:
        sock.setsockopt(zmq.SUBSCRIBE, topic.encode())
    tally = Tally()
    total = 0
    deadline = time.monotonic() + args.duration if args.duration > 0 else math.inf
    try:
        sock.connect(args.endpoint)
        while time.monotonic() < deadline and not (args.count and total >= args.count):
            if not sock.poll(POLL_MS):
                continue
            parts = sock.recv_multipart()
            now_ns = time.monotonic_ns()
            topic = parts[0].decode("utf-8", "replace")
            try:
                msg = untrusted_json.loads(parts[1], what=topic) if len(parts) == 2 else None
            except untrusted_json.UntrustedJsonError:
                msg = None
            if not isinstance(msg, dict) or msg.get("v") != SCHEMA_VERSION:
                tally.malformed += 1
                continue
            if topic in CLIENT_TOPICS:
                try:
                    parse_message(topic, parts[1])  # the contract, as robotd.client reads it
                except BadMessageError:
                    tally.malformed += 1
                    continue
            total += 1
            tally.add(topic, msg, now_ns)
            if args.quiet:
                continue
            try:
                line = f"{topic} {parts[1].decode()}" if args.raw else format_message(topic, msg)
            except (KeyError, TypeError, ValueError):
                tally.malformed += 1
                continue
            print(line, flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        sock.close(linger=0)
        ctx.term()
    summary = tally.summary()
    rows = [[t, s["messages"], s["rate_hz"], s["seq_gaps"]] for t, s in summary["topics"].items()]
    if rows:
        if not args.quiet:
            print()
        print_table(["topic", "messages", "rate Hz", "seq gaps"], rows)
    if args.json:
        print_json_line(summary)
    if total == 0:
        print(f"robotd echo: nothing received from {args.endpoint}", file=sys.stderr)
        return 1
    return 0
